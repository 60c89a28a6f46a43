/*
 * ROV plant of Corradini, Monteriu, Orlando, Pettinari: eq. (1) dynamics, eq. (2) thruster map,
 * faults (11)/(12), command saturation, a fixed-step RK4 integrator and the sensor (positions and
 * velocities).
 * See rov_plant.h.
 *
 * Everything here is reentrant: no globals, no allocation; the only state is the rov_plant struct
 * the caller owns.  rov_plant_step is in the co-simulation hot path, so the per-step invariants
 * (|Vc|, phi_c, cos a, sin a) are computed once per step, not once per derivative evaluation.
 */
#include "rov_plant.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

/* a of eq. (2): thrusters mounted at 45 degrees to the body axes. */
#define ROV_ALPHA (M_PI / 4.0)

/* h/h_max is a quotient of two user doubles: 0.007/0.001 evaluates to 7.000000000000001, and
 * ceil() would then take 8 sub-steps instead of 7, so the sub-step grid (and the result) would
 * depend on the communication step.  Anything within this relative slack of an integer counts as
 * that integer; the sub-step then exceeds h_max by at most this fraction, which is harmless. */
#define ROV_NSUB_SLACK 1e-9

/* Quantities of eq. (1)-(2) that do not change during a step. */
typedef struct {
    double Vc_abs;         /* |Vc| */
    double phi_c;          /* phi_c = atan2(Vcy, Vcx): direction of the current */
    double cos_a, sin_a;
    double f5x, f5y;       /* p5 Vcx |Vc|, p5 Vcy |Vc|: the current's force, as eq. (1) groups it */
    double k8;             /* p8 |Vc|^2: the factor of the current's yaw moment */
} rov_consts;

/* The current's constants; the only place hypot and atan2 are called (once per current). */
static void current_of(double Vcx, double Vcy, rov_current *cur)
{
    const double phi_c = atan2(Vcy, Vcx);
    cur->key[0] = Vcx;
    cur->key[1] = Vcy;
    cur->ok = 1.0;
    cur->Vc_abs = hypot(Vcx, Vcy);
    cur->phi_c = phi_c;
}

static int same_bits(double a, double b)
{
    /* bits, not ==: -0.0 == 0.0, but atan2 tells them apart (phi_c = pi or 0 for Vcy = 0) */
    uint64_t ua, ub;
    memcpy(&ua, &a, sizeof ua);
    memcpy(&ub, &b, sizeof ub);
    return ua == ub;
}

static int current_fresh(const rov_plant *m)
{
    return m->cur.ok == 1.0 && same_bits(m->cur.key[0], m->par.Vcx) && same_bits(m->cur.key[1], m->par.Vcy);
}

/* The products keep eq. (1)'s order of evaluation ((p5 Vcx) |Vc|, (p8 |Vc|) |Vc|): the same
 * doubles as when they were formed inside every derivative. */
static void consts_from(const rov_plant_params *par, const rov_current *cur, rov_consts *c)
{
    c->Vc_abs = cur->Vc_abs;
    c->phi_c = cur->phi_c;
    c->cos_a = cos(ROV_ALPHA);
    c->sin_a = sin(ROV_ALPHA);
    c->f5x = par->p5 * par->Vcx * cur->Vc_abs;
    c->f5y = par->p5 * par->Vcy * cur->Vc_abs;
    c->k8 = par->p8 * cur->Vc_abs * cur->Vc_abs;
}

static void consts_of(const rov_plant_params *par, rov_consts *c)
{
    rov_current cur;
    current_of(par->Vcx, par->Vcy, &cur);
    consts_from(par, &cur, c);
}

static void model_consts(const rov_plant *m, rov_consts *c)
{
    if (current_fresh(m))
        consts_from(&m->par, &m->cur, c);
    else
        consts_of(&m->par, c);
}

void rov_plant_update_current(rov_plant *m)
{
    if (!current_fresh(m))
        current_of(m->par.Vcx, m->par.Vcy, &m->cur);
}

int rov_plant_check_current(const rov_plant *m)
{
    rov_current fresh;
    if (!(m->cur.ok == 1.0))
        return 0; /* never used unless ok = 1 (and its key is the current's) */
    if (!isfinite(m->cur.key[0]) || !isfinite(m->cur.key[1]))
        return -1;
    current_of(m->cur.key[0], m->cur.key[1], &fresh);
    return memcmp(&fresh, &m->cur, sizeof fresh) == 0 ? 0 : -1;
}

