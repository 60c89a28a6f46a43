/*
 * Fault-tolerant ROV controller: see rov_controller.h and controller_c/README.md.
 *
 * Reentrant: no globals, no allocation; all state lives in the rov_ctrl struct the caller owns.
 */
#include "rov_controller.h"

#include <float.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

/* a of eq. (2) */
#define ROV_ALPHA (M_PI / 4.0)
/* set-point changes smaller than this are not a new set point */
#define ROV_ZD_EPS 1e-9
/* same relative slack as the plant: 0.01/0.001 must give 10 sub-steps, not 11 */
#define ROV_NSUB_SLACK 1e-9
/* slack of the isolation windows [s]: t - t_detect is a difference of communication points */
#define ROV_WINDOW_EPS 1e-12
/* weight, in samples, of sigma_design in the noise estimate: it is forgotten after a few
 * noise_memory of real samples */
#define ROV_NOISE_PRIOR 10.0
/* a second difference beyond this many (squared) std of the present estimate is clipped: a
 * fault's acceleration jump or a sensor glitch must not inflate the noise estimate */
#define ROV_NOISE_CLIP 16.0
#define ROV_NOISE_CLIP_AFTER 100.0
/* initial uncertainty of the filter's velocity [m/s, rad/s]: the vehicle may start moving */
#define ROV_V0_STD 0.1
/* initial uncertainty of the disturbance [m/s^2, m/s^2, rad/s^2]: the fault-free lumped
 * uncertainty (+-10 % model, current the controller does not know) is below it; a larger one makes
 * the first samples' noise a kick to the command */
static const double ROV_D0_STD[3] = {0.15, 0.15, 0.1};
/* longest sample period of a sensor the controller is connected to [s]: a measurement unchanged
 * for this long is a new sample of a vehicle at rest, not a held one */
#define ROV_MAX_SAMPLE_PERIOD 0.05
/* At an alarm the translational filters' disturbance prior gets the std of ROV_ALARM_PRIOR times
 * the acceleration the yaw residual implies, |C_r| / p1 (README "Before isolation").  2 isolated
 * large faults sooner (post-fault deviation -25 % at 2 cm) but, with iso_memory 0.1 s, misisolated
 * a fault at 5 cm and lost the vehicle; README "Why isolation speed is the post-fault deviation". */
#define ROV_ALARM_PRIOR 1.0
/* time constant of the compensation filter, in steps */
#define ROV_QFILTER_STEPS 2.0
/* quintic of a rest-to-rest move over T: peak speed 1.875 D/T, peak acceleration 5.7735 D/T^2 */
#define ROV_QUINTIC_V 1.875
#define ROV_QUINTIC_A 5.773502691896258

/* [S, B, C] = K T (DESIGN.md section 3); column k is thruster k's body-frame signature, the
 * translational part pointing along phi - a (T1, T2) or phi + a (T3, T4), the yaw sign (-1)^k. */
static const double K_MAP[3][ROV_CTRL_NT] = {
    {1.0, 1.0, 1.0, 1.0},
    {-1.0, -1.0, 1.0, 1.0},
    {-1.0, 1.0, -1.0, 1.0},
};
/* the null vector of K: K_1 - K_2 - K_3 + K_4 = 0 */
static const double K_NULL[ROV_CTRL_NT] = {1.0, -1.0, -1.0, 1.0};

void rov_ctrl_default_params(rov_ctrl_params *par)
{
    /* nominal parameters of shared/DESIGN.md section 3: derived, not from the paper */
    par->p1 = 3000.0;
    par->p2 = 807.0;
    par->p3 = 1345.0;
    par->p4 = 10.8;
    par->p5 = 923.0;
    par->p6 = 1000.0;
    par->p7 = 738.0;
    par->p8 = 336.0;
    par->p9 = 50.0;
    par->Vcx = 0.1;
    par->Vcy = 0.1;
    par->d_a = (0.8 + 0.5) * sin(ROV_ALPHA);
    par->T_max = 3000.0;

    par->lambda[0] = 0.3;
    par->lambda[1] = 0.3;
    par->lambda[2] = 0.5;
    par->rho[0] = 0.5;
    par->rho[1] = 0.5;
    par->rho[2] = 3.0;
    par->width[0] = 0.05;
    par->width[1] = 0.05;
    par->width[2] = 0.15;
    par->force_noise[0] = 400.0;
    par->force_noise[1] = 200.0;
    par->rho_obs[0] = 1.0;
    par->rho_obs[1] = 1.0;
    par->rho_obs[2] = 3.0;
    par->rho_alarm = 1.0;
    /* README "Estimation" (scripts/kf_design.py): at the design point these give a disturbance
     * estimate with a 50 % step response in 0.39 s (x, y) and 0.18 s (yaw) and noise of 333 N /
     * 57 N in thrust units of the residual */
    par->q_dist[0] = 0.1;
    par->q_dist[1] = 0.1;
    par->q_dist[2] = 0.1;
    /* DESIGN.md section 7: 2 cm on x and y, 0.1 deg on phi */
    par->sigma_design[0] = 0.02;
    par->sigma_design[1] = 0.02;
    par->sigma_design[2] = 0.1 * M_PI / 180.0;
    par->sigma_floor[0] = 1e-6;
    par->sigma_floor[1] = 1e-6;
    par->sigma_floor[2] = 1e-7;
    par->sigma_vel[0] = par->sigma_vel[1] = par->sigma_vel[2] = 0.0; /* position-only by default */
    par->noise_memory = 5.0;
    par->h_obs_max = 1e-3;
    par->h_comm_max = 0.025;

    /* README "Reference model": p1 a_max = 150 N, and at v_max against a 0.3 m/s current the
     * drag is under 500 N, so a thruster compensating a 2000 N stuck one keeps a margin */
    par->ref_v_max = 0.25;
    par->ref_a_max = 0.05;
    par->ref_r_max = 0.1;
    par->ref_alpha_max = 0.05;

    par->fdi_enabled = 1;
    par->reconfig_enabled = 1;
    par->t_arm = 1.0;
    /* half the smallest fault that matters (1000 N): README "Detection" */
    par->detect_kappa = 500.0;
    par->detect_kappa_sigma = 6.0;
    par->detect_h = 2.0;
    par->base_tau = 100.0;
    par->t_rearm = 1.0;
    par->iso_window_min = 0.1;
    par->iso_window_max = 1.5;
    par->iso_memory = 0.15;
    par->iso_z = 2.0;
    par->iso_confidence_min = 0.8;
    par->iso_explained_min = 0.8;

    par->redundant_thruster = 1;
    par->T_redundant = 500.0;
    par->reserved = 0;
}

/* How a row of the parameter table is checked; rows are checked rule by rule in this order, so
 * a parameter listed under two rules (p1: finite, then > 0) reports the first it breaks. */
enum param_rule { PAR_FINITE, PAR_POSITIVE, PAR_NONNEG, PAR_N_RULES };