void rov_plant_default_params(rov_plant_params *par)
{
    int i;
    /* shared/DESIGN.md section 3: derived from the physical formulas of the paper's references
     * and a work-class ROV (RexROV / SF 30k), not taken from the paper, which gives no numbers. */
    par->p1 = 3000.0;  /* M + m: mass plus added mass [kg] */
    par->p2 = 807.0;   /* quadratic drag, side wall 1 [kg/m] */
    par->p3 = 1345.0;  /* quadratic drag, side wall 2 [kg/m] */
    par->p4 = 10.8;    /* cable restoring stiffness [N/m] */
    par->p5 = 923.0;   /* current force coefficient [kg/m] */
    par->p6 = 1000.0;  /* I_z + i_z: yaw inertia plus added inertia [kg m^2] */
    par->p7 = 738.0;   /* quadratic yaw drag [kg m^2] */
    par->p8 = 336.0;   /* current-induced yaw moment coefficient [kg m] */
    par->p9 = 50.0;    /* cable resistance moment M_c [N m] */
    par->Vcx = 0.1;
    par->Vcy = 0.1;
    /* d_a = dx sin(a) + dy cos(a) of eq. (2); with a = pi/4 both are sin(pi/4): 0.919 m */
    par->d_a = (0.8 + 0.5) * sin(ROV_ALPHA);
    par->T_max = 3000.0;
    for (i = 0; i < ROV_PLANT_NZ; ++i)
        par->z0[i] = 0.0;
    par->fault_thruster = 0;
    par->fault_type = ROV_FAULT_NONE;
    par->fault_time = 0.0;
    par->fault_value = 0.0;
    par->fault_tau = 1.0;
    par->h_max = 1e-3;
    /* sensor off: measured = true, so every result without noise is what it was before the sensor */
    for (i = 0; i < ROV_SENSOR_NCH; ++i) {
        par->sensor.sigma[i] = 0.0;
        par->sensor.bias[i] = 0.0;
    }
    par->sensor.seed = 1;
    par->sensor.period = 0.01; /* 100 Hz, the design point's sensor rate (DESIGN.md section 7) */
}

int rov_sensor_on(const rov_sensor_params *s)
{
    int c;
    for (c = 0; c < ROV_SENSOR_NCH; ++c)
        if (s->sigma[c] > 0.0)
            return 1;
    return 0;
}

static int fault_configured(const rov_plant_params *par)
{
    return par->fault_thruster != 0 && par->fault_type != ROV_FAULT_NONE;
}

int rov_plant_check_params(const rov_plant_params *par, char *msg, size_t msg_len)
{
    /* every row must be finite; those marked positive also > 0 (checked after all are finite):
     * p1, p6 divide eq. (1); T_max <= 0 would make saturation meaningless; h_max sets n. */
    const struct {
        const char *name;
        double value;
        int positive;
    } table[] = {
        {"p1", par->p1, 1},       {"p2", par->p2, 0},         {"p3", par->p3, 0},
        {"p4", par->p4, 0},       {"p5", par->p5, 0},         {"p6", par->p6, 1},
        {"p7", par->p7, 0},       {"p8", par->p8, 0},         {"p9", par->p9, 0},
        {"Vcx", par->Vcx, 0},     {"Vcy", par->Vcy, 0},       {"d_a", par->d_a, 0},
        {"T_max", par->T_max, 1}, {"x0", par->z0[0], 0},      {"y0", par->z0[1], 0},
        {"phi0", par->z0[2], 0},  {"x_dot0", par->z0[3], 0},  {"y_dot0", par->z0[4], 0},
        {"phi_dot0", par->z0[5], 0}, {"fault_time", par->fault_time, 0},
        {"fault_value", par->fault_value, 0}, {"fault_tau", par->fault_tau, 0},
        {"h_max", par->h_max, 1},
        {"sensor_sigma_x", par->sensor.sigma[0], 0}, {"sensor_sigma_y", par->sensor.sigma[1], 0},
        {"sensor_sigma_phi", par->sensor.sigma[2], 0}, {"sensor_sigma_xdot", par->sensor.sigma[3], 0},
        {"sensor_sigma_ydot", par->sensor.sigma[4], 0}, {"sensor_sigma_phidot", par->sensor.sigma[5], 0},
        {"sensor_bias_x", par->sensor.bias[0], 0}, {"sensor_bias_y", par->sensor.bias[1], 0},
        {"sensor_bias_phi", par->sensor.bias[2], 0}, {"sensor_bias_xdot", par->sensor.bias[3], 0},
        {"sensor_bias_ydot", par->sensor.bias[4], 0}, {"sensor_bias_phidot", par->sensor.bias[5], 0},
        {"sensor_period", par->sensor.period, 0},
    };
    static const char *const sigma_names[ROV_SENSOR_NCH] = {
        "sensor_sigma_x", "sensor_sigma_y", "sensor_sigma_phi",
        "sensor_sigma_xdot", "sensor_sigma_ydot", "sensor_sigma_phidot"};
    size_t i;

    if (msg == NULL)
        msg_len = 0; /* snprintf(NULL, 0, ...) is defined: the reason is then just not kept */
    if (msg_len > 0)
        msg[0] = '\0';
    for (i = 0; i < sizeof table / sizeof table[0]; ++i) {
        if (!isfinite(table[i].value)) {
            snprintf(msg, msg_len, "%s = %g must be finite", table[i].name, table[i].value);
            return -1;
        }
    }
    for (i = 0; i < sizeof table / sizeof table[0]; ++i) {
        if (table[i].positive && !(table[i].value > 0.0)) {
            snprintf(msg, msg_len, "%s = %.15g must be > 0", table[i].name, table[i].value);
            return -1;
        }
    }
    /* h_max > 0 alone lets 4.9e-324 through, and every step would then exceed the sub-step cap */
    if (!(par->h_max >= ROV_PLANT_H_MAX_MIN)) {
        snprintf(msg, msg_len,
                 "h_max = %.15g s must be >= %g s (a smaller RK4 step gains no accuracy in double "
                 "precision, and a step would need more than %g sub-steps)",
                 par->h_max, ROV_PLANT_H_MAX_MIN, ROV_PLANT_MAX_SUBSTEPS);
        return -1;
    }
    if (par->fault_thruster < 0 || par->fault_thruster > ROV_PLANT_NT) {
        snprintf(msg, msg_len, "fault_thruster = %d must be in 0..%d (0 = none)",
                 par->fault_thruster, ROV_PLANT_NT);
        return -1;
    }
    if (par->fault_type < ROV_FAULT_NONE || par->fault_type > ROV_FAULT_INCIPIENT) {
        snprintf(msg, msg_len,
                 "fault_type = %d must be in 0..2 (0 none, 1 abrupt (11), 2 incipient (12))",
                 par->fault_type);
        return -1;
    }
    /* theta_j > 0 is part of eq. (12). */
    if (par->fault_type == ROV_FAULT_INCIPIENT && !(par->fault_tau > 0.0)) {
        snprintf(msg, msg_len, "fault_tau = %.15g must be > 0 for fault_type = 2 (eq. 12)",
                 par->fault_tau);
        return -1;
    }
    /* |T-bar| <= T_max in eq. (11)/(12): a fault cannot exceed what the thruster can deliver. */
    if (fault_configured(par) && fabs(par->fault_value) > par->T_max) {
        snprintf(msg, msg_len, "fault_value = %.15g must satisfy |fault_value| <= T_max = %.15g",
                 par->fault_value, par->T_max);
        return -1;
    }
    for (i = 0; i < ROV_SENSOR_NCH; ++i) {
        if (!(par->sensor.sigma[i] >= 0.0)) {
            snprintf(msg, msg_len, "%s = %.15g must be >= 0 (a standard deviation)", sigma_names[i],
                     par->sensor.sigma[i]);
            return -1;
        }
    }
    if (par->sensor.seed < 0) {
        snprintf(msg, msg_len, "sensor_seed = %lld must be >= 0", (long long)par->sensor.seed);
        return -1;
    }
    /* every sample instant inside a step splits it: the same bound as h_max keeps a step of up
     * to 10 ms within ROV_PLANT_MAX_SUBSTEPS */
    if (rov_sensor_on(&par->sensor) && !(par->sensor.period >= ROV_SENSOR_PERIOD_MIN)) {
        snprintf(msg, msg_len,
                 "sensor_period = %.15g s must be >= %g s while a sensor_sigma is > 0 (every sample "
                 "instant splits the integration; a step would need more than %g sub-steps)",
                 par->sensor.period, ROV_SENSOR_PERIOD_MIN, ROV_PLANT_MAX_SUBSTEPS);
        return -1;
    }
    return 0;
}

/* ---- sensor ----------------------------------------------------------------------------------- */

/* SplitMix64's output function (Steele, Lea, Flood, OOPSLA 2014; Vigna's constants): a bijection of
 * the 64-bit words whose outputs for the counter sequence n G pass BigCrush. */
static uint64_t mix64(uint64_t x)
{
    x = (x ^ (x >> 30)) * UINT64_C(0xbf58476d1ce4e5b9);
    x = (x ^ (x >> 27)) * UINT64_C(0x94d049bb133111eb);
    return x ^ (x >> 31);
}