int rov_ctrl_check_params(const rov_ctrl_params *par, char *msg, size_t msg_len)
{
    static const char *const what[PAR_N_RULES] = {"is not finite", "must be finite and > 0",
                                                  "must be finite and >= 0"};
    const struct {
        const char *name;
        double value;
        enum param_rule rule;
    } table[] = {
        {"p1", par->p1, PAR_FINITE}, {"p2", par->p2, PAR_FINITE}, {"p3", par->p3, PAR_FINITE},
        {"p4", par->p4, PAR_FINITE}, {"p5", par->p5, PAR_FINITE}, {"p6", par->p6, PAR_FINITE},
        {"p7", par->p7, PAR_FINITE}, {"p8", par->p8, PAR_FINITE}, {"p9", par->p9, PAR_FINITE},
        {"Vcx", par->Vcx, PAR_FINITE}, {"Vcy", par->Vcy, PAR_FINITE},
        {"d_a", par->d_a, PAR_FINITE}, {"T_max", par->T_max, PAR_FINITE},
        {"T_redundant", par->T_redundant, PAR_FINITE},
        /* p1, p6, d_a divide eq. (7) and the allocation; the rest are gains, steps, windows */
        {"p1", par->p1, PAR_POSITIVE}, {"p6", par->p6, PAR_POSITIVE},
        {"d_a", par->d_a, PAR_POSITIVE}, {"T_max", par->T_max, PAR_POSITIVE},
        {"lambda1", par->lambda[0], PAR_POSITIVE}, {"lambda2", par->lambda[1], PAR_POSITIVE},
        {"lambda3", par->lambda[2], PAR_POSITIVE},
        {"force_noise_xy", par->force_noise[0], PAR_POSITIVE},
        {"force_noise_yaw", par->force_noise[1], PAR_POSITIVE},
        {"q_dist1", par->q_dist[0], PAR_POSITIVE}, {"q_dist2", par->q_dist[1], PAR_POSITIVE},
        {"q_dist3", par->q_dist[2], PAR_POSITIVE},
        {"sigma_floor1", par->sigma_floor[0], PAR_POSITIVE},
        {"sigma_floor2", par->sigma_floor[1], PAR_POSITIVE},
        {"sigma_floor3", par->sigma_floor[2], PAR_POSITIVE},
        {"noise_memory", par->noise_memory, PAR_POSITIVE},
        {"h_obs_max", par->h_obs_max, PAR_POSITIVE}, {"h_comm_max", par->h_comm_max, PAR_POSITIVE},
        {"ref_v_max", par->ref_v_max, PAR_POSITIVE}, {"ref_a_max", par->ref_a_max, PAR_POSITIVE},
        {"ref_r_max", par->ref_r_max, PAR_POSITIVE},
        {"ref_alpha_max", par->ref_alpha_max, PAR_POSITIVE},
        {"detect_kappa", par->detect_kappa, PAR_POSITIVE},
        {"detect_h", par->detect_h, PAR_POSITIVE}, {"base_tau", par->base_tau, PAR_POSITIVE},
        {"iso_window_min", par->iso_window_min, PAR_POSITIVE},
        {"iso_memory", par->iso_memory, PAR_POSITIVE}, {"iso_z", par->iso_z, PAR_NONNEG},
        {"rho1", par->rho[0], PAR_NONNEG}, {"rho2", par->rho[1], PAR_NONNEG},
        {"rho3", par->rho[2], PAR_NONNEG}, {"width1", par->width[0], PAR_NONNEG},
        {"width2", par->width[1], PAR_NONNEG}, {"width3", par->width[2], PAR_NONNEG},
        {"rho_obs1", par->rho_obs[0], PAR_NONNEG}, {"rho_obs2", par->rho_obs[1], PAR_NONNEG},
        {"rho_obs3", par->rho_obs[2], PAR_NONNEG}, {"rho_alarm", par->rho_alarm, PAR_NONNEG},
        {"sigma_design1", par->sigma_design[0], PAR_NONNEG},
        {"sigma_design2", par->sigma_design[1], PAR_NONNEG},
        {"sigma_design3", par->sigma_design[2], PAR_NONNEG},
        {"sigma_vel1", par->sigma_vel[0], PAR_NONNEG}, {"sigma_vel2", par->sigma_vel[1], PAR_NONNEG},
        {"sigma_vel3", par->sigma_vel[2], PAR_NONNEG},
        {"t_arm", par->t_arm, PAR_NONNEG},
        {"detect_kappa_sigma", par->detect_kappa_sigma, PAR_NONNEG},
        {"t_rearm", par->t_rearm, PAR_NONNEG},
        {"iso_window_max", par->iso_window_max, PAR_NONNEG},
        {"iso_confidence_min", par->iso_confidence_min, PAR_NONNEG},
        {"iso_explained_min", par->iso_explained_min, PAR_NONNEG}};
    size_t i;
    int rule;

    for (rule = 0; rule < PAR_N_RULES; ++rule)
        for (i = 0; i < sizeof table / sizeof table[0]; ++i) {
            const double v = table[i].value;
            const int ok = rule == PAR_FINITE     ? isfinite(v)
                           : rule == PAR_POSITIVE ? isfinite(v) && v > 0.0
                                                  : isfinite(v) && v >= 0.0;
            if ((int)table[i].rule == rule && !ok) {
                snprintf(msg, msg_len, "%s = %g %s", table[i].name, v, what[rule]);
                return -1;
            }
        }
    if (par->iso_window_max < par->iso_window_min) {
        snprintf(msg, msg_len, "iso_window_max = %g must be >= iso_window_min = %g",
                 par->iso_window_max, par->iso_window_min);
        return -1;
    }
    if (par->iso_confidence_min > 1.0 || par->iso_explained_min > 1.0) {
        snprintf(msg, msg_len, "iso_confidence_min = %g and iso_explained_min = %g must be <= 1",
                 par->iso_confidence_min, par->iso_explained_min);
        return -1;
    }
    if (ceil(par->h_comm_max / par->h_obs_max * (1.0 - ROV_NSUB_SLACK)) > ROV_CTRL_MAX_SUBSTEPS) {
        snprintf(msg, msg_len,
                 "h_comm_max / h_obs_max = %g / %g needs more than %g prediction sub-steps per step",
                 par->h_comm_max, par->h_obs_max, ROV_CTRL_MAX_SUBSTEPS);
        return -1;
    }
    if (par->redundant_thruster < 1 || par->redundant_thruster > ROV_CTRL_NT) {
        snprintf(msg, msg_len, "redundant_thruster = %d must be 1..4", par->redundant_thruster);
        return -1;
    }
    if (fabs(par->T_redundant) > par->T_max) {
        snprintf(msg, msg_len, "|T_redundant| = %g exceeds T_max = %g", fabs(par->T_redundant),
                 par->T_max);
        return -1;
    }
    if (par->fdi_enabled != 0 && par->fdi_enabled != 1) {
        snprintf(msg, msg_len, "fdi_enabled = %d must be 0 or 1", par->fdi_enabled);
        return -1;
    }
    if (par->reconfig_enabled != 0 && par->reconfig_enabled != 1) {
        snprintf(msg, msg_len, "reconfig_enabled = %d must be 0 or 1", par->reconfig_enabled);
        return -1;
    }
    if (msg_len > 0)
        msg[0] = '\0';
    return 0;
}

static int is_flag(int v)
{
    return v == 0 || v == 1;
}

int rov_ctrl_check_state(const rov_ctrl *c, char *msg, size_t msg_len)
{
    int i;
    if (msg == NULL)
        msg_len = 0; /* snprintf(NULL, 0, ...) is defined: the reason is then just not kept */
    if (rov_ctrl_check_params(&c->par, msg, msg_len) != 0)
        return -1;
    if (!rov_ctrl_finite(c)) {
        snprintf(msg, msg_len, "a number of the controller state is not finite");
        return -1;
    }
    if (!is_flag(c->started) || !is_flag(c->armed) || !is_flag(c->fault_detected)
        || !is_flag(c->reconfigured)) {
        snprintf(msg, msg_len, "flags started %d, armed %d, fault_detected %d, reconfigured %d "
                 "must be 0 or 1", c->started, c->armed, c->fault_detected, c->reconfigured);
        return -1;
    }
    /* compute_command indexes T[] with fault_thruster - 1 once reconfigured */
    if (c->fault_thruster < 0 || c->fault_thruster > ROV_CTRL_NT
        || (c->fault_thruster != 0 && !c->fault_detected)
        || (c->reconfigured && c->fault_thruster == 0)) {
        snprintf(msg, msg_len, "fault_thruster = %d (detected %d, reconfigured %d) is impossible",
                 c->fault_thruster, c->fault_detected, c->reconfigured);
        return -1;
    }
    if (c->n_iso < 0 || c->n_alarms < 0 || c->n_unexplained < 0 || c->n_samples < 0.0
        || c->ref_T < 0.0) {
        snprintf(msg, msg_len, "counts (isolation %d, alarms %d, unexplained %d, samples %g) or "
                 "trajectory duration %g negative", c->n_iso, c->n_alarms, c->n_unexplained,
                 c->n_samples, c->ref_T);
        return -1;
    }
    for (i = 0; i < 3; ++i)
        if (c->P[i][0] < 0.0 || c->P[i][3] < 0.0 || c->P[i][5] < 0.0 || c->X[i][0] < 0.0
            || c->X[i][3] < 0.0 || c->X[i][5] < 0.0 || c->R_hat[i] < 0.0) {
            snprintf(msg, msg_len, "a variance of axis %d is negative", i + 1);
            return -1;
        }
    if (msg_len > 0)
        msg[0] = '\0';
    return 0;
}

static double wrap_pi(double a)
{
    /* yaw errors and innovations live in (-pi, pi]: the measured phi may be unwrapped */
    if (a > M_PI || a <= -M_PI)
        a -= 2.0 * M_PI * floor((a + M_PI) / (2.0 * M_PI));
    return a;
}

static double clip(double v, double bound)
{
    return v > bound ? bound : (v < -bound ? -bound : v);
}

/* sat(s/width) of the boundary layer; width 0 is the paper's sign(s) (item 7 of DESIGN.md 5). */
static double sat_bl(double s, double width)
{
    if (width > 0.0)
        return clip(s / width, 1.0);
    return (s > 0.0) - (s < 0.0);
}

/* |(a, b)|: the square root of the sum of squares wherever that sum neither overflows nor
 * underflows (it is then within an ulp of hypot, at a tenth of its cost), hypot elsewhere (and for
 * non-finite a, b), so no input gives a different overflow or infinity than hypot would. */
static double norm2(double a, double b)
{
    const double s2 = a * a + b * b;
    return s2 >= DBL_MIN && s2 <= DBL_MAX ? sqrt(s2) : hypot(a, b);
}