#define ROV_SENSOR_GAMMA UINT64_C(0x9e3779b97f4a7c15) /* 2^64 / golden ratio, odd */

double rov_sensor_normal(uint64_t seed, uint64_t k, unsigned channel)
{
    /* The key is a bijection of the seed, so two seeds never share a key.  The inner mix64 is
     * SplitMix64's stream at counter 8k + 2c + j (one word per (k, c, j), never reused); the outer
     * round keyed by the seed makes the streams of two seeds unrelated rather than shifted copies,
     * which one round with key + counter would give.  Channels 4..7 (y_dot and phi_dot are 4, 5;
     * x_dot, channel 3, is in the lower bank) use the
     * counters of channels 0..3 in the upper half of the counter space: 8k + 2c for c >= 4 would
     * be channel c - 4 of sample k + 1, and a wider stride would change the position channels. */
    const uint64_t key = mix64((seed + 1u) * ROV_SENSOR_GAMMA);
    const uint64_t bank = (uint64_t)(channel >> 2) << 63;
    const uint64_t ctr = 8u * k + 2u * (uint64_t)(channel & 3u) + bank;
    const uint64_t w0 = mix64(key + mix64((ctr + 1u) * ROV_SENSOR_GAMMA));
    const uint64_t w1 = mix64(key + mix64((ctr + 2u) * ROV_SENSOR_GAMMA));
    /* 53-bit uniforms; u1 excludes 0 so that the logarithm is finite */
    const double u1 = ((double)(w0 >> 11) + 1.0) * (1.0 / 9007199254740992.0);
    const double u2 = (double)(w1 >> 11) * (1.0 / 9007199254740992.0);
    return sqrt(-2.0 * log(u1)) * cos(2.0 * M_PI * u2);
}

/* Relative slack of the sample-index rule: the FMI layer's tolerance for a communication point. */
#define ROV_SENSOR_SLACK 1e-9
/* Upper bound of the slack in periods: no t further than this from an instant is counted as it. */
#define ROV_SENSOR_SLACK_MAX 1e-3

double rov_sensor_index(double t, double t_start, double period, int *on)
{
    /* t is the importer's communication point (or a solver's event time), usually a sum or
     * product of decimal step sizes: 0.1 may arrive as 0.09999999999999999, whose quotient by 0.01
     * floors to 9.  Its rounding is relative to |t|, hence a slack relative to |t| in periods;
     * capped, so that with a tiny period at a large t no time far from an instant is taken for it. */
    const double r = (t - t_start) / period;
    const double slack = fmin(ROV_SENSOR_SLACK * fmax(1.0, fabs(t) / period), ROV_SENSOR_SLACK_MAX);
    const double k = floor(r + slack);
    if (on != NULL)
        *on = fabs(r - k) <= slack;
    return k < 0.0 ? -1.0 : k;
}

double rov_sensor_time(double t_start, double period, double k)
{
    return t_start + k * period;
}

/* Hold sample k, taken now from m->z (which must be z(t_k)). */
static void take_sample(rov_plant *m, double k)
{
    const rov_sensor_params *s = &m->par.sensor;
    int c;
    m->sensor_k = k;
    for (c = 0; c < ROV_SENSOR_NCH; ++c)
        m->meas[c] = m->z[c]
                     + (s->bias[c] + s->sigma[c] * rov_sensor_normal((uint64_t)s->seed, (uint64_t)k,
                                                                     (unsigned)c));
}

void rov_plant_measured(const rov_plant *m, double meas[ROV_SENSOR_NCH])
{
    const rov_sensor_params *s = &m->par.sensor;
    const int on = rov_sensor_on(s); /* once, not per channel: this runs after every step */
    int c;
    for (c = 0; c < ROV_SENSOR_NCH; ++c) {
        if (on)
            meas[c] = m->meas[c];
        else
            /* bias 0 hands out z itself: z + 0.0 would turn a -0.0 into +0.0 */
            meas[c] = s->bias[c] != 0.0 ? m->z[c] + s->bias[c] : m->z[c];
    }
}

int rov_plant_sensor_event(rov_plant *m, double t, double *t_next)
{
    const rov_sensor_params *s = &m->par.sensor;
    double k;
    if (!rov_sensor_on(s))
        return 0;
    k = rov_sensor_index(t, m->t_start, s->period, NULL);
    if (!(k <= ROV_SENSOR_MAX_INDEX))
        return 0; /* past the counter's range (or t = inf): no further samples */
    if (k > m->sensor_k)
        take_sample(m, k);
    /* k = sensor_k after a repeated event at the same t: the next instant is still ahead */
    *t_next = rov_sensor_time(m->t_start, s->period, fmax(k, m->sensor_k) + 1.0);
    return 1;
}