/* cos and sin of a heading phi and of phi / 2 (eq. 4's current moment is a function of
 * sin((phi - phi_c) / 2)): one sincos of phi / 2 gives all four.  cos phi = (ch - sh)(ch + sh),
 * free of the cancellation of 1 - 2 sh^2, and sin phi = 2 sh ch are within a few 1e-16 of
 * cos(phi), sin(phi).
 *
 * Bit-identity with the previous build is given up here, in heading_near, current_of, norm2 and
 * allocate, for the cost of a step (issue 10): per evaluation of eq. (4) those were a sincos, a
 * sin, an atan2 and two hypot.  Runs with sensor noise move by < 1e-11 of each signal's peak, the
 * noise-free paper scenario by < 1e-10.  A noise-free run of a vehicle at rest does not: its
 * measurement repeats to the bit or not by its last bits, a repeat is no new sample, and the
 * covariances follow which steps had one, so an ulp anywhere moves them and, through the gains,
 * the response to a later fault (in the shipped noise-free campaign 63 of 200 runs' largest
 * deviation move by more than 1e-6 and two detections by one step; replacing only hypot by sqrt
 * does the same). */
typedef struct {
    double c, s;   /* cos phi, sin phi */
    double ch, sh; /* cos(phi / 2), sin(phi / 2) */
} heading;

static heading heading_of(double phi)
{
    heading hd;
    hd.ch = cos(0.5 * phi);
    hd.sh = sin(0.5 * phi);
    hd.c = (hd.ch - hd.sh) * (hd.ch + hd.sh);
    hd.s = 2.0 * hd.sh * hd.ch;
    return hd;
}

/* Largest |phi - phi_b| / 2 heading_near turns by [rad]: its series are then exact to 1e-19. */
#define ROV_TURN_MAX (1.0 / 64.0)

/* heading_of(phi) for a phi near phi_b, whose heading hb is known: the half angles of hb turned by
 * x = (phi - phi_b) / 2 with sin x and cos x - 1 from their Taylor series (truncation below
 * x^9 / 9! and x^8 / 8!, under 1e-19 for |x| <= ROV_TURN_MAX), so the prediction's sub-steps
 * need no sincos; a larger turn takes the sincos.  Within a few 1e-16 of heading_of(phi). */
static heading heading_near(const heading *hb, double phi_b, double phi)
{
    const double x = 0.5 * (phi - phi_b), x2 = x * x;
    double sx, cm1;
    heading hd;
    if (!(fabs(x) <= ROV_TURN_MAX))
        return heading_of(phi);
    sx = x - x * x2 * (1.0 / 6.0 - x2 * (1.0 / 120.0 - x2 * (1.0 / 5040.0)));
    cm1 = -x2 * (0.5 - x2 * (1.0 / 24.0 - x2 * (1.0 / 720.0)));
    hd.sh = hb->sh + (hb->sh * cm1 + hb->ch * sx);
    hd.ch = hb->ch + (hb->ch * cm1 - hb->sh * sx);
    hd.c = (hd.ch - hd.sh) * (hd.ch + hd.sh);
    hd.s = 2.0 * hd.sh * hd.ch;
    return hd;
}

/* What eq. (4) takes from the nominal current alone, computed once per step instead of at every
 * evaluation of the model: |Vc|, the half angle of phi_c = atan2(Vcy, Vcx) by the half-angle
 * formulas on the side that has no cancellation (cos(phi_c / 2) >= 1/sqrt(2) when Vcx >= 0,
 * |sin(phi_c / 2)| >= 1/sqrt(2) otherwise), and the products of the parameters eq. (4) uses.
 * sin((phi - phi_c) / 2) from these and heading's half angles is within a few 1e-16 of the
 * atan2 and sin it replaces (not to the bit: see heading). */
typedef struct {
    double Vc;         /* |Vc| */
    double ch_c, sh_c; /* cos(phi_c / 2), sin(phi_c / 2) */
    double p5_Vcx_Vc, p5_Vcy_Vc, p8_Vc2; /* p5 Vcx |Vc|, p5 Vcy |Vc|, p8 |Vc|^2 */
} current_terms;

static current_terms current_of(const rov_ctrl_params *par)
{
    current_terms cu;
    cu.Vc = norm2(par->Vcx, par->Vcy);
    if (!(cu.Vc > 0.0)) {
        /* no current: phi_c does not matter (p8 |Vc|^2 = 0); atan2(0, 0) = 0 */
        cu.ch_c = 1.0;
        cu.sh_c = 0.0;
    } else if (par->Vcx >= 0.0) {
        cu.ch_c = sqrt(0.5 * (1.0 + par->Vcx / cu.Vc));
        cu.sh_c = par->Vcy / cu.Vc / (2.0 * cu.ch_c);
    } else {
        /* phi_c in (pi/2, pi] for Vcy >= +0, [-pi, -pi/2) for Vcy <= -0, as atan2 */
        cu.sh_c = copysign(sqrt(0.5 * (1.0 - par->Vcx / cu.Vc)), par->Vcy);
        cu.ch_c = par->Vcy / cu.Vc / (2.0 * cu.sh_c);
    }
    cu.p5_Vcx_Vc = par->p5 * par->Vcx * cu.Vc;
    cu.p5_Vcy_Vc = par->p5 * par->Vcy * cu.Vc;
    cu.p8_Vc2 = par->p8 * cu.Vc * cu.Vc;
    return cu;
}

/* [S, B, C] of eq. (2) for thrusts T: the sums K T. */
static void thrust_sbc(const double T[ROV_CTRL_NT], double sbc[3])
{
    sbc[0] = T[0] + T[1] + T[2] + T[3];
    sbc[1] = -T[0] - T[1] + T[2] + T[3];
    sbc[2] = -T[0] + T[1] - T[2] + T[3];
}

/* The generalised force of eq. (2) from [S, B, C] at heading hd. */
static void force_of_sbc(const heading *hd, const double sbc[3], double d_a, double F[3])
{
    const double S = sbc[0], B = sbc[1], C = sbc[2];
    const double ca = cos(ROV_ALPHA), sa = sin(ROV_ALPHA); /* folded by the compiler */
    const double c = hd->c, s = hd->s;
    F[0] = c * S * ca - s * B * sa;
    F[1] = s * S * ca + c * B * sa;
    F[2] = C * d_a;
}

/* eq. (2) for thrusts T at heading hd. */
static void force_of_thrusts(const heading *hd, const double T[ROV_CTRL_NT], double d_a, double F[3])
{
    double sbc[3];
    thrust_sbc(T, sbc);
    force_of_sbc(hd, sbc, d_a, F);
}

void rov_ctrl_thrust_map(double phi, const double T[ROV_CTRL_NT], double d_a, double F[3])
{
    /* eq. (2); the public form, with cos(phi) and sin(phi) themselves */
    heading hd;
    hd.c = cos(phi);
    hd.s = sin(phi);
    hd.ch = hd.sh = 0.0; /* not used by force_of_sbc */
    force_of_thrusts(&hd, T, d_a, F);
}

/* Generalised force in the world frame -> [S, B, C] in thrust units (inverse of eq. (2)). */
static void world_to_body(const heading *hd, double d_a, const double F[3], double sbc[3])
{
    const double c = hd->c, s = hd->s;
    sbc[0] = (c * F[0] + s * F[1]) / cos(ROV_ALPHA);
    sbc[1] = (-s * F[0] + c * F[1]) / sin(ROV_ALPHA);
    sbc[2] = F[2] / d_a;
}

/* The nominal velocity dynamics of eq. (4) at the estimates zp, xi with heading hd = heading of
 * zp[2] (the commanded forces g u and the disturbance estimate are added by the caller). */
static void nominal_fv(const rov_ctrl_params *par, const current_terms *cu, const heading *hd,
                       const double zp[3], const double xi[3], double a[3])
{
    const double c3 = hd->c, s3 = hd->s;
    const double xb1 = xi[0] - par->Vcx, xb2 = xi[1] - par->Vcy;
    const double Nz = norm2(xb1, xb2);
    /* sin((phi - phi_c) / 2) by the difference formula */
    const double sin_half = hd->sh * cu->ch_c - hd->ch * cu->sh_c;
    const double f4 = (par->p2 * fabs(c3) + par->p3 * fabs(s3)) / par->p1;
    const double f5 = (par->p2 * fabs(s3) + par->p3 * fabs(c3)) / par->p1;
    const double phi4 = (-par->p4 * zp[0] + cu->p5_Vcx_Vc) / par->p1;
    const double phi5 = (-par->p4 * zp[1] + cu->p5_Vcy_Vc) / par->p1;
    const double phi6 = -(cu->p8_Vc2 * sin_half + par->p9) / par->p6;
    a[0] = -f4 * xb1 * Nz + phi4;
    a[1] = -f5 * xb2 * Nz + phi5;
    a[2] = -(par->p7 / par->p6) * xi[2] * fabs(xi[2]) + phi6;
}

/* Derivative of the filter's prediction y = [xi, zh] from the nominal dynamics a = f_v at y, the
 * force F of the held thrusts at y's heading and the disturbance estimate held. */
static void pred_deriv(const rov_ctrl_params *par, const double y[6], const double a[3],
                       const double F[3], const double d_hat[3], double dy[6])
{
    dy[0] = a[0] + F[0] / par->p1 + d_hat[0];
    dy[1] = a[1] + F[1] / par->p1 + d_hat[1];
    dy[2] = a[2] + F[2] / par->p6 + d_hat[2];
    dy[3] = y[0];
    dy[4] = y[1];
    dy[5] = y[2];
}