void rov_plant_init(rov_plant *m, const rov_plant_params *par, double t0)
{
    int i;
    m->par = *par;
    m->t = t0;
    for (i = 0; i < ROV_PLANT_NZ; ++i)
        m->z[i] = par->z0[i];
    for (i = 0; i < ROV_PLANT_NT; ++i)
        m->T_cmd[i] = 0.0;
    m->T_pre = 0.0;
    m->fault_latched = 0;
    m->t_start = t0;
    m->sensor_k = -1.0;
    current_of(par->Vcx, par->Vcy, &m->cur);
    take_sample(m, 0.0);
}

static double saturate(double T, double T_max)
{
    return T > T_max ? T_max : (T < -T_max ? -T_max : T);
}

/* Actual thrusts at time t.  `faulted` says which side of the fault time t lies on; it is passed
 * explicitly because an RK4 segment ending exactly at t_j must see the pre-fault thrust at its
 * last stage (the left limit), not the fault value.  T_pre is T_j(t_j^-) of eq. (12). */
static void thrust_at(const rov_plant_params *par, const double T_cmd[ROV_PLANT_NT], int faulted,
                      double T_pre, double t, double T_act[ROV_PLANT_NT])
{
    int i;
    for (i = 0; i < ROV_PLANT_NT; ++i)
        T_act[i] = saturate(T_cmd[i], par->T_max);
    if (!faulted || !fault_configured(par))
        return;
    if (par->fault_type == ROV_FAULT_ABRUPT) {
        /* eq. (11): stuck at T-bar for t >= t_j; T-bar = 0 is a dead thruster */
        T_act[par->fault_thruster - 1] = par->fault_value;
    } else {
        /* eq. (12): first-order drift from T_j(t_j^-) to T-bar with time constant theta_j */
        const double decay = exp(-(t - par->fault_time) / par->fault_tau);
        T_act[par->fault_thruster - 1] = T_pre + (par->fault_value - T_pre) * (1.0 - decay);
    }
}

void rov_plant_actual_thrust(const rov_plant *m, double t, double T_act[ROV_PLANT_NT])
{
    const rov_plant_params *par = &m->par;
    /* The fault acts once latched.  Exactly at t_j and not yet latched, the left limit is used:
     * an ME solver integrating up to the time event evaluates the derivatives at t_j before the
     * event is handled, and must see the pre-fault thrust there (CS steps latch as they reach
     * t_j, so their outputs at t_j already show the fault). */
    const int faulted = fault_configured(par) && (m->fault_latched || t > par->fault_time);
    double T_pre = m->T_pre;
    /* Past t_j without a latch (an importer that skipped the time event): the held saturated
     * command is what would have been latched. */
    if (faulted && !m->fault_latched)
        T_pre = saturate(m->T_cmd[par->fault_thruster - 1], par->T_max);
    thrust_at(par, m->T_cmd, faulted, T_pre, t, T_act);
}

/* S, B and C d_a of eq. (2) for held actual thrusts, formed once per thrust change rather than
 * per evaluation (the same sums, so the same doubles). */
typedef struct {
    double S, B, Mz;
} rov_drive;

static void drive_of(const rov_plant_params *par, const double T_act[ROV_PLANT_NT], rov_drive *d)
{
    /* eq. (2): S drives along the body diagonal, B across it, C turns */
    const double C = -T_act[0] + T_act[1] - T_act[2] + T_act[3];
    d->S = T_act[0] + T_act[1] + T_act[2] + T_act[3];
    d->B = -T_act[0] - T_act[1] + T_act[2] + T_act[3];
    d->Mz = C * par->d_a;
}

/* Every result of the plant is bit for bit what it was before issue 10's work: the constants
 * hoisted out of it (|Vc|, phi_c, the current's force and moment factors, the thrust sums) are the
 * same expressions evaluated in the same order.  Not done, though cheaper: cos phi, sin phi and
 * sin((phi - phi_c) / 2) from one sin/cos of phi / 2 (half-angle identities, within a few ulp):
 * the controller answers a last-ulp difference of the state at the step of a detection right
 * after an abrupt fault with tens of newtons, and in some runs with a detection a step later
 * (shipped campaign runs 2, 59, 79, 143, 167; benchmarks/compare_builds.py has them as cases). */
static void derivatives_c(const rov_plant_params *par, const rov_consts *c, const rov_drive *d,
                                 const double z[ROV_PLANT_NZ], double dz[ROV_PLANT_NZ])
{
    const double phi = z[2];
    const double cphi = cos(phi), sphi = sin(phi);
    const double Tx = cphi * d->S * c->cos_a - sphi * d->B * c->sin_a;
    const double Ty = sphi * d->S * c->cos_a + cphi * d->B * c->sin_a;
    /* eq. (1): V is the velocity relative to the water */
    const double Vx = z[3] - par->Vcx;
    const double Vy = z[4] - par->Vcy;
    /* sqrt, not hypot: several times faster, and an overflow here is caught as non-finite */
    const double V_abs = sqrt(Vx * Vx + Vy * Vy);
    const double ac = fabs(cphi), as = fabs(sphi);

    dz[0] = z[3];
    dz[1] = z[4];
    dz[2] = z[5];
    /* p4 x, p4 y: restoring force of the supporting cable (a cable term of eq. 1);
     * p5 Vc|Vc|: force of the current on the vehicle at rest (c->f5x, c->f5y) */
    dz[3] = (Tx - (par->p2 * ac + par->p3 * as) * Vx * V_abs - par->p4 * z[0]
             + c->f5x) / par->p1;
    dz[4] = (Ty - (par->p2 * as + par->p3 * ac) * Vy * V_abs - par->p4 * z[1]
             + c->f5y) / par->p1;
    /* p9: constant resistance moment M_c of the cable (the other cable term of eq. 1);
     * p8 |Vc|^2 sin((phi - phi_c)/2): yaw moment of the current (c->k8 = p8 |Vc|^2) */
    dz[5] = (d->Mz - par->p7 * z[5] * fabs(z[5])
             - c->k8 * sin(0.5 * (phi - c->phi_c)) - par->p9) / par->p6;
}

/* One evaluation on its own. */
static void derivatives_once(const rov_plant_params *par, const rov_consts *c, const double z[ROV_PLANT_NZ],
                             const double T_act[ROV_PLANT_NT], double dz[ROV_PLANT_NZ])
{
    rov_drive d;
    drive_of(par, T_act, &d);
    derivatives_c(par, c, &d, z, dz);
}

void rov_plant_derivatives(const rov_plant_params *par, const double z[ROV_PLANT_NZ],
                           const double T_act[ROV_PLANT_NT], double dz[ROV_PLANT_NZ])
{
    rov_consts c;
    consts_of(par, &c);
    derivatives_once(par, &c, z, T_act, dz);
}

void rov_plant_model_derivatives(const rov_plant *m, const double z[ROV_PLANT_NZ],
                                 const double T_act[ROV_PLANT_NT], double dz[ROV_PLANT_NZ])
{
    rov_consts c;
    model_consts(m, &c);
    derivatives_once(&m->par, &c, z, T_act, dz);
}

void rov_plant_update_fault(rov_plant *m, double t)
{
    const rov_plant_params *par = &m->par;
    if (fault_configured(par) && !m->fault_latched && t >= par->fault_time) {
        m->T_pre = saturate(m->T_cmd[par->fault_thruster - 1], par->T_max);
        m->fault_latched = 1;
    }
}

/* Number of equal sub-steps of at most h_max (up to ROV_NSUB_SLACK) covering a segment of length
 * len > 0. */
static double n_substeps(double len, double h_max)
{
    const double r = len / h_max;
    const double n = ceil(r * (1.0 - ROV_NSUB_SLACK));
    return n < 1.0 ? 1.0 : n;
}