/* The derivative of the prediction at a stage y (eq. 4 at y's heading) under the held command. */
static void pred_stage(const rov_ctrl *c, const current_terms *cu, const heading *hb,
                       const double sbc[3], const double y[6], double dy[6])
{
    const heading hs = heading_near(hb, c->zh[2], y[5]);
    double a[3], F[3];
    nominal_fv(&c->par, cu, &hs, y + 3, y, a);
    force_of_sbc(&hs, sbc, c->par.d_a, F);
    pred_deriv(&c->par, y, a, F, c->d_hat, dy);
}

/* Mean of the prediction from t to t+h: the nominal model (4) with the held command and the
 * disturbance estimate held (its random-walk model), RK4 sub-steps of at most h_obs_max.  hd is
 * the heading of zh[2], where the prediction starts, cu the current's terms, fv0 = f_v at the
 * start (compute_command's): with the command's force c->u it is the first stage. */
static void predict_mean(rov_ctrl *c, double h, const heading *hd, const current_terms *cu,
                         const double fv0[3])
{
    const rov_ctrl_params *par = &c->par;
    double y[6], k1[6], k2[6], k3[6], k4[6], yt[6], sbc[3];
    double n = ceil(h / par->h_obs_max * (1.0 - ROV_NSUB_SLACK));
    double dt;
    int i, j, ns;
    if (n < 1.0)
        n = 1.0;
    ns = (int)n;
    dt = h / n;
    for (i = 0; i < 3; ++i) {
        y[i] = c->xi[i];
        y[i + 3] = c->zh[i];
    }
    thrust_sbc(c->T_model, sbc); /* the command is held over the step */
    for (j = 0; j < ns; ++j) {
        if (j == 0)
            pred_deriv(par, y, fv0, c->u, c->d_hat, k1);
        else
            pred_stage(c, cu, hd, sbc, y, k1);
        for (i = 0; i < 6; ++i)
            yt[i] = y[i] + 0.5 * dt * k1[i];
        pred_stage(c, cu, hd, sbc, yt, k2);
        for (i = 0; i < 6; ++i)
            yt[i] = y[i] + 0.5 * dt * k2[i];
        pred_stage(c, cu, hd, sbc, yt, k3);
        for (i = 0; i < 6; ++i)
            yt[i] = y[i] + dt * k3[i];
        pred_stage(c, cu, hd, sbc, yt, k4);
        for (i = 0; i < 6; ++i)
            y[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    for (i = 0; i < 3; ++i) {
        c->xi_pred[i] = y[i];
        c->zh_pred[i] = y[i + 3];
    }
}

/* ---- Kalman filter covariances: 3x3 symmetric as [00 01 02 11 12 22] ----------------------
 * The two congruences the filter needs, F P F^T and (I - K H) X (I - K H)^T, in closed form for
 * their fixed structure.  Each is written as the general product A S A^T (row by column, sums
 * from k = 0, the off-diagonal stored as the mean of both halves) with the terms that are exact
 * zeros or exact ones left out, in the same order: the results are those of the general product to
 * the bit (up to the sign of a zero). */

/* F S F^T for the transition F = [[1, h, g], [0, 1, h], [0, 0, 1]], g = h^2 / 2 (out may be S). */
static inline void transition_congruence(double h, double g, const double S[6], double out[6])
{
    const double a = S[0], b = S[1], cc = S[2], d = S[3], e = S[4], f = S[5];
    /* rows of F S */
    const double m00 = (a + h * b) + g * cc, m01 = (b + h * d) + g * e, m02 = (cc + h * e) + g * f;
    const double m10 = b + h * cc, m11 = d + h * e, m12 = e + h * f;
    /* (F S F^T)[i][j]; [0][2] and [2][0] are the same terms, as [1][2] and [2][1]: their mean is
     * kept as the sum of both halves, so it overflows where the general product did */
    out[0] = (m00 + m01 * h) + m02 * g;
    out[1] = 0.5 * ((m01 + m02 * h) + ((m10 + m11 * h) + m12 * g));
    out[2] = 0.5 * (m02 + m02);
    out[3] = m11 + m12 * h;
    out[4] = 0.5 * (m12 + m12);
    out[5] = f;
}

/* A S A^T for the Joseph form's A = I - K H = [[1 - K0, 0, 0], [-K1, 1, 0], [-K2, 0, 1]] (out
 * may be S). */
static void joseph_congruence(const double K[3], const double S[6], double out[6])
{
    const double a = S[0], b = S[1], cc = S[2], d = S[3], e = S[4], f = S[5];
    const double m = 1.0 - K[0], k1 = -K[1], k2 = -K[2];
    /* rows of A S */
    const double m00 = m * a, m01 = m * b, m02 = m * cc;
    const double m10 = k1 * a + b, m11 = k1 * b + d, m12 = k1 * cc + e;
    const double m20 = k2 * a + cc, m21 = k2 * b + e, m22 = k2 * cc + f;
    out[0] = m00 * m;
    out[1] = 0.5 * ((m00 * k1 + m01) + m10 * m);
    out[2] = 0.5 * ((m00 * k2 + m02) + m20 * m);
    out[3] = m10 * k1 + m11;
    out[4] = 0.5 * ((m10 * k2 + m12) + (m20 * k1 + m21));
    out[5] = m20 * k2 + m22;
}

/* Time update over h: [position, velocity, disturbance] as a triple integrator (the error
 * dynamics of the filter about the nominal model, whose damping terms are small at DP speeds)
 * driven by a white disturbance rate of density q. */
static void predict_cov(rov_ctrl *c, double h)
{
    const double g = 0.5 * h * h; /* F[0][2] of F = [[1, h, h^2 / 2], [0, 1, h], [0, 0, 1]] */
    const double h2 = h * h, h3 = h2 * h, h4 = h3 * h, h5 = h4 * h;
    int i;
    for (i = 0; i < 3; ++i) {
        const double q = c->par.q_dist[i];
        double *P = c->P[i];
        transition_congruence(h, g, P, P);
        P[0] += q * h5 / 20.0;
        P[1] += q * h4 / 8.0;
        P[2] += q * h3 / 6.0;
        P[3] += q * h3 / 3.0;
        P[4] += q * h2 / 2.0;
        P[5] += q * h;
        transition_congruence(h, g, c->X[i], c->X[i]); /* noise-induced part: no process noise */
    }
}

/* P - K S K^T: the covariance after a measurement update of gain K and innovation variance S,
 * whatever H (it enters only through them) */
static void subtract_gain(double P[6], const double K[3], double S)
{
    P[0] -= K[0] * K[0] * S;
    P[1] -= K[0] * K[1] * S;
    P[2] -= K[0] * K[2] * S;
    P[3] -= K[1] * K[1] * S;
    P[4] -= K[1] * K[2] * S;
    P[5] -= K[2] * K[2] * S;
}

/* Measurement update of axis i with innovation nu and noise variance R. */
static void correct_axis(rov_ctrl *c, int i, double nu, double R)
{
    double *P = c->P[i];
    const double S = P[0] + R;
    const double K[3] = {P[0] / S, P[1] / S, P[2] / S};
    double *X = c->X[i];
    c->zh[i] = c->zh_pred[i] + K[0] * nu;
    c->xi[i] = c->xi_pred[i] + K[1] * nu;
    c->d_hat[i] += K[2] * nu;
    subtract_gain(P, K, S);
    /* Joseph form for the noise-only part: (I - K H) X (I - K H)^T + K R K^T */
    joseph_congruence(K, X, X);
    X[0] += K[0] * K[0] * R;
    X[1] += K[0] * K[1] * R;
    X[2] += K[0] * K[2] * R;
    X[3] += K[1] * K[1] * R;
    X[4] += K[1] * K[2] * R;
    X[5] += K[2] * K[2] * R;
}

/* Measurement update of axis i with a measured velocity: H = [0 1 0], innovation nu = v - xi of
 * the estimate the position update left, noise variance R.  A velocity sample ties the filter's
 * velocity to the vehicle's directly, so an acceleration step shows in it linearly in time instead
 * of quadratically through the position: the disturbance estimate follows a fault some ten times
 * sooner at 2 cm (README "Velocity aiding"). */
static void correct_axis_vel(rov_ctrl *c, int i, double nu, double R)
{
    double *P = c->P[i], *X = c->X[i];
    const double S = P[3] + R;
    const double K[3] = {P[1] / S, P[3] / S, P[4] / S};
    const double k1 = 1.0 - K[1];
    double m00, m01, m02, m11, m12, m21, m22;
    c->zh[i] += K[0] * nu;
    c->xi[i] += K[1] * nu;
    c->d_hat[i] += nu * K[2]; /* nu * K, not K * nu: a line of its own for hardening/mutants.txt */
    subtract_gain(P, K, S);
    /* Joseph form for the noise-only part, A X A^T + K R K^T with A = I - K H: the rows of
     * M = A X are X_r - K_r X_1, and (M A^T)_rq = M_rq - K_q M_r1 */
    m00 = X[0] - K[0] * X[1];
    m01 = X[1] - K[0] * X[3];
    m02 = X[2] - K[0] * X[4];
    m11 = k1 * X[3];
    m12 = k1 * X[4];
    m21 = X[4] - K[2] * X[3];
    m22 = X[5] - K[2] * X[4];
    X[0] = m00 - K[0] * m01 + K[0] * K[0] * R;
    X[1] = k1 * m01 + K[0] * K[1] * R;
    X[2] = m02 - K[2] * m01 + K[0] * K[2] * R;
    X[3] = k1 * m11 + K[1] * K[1] * R;
    X[4] = m12 - K[2] * m11 + K[1] * K[2] * R;
    X[5] = m22 - K[2] * m21 + K[2] * K[2] * R;
}

double rov_ctrl_sigma(const rov_ctrl *c, int i)
{
    const double f = c->par.sigma_floor[i];
    return c->R_hat[i] > f * f ? sqrt(c->R_hat[i]) : f;
}

/* Noise of the measured sequence from its second differences: white noise of std sigma gives
 * var(z_n - 2 z_{n-1} + z_{n-2}) = 6 sigma^2, while the motion itself contributes a h^2, some
 * 1e-6 m at DP accelerations.  A running mean that starts from sigma_design (ROV_NOISE_PRIOR
 * samples' worth) and then forgets over noise_memory seconds. */
static void update_noise(rov_ctrl *c, const double zp[3], double dt)
{
    const rov_ctrl_params *par = &c->par;
    int i;
    if (c->n_samples >= 2.0) {
        const double m = c->n_samples - 1.0 + ROV_NOISE_PRIOR;
        const double w_mem = dt / par->noise_memory < 1.0 ? dt / par->noise_memory : 1.0;
        const double w = 1.0 / m > w_mem ? 1.0 / m : w_mem;
        for (i = 0; i < 3; ++i) {
            const double e = i < 2 ? zp[i] - 2.0 * c->z_last[i] + c->z_prev[i]
                                   : wrap_pi(zp[i] - c->z_last[i]) - wrap_pi(c->z_last[i] - c->z_prev[i]);
            const double floor2 = par->sigma_floor[i] * par->sigma_floor[i];
            const double ref = c->R_hat[i] > floor2 ? c->R_hat[i] : floor2;
            double e2 = e * e / 6.0;
            /* (not while the estimate is still mostly the design point: a sensor noisier than it
             * would be clipped to it) */
            if (m > ROV_NOISE_CLIP_AFTER && e2 > ROV_NOISE_CLIP * ref)
                e2 = ROV_NOISE_CLIP * ref;
            c->R_hat[i] += w * (e2 - c->R_hat[i]);
        }
    }
    for (i = 0; i < 3; ++i) {
        c->z_prev[i] = c->z_last[i];
        c->z_last[i] = zp[i];
    }
    c->n_samples += 1.0;
}

/* ---- reference model ----------------------------------------------------------------------- */

/* Quintic from (p0, v0, a0) to (p0 + D, 0, 0) over T: coefficients of tau^0..tau^5. */
static void quintic(double p0, double v0, double a0, double D, double T, double co[6])
{
    const double T2 = T * T, T3 = T2 * T;
    co[0] = p0;
    co[1] = v0;
    co[2] = 0.5 * a0;
    if (T <= 0.0) {
        co[3] = co[4] = co[5] = 0.0;
        return;
    }
    co[3] = (20.0 * D - 12.0 * v0 * T - 3.0 * a0 * T2) / (2.0 * T3);
    co[4] = (-30.0 * D + 16.0 * v0 * T + 3.0 * a0 * T2) / (2.0 * T3 * T);
    co[5] = (12.0 * D - 6.0 * v0 * T - a0 * T2) / (2.0 * T3 * T2);
}

/* Time a move of length D from speed v0 takes within v_max, a_max: the rest-to-rest quintic's
 * peaks, plus the time to brake v0 at a_max / 2, so a move replanned mid-way stays in bounds. */
static double move_time(double D, double v0, double v_max, double a_max)
{
    double T = ROV_QUINTIC_V * D / v_max;
    const double Ta = sqrt(ROV_QUINTIC_A * D / a_max), Tv = 2.0 * fabs(v0) / a_max;
    if (Ta > T)
        T = Ta;
    if (Tv > T)
        T = Tv;
    return T;
}

/* A new trajectory from the present reference state at t towards the set point zd. */
static void ref_plan(rov_ctrl *c, double t, const double zd[3])
{
    const rov_ctrl_params *par = &c->par;
    double D[3], T_xy, T_yaw, T;
    int i;
    D[0] = zd[0] - c->z_d[0];
    D[1] = zd[1] - c->z_d[1];
    D[2] = wrap_pi(zd[2] - c->z_d[2]); /* the short way round */
    T_xy = move_time(hypot(D[0], D[1]), hypot(c->zd_dot[0], c->zd_dot[1]), par->ref_v_max,
                     par->ref_a_max);
    T_yaw = move_time(fabs(D[2]), c->zd_dot[2], par->ref_r_max, par->ref_alpha_max);
    T = T_xy > T_yaw ? T_xy : T_yaw; /* one duration: x, y and yaw arrive together */
    c->ref_t0 = t;
    c->ref_T = T;
    for (i = 0; i < 3; ++i) {
        quintic(c->z_d[i], c->zd_dot[i], c->zd_ddot[i], D[i], T, c->ref_c[i]);
        c->zd_target[i] = c->z_d[i] + D[i];
        c->zd_in[i] = zd[i];
    }
}

/* z_d, zd_dot, zd_ddot at t. */
static void ref_eval(rov_ctrl *c, double t)
{
    double tau = t - c->ref_t0;
    int i;
    if (tau >= c->ref_T) {
        for (i = 0; i < 3; ++i) {
            c->z_d[i] = c->zd_target[i];
            c->zd_dot[i] = c->zd_ddot[i] = 0.0;
        }
        return;
    }
    if (tau < 0.0)
        tau = 0.0;
    for (i = 0; i < 3; ++i) {
        const double *k = c->ref_c[i];
        c->z_d[i] = k[0] + tau * (k[1] + tau * (k[2] + tau * (k[3] + tau * (k[4] + tau * k[5]))));
        c->zd_dot[i] = k[1] + tau * (2.0 * k[2] + tau * (3.0 * k[3] + tau * (4.0 * k[4] + tau * 5.0 * k[5])));
        c->zd_ddot[i] = 2.0 * k[2] + tau * (6.0 * k[3] + tau * (12.0 * k[4] + tau * 20.0 * k[5]));
    }
}

int rov_ctrl_ref_arrived(const rov_ctrl *c)
{
    /* ref_eval pins the reference to the target, exactly, once the trajectory is over */
    int i;
    for (i = 0; i < 3; ++i)
        if (c->z_d[i] != c->zd_target[i] || c->zd_dot[i] != 0.0)
            return 0;
    return 1;
}

int rov_ctrl_fdi_state(const rov_ctrl *c)
{
    if (c->fault_thruster != 0)
        return ROV_FDI_ISOLATED;
    if (c->fault_detected)
        return ROV_FDI_ALARM;
    return c->armed ? ROV_FDI_MONITORING : ROV_FDI_IDLE;
}

/* Thrust allocation: thruster `fixed` (0-based) delivers T_fixed, the other three produce the
 * rest of F_des.  Saturation is consistent: only the demanded part is scaled, by the largest
 * factor in [0, 1] that keeps every command within T_max, so the direction of the demanded
 * generalised force is kept (the constant part from the fixed thruster is always honoured).
 *
 * The 3x3 systems [S, B, C] = K_idx x over the three free thrusters are solved in closed form (no
 * Cramer solve): K K^T = 4 I and K n = 0 for n = K_NULL, so x = K^T sbc / 4 moved along n until
 * the fixed thruster f carries nothing, x_j = (K_j . sbc - n_j n_f K_f . sbc) / 4, solves it, and
 * the fixed thruster's own force -K_f T_fixed is produced by x_j = n_j n_f T_fixed (exactly: the
 * Cramer solve gave the same, every subset of K having determinant +-4).  The free part rounds
 * differently from the Cramer solve it replaces, by an ulp or two of the thrust. */
static double allocate(const rov_ctrl_params *par, const heading *hd, const double F_des[3],
                       int fixed, double T_fixed, double T[ROV_CTRL_NT])
{
    double sbc[3], a[3], cf[3], p_fixed;
    double sigma = 1.0;
    int idx[3], n = 0, j;
    for (j = 0; j < ROV_CTRL_NT; ++j)
        if (j != fixed)
            idx[n++] = j;
    world_to_body(hd, par->d_a, F_des, sbc);
    p_fixed = K_MAP[0][fixed] * sbc[0] + K_MAP[1][fixed] * sbc[1] + K_MAP[2][fixed] * sbc[2];
    for (j = 0; j < 3; ++j) {
        const int k = idx[j];
        const double nn = K_NULL[k] * K_NULL[fixed];
        const double p_k = K_MAP[0][k] * sbc[0] + K_MAP[1][k] * sbc[1] + K_MAP[2][k] * sbc[2];
        a[j] = (p_k - nn * p_fixed) / 4.0;
        cf[j] = nn * T_fixed;
    }
    for (j = 0; j < 3; ++j) {
        const double lim = a[j] >= 0.0 ? par->T_max : -par->T_max;
        if (fabs(cf[j] + a[j]) > par->T_max && a[j] != 0.0) {
            double sj = (lim - cf[j]) / a[j];
            if (sj < 0.0)
                sj = 0.0;
            if (sj < sigma)
                sigma = sj;
        }
    }
    T[fixed] = clip(T_fixed, par->T_max);
    for (j = 0; j < 3; ++j)
        T[idx[j]] = clip(cf[j] + sigma * a[j], par->T_max);
    return sigma;
}

/* Residual of the disturbance estimate above its fault-free baseline, in body thrust units
 * [S, B, C]: a change dT of thruster k's actual thrust shows as dT K_k. */
static void residual_sbc(const rov_ctrl *c, const heading *hd, double r[3])
{
    const rov_ctrl_params *par = &c->par;
    double F[3];
    F[0] = par->p1 * (c->d_hat[0] - c->d_base[0]);
    F[1] = par->p1 * (c->d_hat[1] - c->d_base[1]);
    F[2] = par->p6 * (c->d_hat[2] - c->d_base[2]);
    world_to_body(hd, par->d_a, F, r);
}

static double dot_col(const double r[3], int k)
{
    return K_MAP[0][k] * r[0] + K_MAP[1][k] * r[1] + K_MAP[2][k] * r[2];
}

/* Move a thrust dT of thruster k out of the disturbance estimate into the explicit fault
 * estimate: d_hat + g B(phi) T_model stays the same, so the filter is not disturbed. */
static void transfer_to_fault(rov_ctrl *c, const heading *hd, int k, double dT)
{
    const rov_ctrl_params *par = &c->par;
    double Tk[ROV_CTRL_NT] = {0.0, 0.0, 0.0, 0.0}, F[3];
    Tk[k] = dT;
    force_of_thrusts(hd, Tk, par->d_a, F);
    c->d_hat[0] -= F[0] / par->p1;
    c->d_hat[1] -= F[1] / par->p1;
    c->d_hat[2] -= F[2] / par->p6;
    c->d_ctrl[0] -= F[0] / par->p1; /* the compensated part moves with it: no double count */
    c->d_ctrl[1] -= F[1] / par->p1;
    c->d_ctrl[2] -= F[2] / par->p6;
    c->fault_estimate += dT;
}

static void raise_alarm(rov_ctrl *c, double t)
{
    /* A single-thruster fault of size dT moves the yaw residual by |dT| and the translational
     * force by |dT| too; the yaw channel saw it first.  Inflating the translational filters'
     * disturbance variance by that much lets them follow the jump at once instead of at the
     * pace their random-walk model expects (covariance reset on a detected change). */
    const double a = ROV_ALARM_PRIOR * c->r_sbc[2] / c->par.p1;
    int k;
    c->P[0][5] += a * a;
    c->P[1][5] += a * a;
    c->fault_detected = 1;
    c->t_detect = t;
    c->n_alarms++;
    for (k = 0; k < ROV_CTRL_NT; ++k)
        c->J[k] = 0.0;
    c->E_iso = 0.0;
    c->n_iso = 0;
    c->isolation_confidence = 0.0;
}

/* Not a single-thruster fault: report it, take the new disturbance level as the baseline and
 * arm again after t_rearm, so nothing latches on a false alarm. */
static void clear_alarm(rov_ctrl *c, double t)
{
    int i;
    c->fault_detected = 0;
    c->n_unexplained++;
    c->armed = 0;
    c->t_armed = t + c->par.t_rearm;
    c->cusum[0] = c->cusum[1] = 0.0;
    for (i = 0; i < 3; ++i)
        c->d_base[i] = c->d_hat[i];
}

/* Detection (Prop. 7 as a statistical test), isolation (Prop. 9 made well-posed) and the fault
 * estimate of reconfiguration (16), at communication point t after the filter's correction; hd is
 * the heading of zh[2]. */
static void fdi_update(rov_ctrl *c, double t, double h, const heading *hd)
{
    const rov_ctrl_params *par = &c->par;
    double *r = c->r_sbc;
    int i, k;

    /* the yaw-moment residual's noise from the noise-only covariance of d_hat3 */
    c->sigma_C = par->p6 / par->d_a * sqrt(c->X[2][5]);
    if (!c->fault_detected) {
        if (!c->armed) {
            if (t < c->t_armed - ROV_WINDOW_EPS) {
                residual_sbc(c, hd, r);
                return;
            }
            /* arming: the present estimate is the fault-free baseline */
            c->armed = 1;
            c->cusum[0] = c->cusum[1] = 0.0;
            for (i = 0; i < 3; ++i)
                c->d_base[i] = c->d_hat[i];
        } else {
            const double g = h / par->base_tau < 1.0 ? h / par->base_tau : 1.0;
            for (i = 0; i < 3; ++i)
                c->d_base[i] += g * (c->d_hat[i] - c->d_base[i]);
        }
    }
    residual_sbc(c, hd, r); /* against the baseline as it is now */
    if (c->fault_thruster != 0) {
        const int k0 = c->fault_thruster - 1;
        const double dT = dot_col(r, k0) / 3.0;
        if (c->reconfigured) {
            /* eq. (16): the failed thruster's thrust is estimated and compensated explicitly */
            transfer_to_fault(c, hd, k0, dT);
            c->fault_estimate = clip(c->fault_estimate, par->T_max);
        } else {
            c->fault_estimate = c->T_model[k0] + dT;
        }
        return;
    }
    if (!c->fault_detected) {
        /* two-sided CUSUM on C, in N s so that its threshold does not depend on the step */
        const double ks = par->detect_kappa_sigma * c->sigma_C;
        const double kappa = par->detect_kappa > ks ? par->detect_kappa : ks;
        c->cusum[0] += (r[2] - kappa) * h;
        c->cusum[1] += (-r[2] - kappa) * h;
        for (i = 0; i < 2; ++i)
            if (c->cusum[i] < 0.0)
                c->cusum[i] = 0.0;
        if (c->cusum[0] <= par->detect_h && c->cusum[1] <= par->detect_h)
            return;
        raise_alarm(c, t);
    }

    {
        /* per-sample least squares r ~ dT_k K_k for each single-thruster hypothesis: the scalar
         * dT_k is free at every sample, so either sign, abrupt or incipient, and a yaw that
         * moves are covered; what no column explains stays in J */
        int best = 0, second = 1;
        /* the fit is made to the residual averaged over iso_memory: the translational
         * channels' estimates lag the yaw channel's, so a command that moves fast on the
         * failed thruster shows in them at different times; the mean holds the signature */
        const double gamma = exp(-h / par->iso_memory);
        for (i = 0; i < 3; ++i)
            c->r_iso[i] = c->n_iso == 0 ? r[i] : gamma * c->r_iso[i] + (1.0 - gamma) * r[i];
        {
            const double *m = c->r_iso;
            const double mm = m[0] * m[0] + m[1] * m[1] + m[2] * m[2];
            /* a residual still growing (an incipient fault) is not judged yet: the window
             * closes iso_window_max after the last time its size grew by a tenth */
            if (c->n_iso == 0 || mm > 1.21 * c->r_iso_peak2) {
                c->r_iso_peak2 = mm;
                c->t_grow = t;
            }
            for (k = 0; k < ROV_CTRL_NT; ++k) {
                const double p = dot_col(m, k);
                c->J[k] = mm - p * p / 3.0;
            }
            c->E_iso = mm;
        }
        c->n_iso++;
        if (c->J[second] < c->J[best]) {
            best = 1;
            second = 0;
        }
        for (k = 2; k < ROV_CTRL_NT; ++k) {
            if (c->J[k] < c->J[best]) {
                second = best;
                best = k;
            } else if (c->J[k] < c->J[second]) {
                second = k;
            }
        }
        c->isolation_confidence = c->J[second] > 0.0 ? 1.0 - c->J[best] / c->J[second] : 0.0;
        if (t - c->t_detect >= par->iso_window_min - ROV_WINDOW_EPS) {
            const double explained = c->E_iso > 0.0 ? 1.0 - c->J[best] / c->E_iso : 0.0;
            /* every component of the signature must stand out of its own noise: a sign that
             * noise could have made would pick the wrong thruster of a pair */
            const double cph = hd->c, sph = hd->s;
            const double vx = c->X[0][5] * par->p1 * par->p1, vy = c->X[1][5] * par->p1 * par->p1;
            const double sd_S = sqrt((cph * cph * vx + sph * sph * vy)) / cos(ROV_ALPHA);
            const double sd_B = sqrt((sph * sph * vx + cph * cph * vy)) / sin(ROV_ALPHA);
            const int significant = fabs(c->r_iso[0]) >= par->iso_z * sd_S
                                    && fabs(c->r_iso[1]) >= par->iso_z * sd_B
                                    && fabs(c->r_iso[2]) >= par->iso_z * c->sigma_C;
            if (significant && c->isolation_confidence >= par->iso_confidence_min
                && explained >= par->iso_explained_min) {
                c->fault_thruster = best + 1;
                c->t_isolate = t;
                c->fault_estimate = c->T_model[best] + dot_col(r, best) / 3.0;
                c->reconfigured = par->reconfig_enabled;
                if (c->reconfigured) {
                    /* from now on the fault estimate carries the thrust the residual held */
                    c->fault_estimate = c->T_model[best];
                    transfer_to_fault(c, hd, best, dot_col(r, best) / 3.0);
                    c->fault_estimate = clip(c->fault_estimate, par->T_max);
                }
            } else if (t - c->t_grow >= par->iso_window_max - ROV_WINDOW_EPS) {
                clear_alarm(c, t);
            }
        }
    }
}

/* The command at t from the corrected estimates and the reference: eq. (6), (7), allocation; hd is
 * the heading of zh[2], cu the current's terms.  fv = f_v at the estimates, for the prediction. */
static void compute_command(rov_ctrl *c, const heading *hd, const current_terms *cu, double fv[3])
{
    const rov_ctrl_params *par = &c->par;
    double eps[3], edot[3], a[3], F_des[3];
    int i, fixed;
    double T_fixed, alarm_sbc[3] = {0.0, 0.0, 0.0};

    for (i = 0; i < 3; ++i) {
        const double *X = c->X[i];
        const double m = i < 2 ? par->p1 : par->p6;
        /* noise std of s (eq. 6) from the noise-only covariance of [zh, xi] */
        const double var_s = X[3] + 2.0 * par->lambda[i] * X[1] + par->lambda[i] * par->lambda[i] * X[0];
        const double w_noise = par->rho[i] * m * sqrt(var_s > 0.0 ? var_s : 0.0) / par->force_noise[i < 2 ? 0 : 1];
        c->width_eff[i] = par->width[i] > w_noise ? par->width[i] : w_noise;
        eps[i] = c->zh[i] - c->z_d[i];
        edot[i] = c->xi[i] - c->zd_dot[i];
    }
    eps[2] = wrap_pi(eps[2]);
    for (i = 0; i < 3; ++i)
        c->s[i] = edot[i] + par->lambda[i] * eps[i]; /* eq. (6) with Lambda */

    nominal_fv(par, cu, hd, c->zh, c->xi, a);
    memcpy(fv, a, sizeof a);
    for (i = 0; i < 3; ++i) {
        /* eq. (7): u_eq with the estimates and the reference acceleration, plus the bounded
         * robust terms: the disturbance estimate within its bound (until a fault is isolated
         * only its fault-free baseline here, the change below), and rho sat(s/width) */
        const double v = clip(c->reconfigured ? c->d_ctrl[i] : c->d_base[i], par->rho_obs[i]);
        a[i] = -a[i] + c->zd_ddot[i] - par->lambda[i] * edot[i] - v
               - par->rho[i] * sat_bl(c->s[i], c->width_eff[i]);
    }
    F_des[0] = par->p1 * a[0];
    F_des[1] = par->p1 * a[1];
    F_des[2] = par->p6 * a[2];
    if (!c->reconfigured) {
        /* The change of the disturbance over its baseline may be a fault of a thruster not yet
         * known, and whatever share of its compensation that thruster is given is lost (and grows
         * the residual).  It is therefore allocated by the minimum-norm inverse of K over all four
         * thrusters, T = K^T [S B C] / 4 (K K^T = 4 I): a failed one takes at most three quarters,
         * the three others deliver what cancels the fault, and the residual keeps its signature
         * (README "Isolation").  Without a fault the change is the noise of the estimate and the
         * slow drift the baseline follows. */
        double Fa[3];
        Fa[0] = -par->p1 * clip(c->d_ctrl[0] - c->d_base[0], par->rho_alarm);
        Fa[1] = -par->p1 * clip(c->d_ctrl[1] - c->d_base[1], par->rho_alarm);
        Fa[2] = -par->p6 * clip(c->d_ctrl[2] - c->d_base[2], par->rho_obs[2]);
        world_to_body(hd, par->d_a, Fa, alarm_sbc);
    }

    if (c->reconfigured) {
        fixed = c->fault_thruster - 1;
        T_fixed = c->fault_estimate;
    } else {
        fixed = par->redundant_thruster - 1;
        T_fixed = par->T_redundant;
    }
    c->sat_scale = allocate(par, hd, F_des, fixed, T_fixed, c->T);
    for (i = 0; i < ROV_CTRL_NT; ++i) {
        c->T[i] = clip(c->T[i] + dot_col(alarm_sbc, i) / 4.0, par->T_max);
        c->T_model[i] = c->T[i];
    }
    if (c->reconfigured)
        c->T[fixed] = 0.0; /* the failed thruster is dropped; it still acts with fault_estimate */
    force_of_thrusts(hd, c->T_model, par->d_a, c->u);
}

/* Filter at rest at the measurement zp0, reference at zp0 heading for zd. */
static void start_at(rov_ctrl *c, double t0, const double zp0[3], const double zd[3])
{
    const rov_ctrl_params *par = &c->par;
    int i;
    for (i = 0; i < 3; ++i) {
        const double s0 = par->sigma_design[i] > par->sigma_floor[i] ? par->sigma_design[i] : par->sigma_floor[i];
        c->zh[i] = c->zh_pred[i] = zp0[i];
        c->xi[i] = c->xi_pred[i] = 0.0;
        c->d_hat[i] = c->d_ctrl[i] = 0.0;
        memset(c->P[i], 0, sizeof c->P[i]);
        memset(c->X[i], 0, sizeof c->X[i]);
        c->P[i][0] = c->X[i][0] = s0 * s0;
        c->P[i][3] = ROV_V0_STD * ROV_V0_STD;
        c->P[i][5] = ROV_D0_STD[i] * ROV_D0_STD[i];
        c->R_hat[i] = par->sigma_design[i] * par->sigma_design[i];
        c->z_last[i] = c->z_prev[i] = zp0[i];
        c->z_d[i] = zp0[i];
        c->zd_dot[i] = c->zd_ddot[i] = 0.0;
    }
    c->n_samples = 1.0;
    c->t_sample = t0;
    ref_plan(c, t0, zd);
    ref_eval(c, t0);
    {
        const heading hd = heading_of(c->zh[2]);
        const current_terms cu = current_of(par);
        double fv[3];
        compute_command(c, &hd, &cu, fv);
    }
}

void rov_ctrl_init(rov_ctrl *c, const rov_ctrl_params *par, double t0, const double zp0[3],
                   const double zd[3])
{
    memset(c, 0, sizeof *c);
    c->par = *par;
    c->par.reserved = 0;
    c->t = c->t0 = t0;
    c->t_armed = t0 + par->t_arm;
    c->t_detect = -1.0;
    c->t_isolate = -1.0;
    start_at(c, t0, zp0, zd);
}

static int all_finite(const double *v, int n)
{
    int i;
    for (i = 0; i < n; ++i)
        if (!isfinite(v[i]))
            return 0;
    return 1;
}

/* Every number of a rov_ctrl a later step reads or an importer sees (array, count): one NaN here
 * spreads to the thrusts.  rov_ctrl_finite tests them as the one block of doubles they are; the
 * list keeps that block honest (below). */
#define ROV_CTRL_NUMBERS(EACH, c)                                                                  \
    EACH(&(c)->t, 1) EACH(&(c)->t0, 1) EACH((c)->zh, 3) EACH((c)->xi, 3) EACH((c)->d_hat, 3)       \
    EACH((c)->d_ctrl, 3) EACH((c)->zh_pred, 3) EACH((c)->xi_pred, 3) EACH(&(c)->P[0][0], 18)       \
    EACH(&(c)->X[0][0], 18) EACH((c)->R_hat, 3) EACH((c)->z_last, 3) EACH((c)->z_prev, 3)          \
    EACH((c)->v_last, 3)                                                                           \
    EACH(&(c)->n_samples, 1) EACH(&(c)->t_sample, 1) EACH(&(c)->ref_t0, 1) EACH(&(c)->ref_T, 1)    \
    EACH(&(c)->ref_c[0][0], 18) EACH((c)->zd_target, 3) EACH((c)->zd_in, 3) EACH((c)->z_d, 3)      \
    EACH((c)->zd_dot, 3) EACH((c)->zd_ddot, 3) EACH((c)->s, 3) EACH((c)->width_eff, 3)             \
    EACH((c)->T, ROV_CTRL_NT) EACH((c)->T_model, ROV_CTRL_NT) EACH((c)->u, 3)                     \
    EACH(&(c)->sat_scale, 1) EACH(&(c)->t_armed, 1) EACH(&(c)->t_detect, 1)                       \
    EACH(&(c)->t_isolate, 1) EACH(&(c)->fault_estimate, 1) EACH(&(c)->isolation_confidence, 1)    \
    EACH((c)->J, ROV_CTRL_NT) EACH(&(c)->E_iso, 1) EACH((c)->d_base, 3) EACH((c)->r_sbc, 3)        \
    EACH((c)->r_iso, 3) EACH(&(c)->r_iso_peak2, 1) EACH(&(c)->t_grow, 1) EACH((c)->cusum, 2)       \
    EACH(&(c)->sigma_C, 1)

#define ROV_COUNT(v, n) +(n)

/* They are the doubles of the struct from t to sigma_C, contiguous (the struct has no padding):
 * this fails to compile when a field is added to one and not to the other. */
#define ROV_CTRL_N_NUMBERS                                                                         \
    ((offsetof(rov_ctrl, sigma_C) + sizeof(double) - offsetof(rov_ctrl, t)) / sizeof(double))
typedef char rov_ctrl_numbers_are_t_to_sigma_C
    [ROV_CTRL_N_NUMBERS == (size_t)(0 ROV_CTRL_NUMBERS(ROV_COUNT, c)) ? 1 : -1];

int rov_ctrl_finite(const rov_ctrl *c)
{
    /* The common case is one test on their sum, in memory order with eight partial sums (an
     * infinity or a NaN makes the sum non-finite); only a non-finite sum, which finite numbers can
     * also give by overflowing, is decided number by number. */
    const double *v = (const double *)((const char *)c + offsetof(rov_ctrl, t));
    const size_t n = ROV_CTRL_N_NUMBERS;
    double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0, s4 = 0.0, s5 = 0.0, s6 = 0.0, s7 = 0.0;
    size_t i;
    for (i = 0; i + 8 <= n; i += 8) {
        s0 += v[i];
        s1 += v[i + 1];
        s2 += v[i + 2];
        s3 += v[i + 3];
        s4 += v[i + 4];
        s5 += v[i + 5];
        s6 += v[i + 6];
        s7 += v[i + 7];
    }
    for (i = n - n % 8; i < n; ++i)
        s0 += v[i];
    if (isfinite(((s0 + s1) + (s2 + s3)) + ((s4 + s5) + (s6 + s7))))
        return 1;
    return all_finite(v, (int)n);
}

int rov_ctrl_init_checked(rov_ctrl *c, const rov_ctrl_params *par, double t0, const double zp0[3],
                          const double zd[3], char *msg, size_t msg_len)
{
    static const char *const name[6] = {"x", "y", "phi", "x_ref", "y_ref", "phi_ref"};
    static const char *const unit[6] = {"m", "m", "rad", "m", "m", "rad"};
    double v[6];
    int culprit[6];
    int i, n_culprits = 0, n_named = 0;
    size_t len;

    if (msg == NULL)
        msg_len = 0; /* as in rov_ctrl_check_state */
    if (msg_len > 0)
        msg[0] = '\0';
    rov_ctrl_init(c, par, t0, zp0, zd);
    if (rov_ctrl_finite(c))
        return 0;

    for (i = 0; i < 3; ++i) {
        v[i] = zp0[i];
        v[i + 3] = zd[i];
    }
    /* Which input overflows on its own?  The rest of the error path is cheap: six more inits. */
    for (i = 0; i < 6; ++i) {
        double zp1[3] = {0.0, 0.0, 0.0}, zd1[3] = {0.0, 0.0, 0.0};
        rov_ctrl probe;
        if (i < 3)
            zp1[i] = v[i];
        else
            zd1[i - 3] = v[i];
        rov_ctrl_init(&probe, par, t0, zp1, zd1);
        culprit[i] = !rov_ctrl_finite(&probe);
        n_culprits += culprit[i];
    }
    if (n_culprits == 0) /* only together (x = 1e308 with x_ref = -1e308): name all that take part */
        for (i = 0; i < 6; ++i)
            culprit[i] = v[i] != 0.0 || !isfinite(v[i]);

    snprintf(msg, msg_len, "initial command not finite:");
    for (i = 0; i < 6; ++i) {
        if (!culprit[i])
            continue;
        len = msg_len > 0 ? strlen(msg) : 0;
        if (len + 1 < msg_len)
            snprintf(msg + len, msg_len - len, "%s %s%s = %g %s", n_named == 0 ? "" : ",",
                     n_named == 0 ? (n_culprits == 1 ? "input " : "inputs ") : "", name[i], v[i],
                     unit[i]);
        ++n_named;
    }
    return -1;
}

int rov_ctrl_step(rov_ctrl *c, double t, double h, const double zp[3], const double zd[3])
{
    return rov_ctrl_step_v(c, t, h, zp, NULL, zd);
}

int rov_ctrl_step_v(rov_ctrl *c, double t, double h, const double zp[3], const double vp[3],
                    const double zd[3])
{
    /* The step works in place on a copy of what it may change, everything after the parameters
     * (a step never changes those), kept to be put back: a non-finite result leaves c as it was. */
    unsigned char saved[sizeof(rov_ctrl) - offsetof(rov_ctrl, t)];
    heading hd;
    current_terms cu;
    double fv0[3];
    int i, fresh = 0, vfresh[3] = {0, 0, 0};

    if (!(isfinite(t) && isfinite(h) && h > 0.0) || !all_finite(zp, 3) || !all_finite(zd, 3))
        return -1;
    if (vp != NULL)
        for (i = 0; i < 3; ++i)
            if (c->par.sigma_vel[i] > 0.0 && !isfinite(vp[i]))
                return -1;
    if (h > c->par.h_comm_max * (1.0 + ROV_NSUB_SLACK))
        return -2;
    memcpy(saved, (unsigned char *)c + offsetof(rov_ctrl, t), sizeof saved);
    if (!c->started) {
        /* inputs set after initialisation are a fresh measurement at t0, not a displacement */
        start_at(c, t, zp, zd);
    } else {
        /* a sensor slower than the step holds its value: only a changed value is a sample,
         * unless it stays the same for longer than any sensor's period (a noise-free
         * measurement of a vehicle at rest can repeat to the bit) */
        for (i = 0; i < 3; ++i)
            if (zp[i] != c->z_last[i])
                fresh = 1;
        if (t - c->t_sample >= ROV_MAX_SAMPLE_PERIOD - ROV_WINDOW_EPS)
            fresh = 1;
        /* a measured velocity is a sensor of its own (a DVL pings at its own rate): a sample of
         * an axis is a changed value, each used once; no repeat rule, as a velocity held at rest
         * adds nothing the positions do not give */
        if (vp != NULL)
            for (i = 0; i < 3; ++i)
                vfresh[i] = c->par.sigma_vel[i] > 0.0 && vp[i] != c->v_last[i];
    }
    if (fresh) {
        update_noise(c, zp, t - c->t_sample);
        c->t_sample = t;
        for (i = 0; i < 3; ++i) {
            const double sigma = rov_ctrl_sigma(c, i);
            const double R = sigma * sigma;
            const double nu = i < 2 ? zp[i] - c->zh_pred[i] : wrap_pi(zp[i] - c->zh_pred[i]);
            correct_axis(c, i, nu, R);
        }
    } else {
        for (i = 0; i < 3; ++i) {
            c->zh[i] = c->zh_pred[i];
            c->xi[i] = c->xi_pred[i];
        }
    }
    for (i = 0; i < 3; ++i)
        if (vfresh[i]) {
            /* after the position of the same instant, if it is new too (sequential updates of
             * independent noises are the joint update) */
            const double sv = c->par.sigma_vel[i];
            correct_axis_vel(c, i, vp[i] - c->xi[i], sv * sv);
            c->v_last[i] = vp[i];
        }
    for (i = 0; i < 3; ++i)
        if (fabs(zd[i] - c->zd_in[i]) > ROV_ZD_EPS) {
            ref_plan(c, t, zd); /* from the reference state at t: the move starts smoothly */
            break;
        }
    ref_eval(c, t);

    /* the heading estimate is final for this step: one sincos serves the detection, the command
     * and the first stage of the prediction */
    hd = heading_of(c->zh[2]);
    cu = current_of(&c->par);
    if (c->par.fdi_enabled)
        fdi_update(c, t, h, &hd);
    for (i = 0; i < 3; ++i) {
        /* the control compensates the disturbance estimate through a first-order filter of a
         * few steps (the Q-filter of a disturbance observer): a near-deadbeat estimate fed back
         * at once, with one step of exchange delay, makes a loop that rings at the Nyquist rate */
        const double g = h / (h + ROV_QFILTER_STEPS * h);
        c->d_ctrl[i] += g * (c->d_hat[i] - c->d_ctrl[i]);
    }
    compute_command(c, &hd, &cu, fv0);
    predict_mean(c, h, &hd, &cu, fv0);
    predict_cov(c, h);

    if (!rov_ctrl_finite(c)) {
        memcpy((unsigned char *)c + offsetof(rov_ctrl, t), saved, sizeof saved);
        return -1;
    }
    c->t = t + h;
    c->started = 1;
    return 0;
}