/* Classic RK4 over [t0, t0 + len] in equal sub-steps, thrust on one side of the fault time. */
static void rk4_segment(const rov_plant_params *par, const rov_consts *c,
                        const double T_cmd[ROV_PLANT_NT], int faulted, double T_pre, double t0,
                        double len, double z[ROV_PLANT_NZ])
{
    const double n = n_substeps(len, par->h_max);
    const double dt = len / n;
    const int time_varying = faulted && fault_configured(par)
                             && par->fault_type == ROV_FAULT_INCIPIENT;
    double T[ROV_PLANT_NT];
    double k1[ROV_PLANT_NZ], k2[ROV_PLANT_NZ], k3[ROV_PLANT_NZ], k4[ROV_PLANT_NZ];
    double zt[ROV_PLANT_NZ];
    double k;
    rov_drive d;
    int i;

    /* Only eq. (12) makes the thrust depend on time within a segment. */
    thrust_at(par, T_cmd, faulted, T_pre, t0, T);
    drive_of(par, T, &d);
    for (k = 0.0; k < n; k += 1.0) {
        /* time from an integer counter: no drift over long segments */
        const double ts = t0 + k * dt;
        if (time_varying) {
            thrust_at(par, T_cmd, faulted, T_pre, ts, T);
            drive_of(par, T, &d);
        }
        derivatives_c(par, c, &d, z, k1);
        for (i = 0; i < ROV_PLANT_NZ; ++i)
            zt[i] = z[i] + 0.5 * dt * k1[i];
        if (time_varying) {
            thrust_at(par, T_cmd, faulted, T_pre, ts + 0.5 * dt, T);
            drive_of(par, T, &d);
        }
        derivatives_c(par, c, &d, zt, k2);
        for (i = 0; i < ROV_PLANT_NZ; ++i)
            zt[i] = z[i] + 0.5 * dt * k2[i];
        derivatives_c(par, c, &d, zt, k3);
        for (i = 0; i < ROV_PLANT_NZ; ++i)
            zt[i] = z[i] + dt * k3[i];
        if (time_varying) {
            thrust_at(par, T_cmd, faulted, T_pre, ts + dt, T);
            drive_of(par, T, &d);
        }
        derivatives_c(par, c, &d, zt, k4);
        for (i = 0; i < ROV_PLANT_NZ; ++i)
            z[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
}

/* RK4 sub-steps of [t, t + len] for the fault logic of integrate(): t_j strictly inside splits it. */
static double interval_substeps(const rov_plant_params *par, double t, double len)
{
    const double t_end = t + len;
    if (fault_configured(par) && t < par->fault_time && par->fault_time < t_end)
        return n_substeps(par->fault_time - t, par->h_max)
               + n_substeps(t_end - par->fault_time, par->h_max);
    return n_substeps(len, par->h_max);
}

/* Integrate z over [t, t + len] with the commands held: t_j strictly inside splits the interval
 * (healthy up to it, T_j(t_j^-) latched, faulty after), and an interval ending on t_j latches.
 * *T_pre and *latched carry the fault's latch from interval to interval. */
static void integrate(const rov_plant_params *par, const rov_consts *c,
                      const double T_cmd[ROV_PLANT_NT], double t, double len, double z[ROV_PLANT_NZ],
                      double *T_pre, int *latched)
{
    const double t_end = t + len;
    const int has_fault = fault_configured(par);
    if (has_fault && t < par->fault_time && par->fault_time < t_end) {
        /* t_j strictly inside: integrate up to it with the healthy thrusters, latch T_j(t_j^-),
         * continue with the faulty one; the discontinuity lands on a grid point. */
        rk4_segment(par, c, T_cmd, 0, *T_pre, t, par->fault_time - t, z);
        *T_pre = saturate(T_cmd[par->fault_thruster - 1], par->T_max);
        *latched = 1;
        rk4_segment(par, c, T_cmd, 1, *T_pre, par->fault_time, t_end - par->fault_time, z);
    } else {
        const int faulted = has_fault && t >= par->fault_time;
        if (faulted && !*latched) {
            *T_pre = saturate(T_cmd[par->fault_thruster - 1], par->T_max);
            *latched = 1;
        }
        rk4_segment(par, c, T_cmd, faulted, *T_pre, t, len, z);
        /* An interval ending exactly on t_j: the command held over it is T_j(t_j^-); the next
         * step's command, set by the master at t_j, is already on the faulty side. */
        if (has_fault && !*latched && t_end >= par->fault_time) {
            *T_pre = saturate(T_cmd[par->fault_thruster - 1], par->T_max);
            *latched = 1;
        }
    }
}

/* The sensor's sample instants of the step [t, t + h]: *first..*last are the indices whose
 * instants lie strictly inside (none if *first > *last), *k_end the last sample at or before t + h
 * (-1 if none), *end_on whether t + h is that sample's instant. */
typedef struct {
    double first, last, k_end;
    int end_on;
} sample_span;

static void samples_of_step(const rov_plant *m, double h, sample_span *sp)
{
    const rov_sensor_params *s = &m->par.sensor;
    const double t_end = m->t + h;
    sp->first = rov_sensor_index(m->t, m->t_start, s->period, NULL) + 1.0;
    sp->k_end = rov_sensor_index(t_end, m->t_start, s->period, &sp->end_on);
    sp->last = sp->end_on ? sp->k_end - 1.0 : sp->k_end;
}

double rov_plant_substeps(const rov_plant *m, double h)
{
    const rov_plant_params *par = &m->par;
    sample_span sp;
    double n = 0.0, k, a;
    if (!rov_sensor_on(&par->sensor))
        return interval_substeps(par, m->t, h);
    samples_of_step(m, h, &sp);
    if (!(sp.last - sp.first < ROV_PLANT_MAX_SUBSTEPS))
        return sp.last - sp.first + 2.0; /* >= 1 sub-step per segment: over the limit already */
    a = m->t;
    for (k = sp.first; k <= sp.last; k += 1.0) {
        const double tk = rov_sensor_time(m->t_start, par->sensor.period, k);
        n += interval_substeps(par, a, tk - a);
        a = tk;
    }
    return n + (sp.first <= sp.last ? interval_substeps(par, a, m->t + h - a)
                                    : interval_substeps(par, m->t, h));
}

int rov_plant_check_step(const rov_plant *m, double h, char *msg, size_t msg_len)
{
    double n;
    if (msg == NULL)
        msg_len = 0; /* as in rov_plant_check_params */
    if (msg_len > 0)
        msg[0] = '\0';
    if (!(h > 0.0) || !isfinite(h))
        return 0; /* not a sub-step question: rov_plant_step does its own check of h */
    if (rov_sensor_on(&m->par.sensor)) {
        const double k = rov_sensor_index(m->t + h, m->t_start, m->par.sensor.period, NULL);
        if (!(k <= ROV_SENSOR_MAX_INDEX)) {
            snprintf(msg, msg_len,
                     "step to t = %g s needs sensor sample %g of sensor_period = %g s, beyond the "
                     "sample counter's range (2^53); refused",
                     m->t + h, k, m->par.sensor.period);
            return -1;
        }
    }
    n = rov_plant_substeps(m, h);
    if (n <= ROV_PLANT_MAX_SUBSTEPS)
        return 0;
    /* %.8g: 10000001 sub-steps must not print as the limit 1e+07 itself */
    snprintf(msg, msg_len, "step h = %g s needs %.8g RK4 sub-steps of h_max = %g s (limit %g); refused",
             h, n, m->par.h_max, ROV_PLANT_MAX_SUBSTEPS);
    return -1;
}

int rov_plant_step(rov_plant *m, double h)
{
    const rov_plant_params *par = &m->par;
    const double t = m->t;
    const double t_end = t + h;
    double z[ROV_PLANT_NZ], z_k[ROV_PLANT_NZ];
    double T_pre = m->T_pre;
    int latched = m->fault_latched;
    double k_new = -1.0; /* the newest sample of this step, taken from z_k; -1 = none */
    rov_consts c;
    int i;

    if (!(h >= 0.0) || !isfinite(h))
        return -1;
    if (h == 0.0)
        return 0;
    if (rov_plant_check_step(m, h, NULL, 0) != 0)
        return -2;
    rov_plant_update_current(m);
    consts_from(par, &m->cur, &c);
    for (i = 0; i < ROV_PLANT_NZ; ++i)
        z[i] = m->z[i];

    if (!rov_sensor_on(&par->sensor)) {
        integrate(par, &c, m->T_cmd, t, h, z, &T_pre, &latched);
    } else {
        /* Every sample instant inside the step ends an interval, so z(t_k) is the state the
         * integration reaches there, not an interpolation; with a communication step that is a
         * multiple of the period the sub-step grid is then the one of steps of one period.  Only
         * the last sample is held (its noise depends on k alone, the earlier ones are never seen). */
        sample_span sp;
        double a = t, k;
        samples_of_step(m, h, &sp);
        for (k = sp.first; k <= sp.last; k += 1.0) {
            const double tk = rov_sensor_time(m->t_start, par->sensor.period, k);
            integrate(par, &c, m->T_cmd, a, tk - a, z, &T_pre, &latched);
            a = tk;
        }
        if (sp.first <= sp.last) {
            for (i = 0; i < ROV_PLANT_NZ; ++i)
                z_k[i] = z[i];
            k_new = sp.last;
            integrate(par, &c, m->T_cmd, a, t_end - a, z, &T_pre, &latched);
        } else {
            integrate(par, &c, m->T_cmd, t, h, z, &T_pre, &latched);
        }
        if (sp.end_on && sp.k_end >= 0.0) {
            for (i = 0; i < ROV_PLANT_NZ; ++i)
                z_k[i] = z[i];
            k_new = sp.k_end;
        }
        if (k_new <= m->sensor_k)
            k_new = -1.0; /* already held (a step that starts on an instant repeats none) */
    }

    for (i = 0; i < ROV_PLANT_NZ; ++i)
        if (!isfinite(z[i]))
            return -1;
    if (k_new >= 0.0) {
        for (i = 0; i < ROV_PLANT_NZ; ++i)
            m->z[i] = z_k[i]; /* take_sample reads m->z: the state at t_k */
        take_sample(m, k_new);
    }
    for (i = 0; i < ROV_PLANT_NZ; ++i)
        m->z[i] = z[i];
    m->T_pre = T_pre;
    m->fault_latched = latched;
    m->t = t_end;
    return 0;
}
