/*
 * Fault-tolerant ROV controller: see rov_controller.h and controller_c/README.md.
 *
 * Reentrant: no globals, no allocation; all state lives in the rov_ctrl struct the caller owns.
 */
#include "rov_controller.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

/* a of eq. (2) */
#define ROV_ALPHA (M_PI / 4.0)
/* time constant of the low-pass whose snapshots give the pre-fault baseline of d_hat [s] */
#define ROV_BASE_TAU 0.5
/* spacing of those snapshots [s]: the oldest one is ROV_CTRL_HIST * this old */
#define ROV_HIST_DT 0.25
/* set-point moves smaller than this are not a reference change (disarming detection) */
#define ROV_ZD_EPS 1e-9
/* same relative slack as the plant: 0.01/0.001 must give 10 sub-steps, not 11 */
#define ROV_NSUB_SLACK 1e-9
/* slack of the isolation windows [s]: t - t_detect is a difference of communication points, so
 * after 10 steps of 10 ms it may be 0.09999999999999 and must still count as iso_window_min */
#define ROV_WINDOW_EPS 1e-12
/* detection arms once every |s_i| stays below this fraction of its threshold (Assumption 5):
 * half, so that sliding is established with a margin and not by |s_i| grazing the threshold */
#define ROV_ARM_FRACTION 0.5

/* [S, B, C] = K T (DESIGN.md section 3); column k is thruster k's body-frame signature, the
 * translational part pointing along phi - a (T1, T2) or phi + a (T3, T4), the yaw sign (-1)^k. */
static const double K_MAP[3][ROV_CTRL_NT] = {
    {1.0, 1.0, 1.0, 1.0},
    {-1.0, -1.0, 1.0, 1.0},
    {-1.0, 1.0, -1.0, 1.0},
};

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
    par->rho[2] = 2.0;
    par->width[0] = 0.05;
    par->width[1] = 0.05;
    par->width[2] = 0.1;
    par->obs_omega = 25.0;
    par->rho_obs[0] = 0.15;
    par->rho_obs[1] = 0.15;
    par->rho_obs[2] = 0.1;
    par->h_obs_max = 1e-3;
    /* designed for 10 ms; both exchange schemes keep the figures up to 25 ms, a Jacobi
     * loop at 30 ms loses the yaw axis after a fault (controller_c/README.md) */
    par->h_comm_max = 0.025;

    par->fdi_enabled = 1;
    par->reconfig_enabled = 1;
    par->s_threshold[0] = 4e-3;
    par->s_threshold[1] = 4e-3;
    par->s_threshold[2] = 4e-4;
    par->t_arm = 2.0;
    par->iso_window_min = 0.1;
    par->iso_window_max = 0.3;
    par->iso_confidence_min = 0.9;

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
        {"lambda3", par->lambda[2], PAR_POSITIVE}, {"obs_omega", par->obs_omega, PAR_POSITIVE},
        {"h_obs_max", par->h_obs_max, PAR_POSITIVE}, {"h_comm_max", par->h_comm_max, PAR_POSITIVE},
        {"s_threshold1", par->s_threshold[0], PAR_POSITIVE},
        {"s_threshold2", par->s_threshold[1], PAR_POSITIVE},
        {"s_threshold3", par->s_threshold[2], PAR_POSITIVE},
        {"iso_window_min", par->iso_window_min, PAR_POSITIVE},
        {"rho1", par->rho[0], PAR_NONNEG}, {"rho2", par->rho[1], PAR_NONNEG},
        {"rho3", par->rho[2], PAR_NONNEG}, {"width1", par->width[0], PAR_NONNEG},
        {"width2", par->width[1], PAR_NONNEG}, {"width3", par->width[2], PAR_NONNEG},
        {"rho_obs1", par->rho_obs[0], PAR_NONNEG}, {"rho_obs2", par->rho_obs[1], PAR_NONNEG},
        {"rho_obs3", par->rho_obs[2], PAR_NONNEG}, {"t_arm", par->t_arm, PAR_NONNEG},
        {"iso_window_max", par->iso_window_max, PAR_NONNEG},
        {"iso_confidence_min", par->iso_confidence_min, PAR_NONNEG}};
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
    if (par->iso_confidence_min > 1.0) {
        snprintf(msg, msg_len, "iso_confidence_min = %g must be <= 1", par->iso_confidence_min);
        return -1;
    }
    if (ceil(par->h_comm_max / par->h_obs_max * (1.0 - ROV_NSUB_SLACK)) > ROV_CTRL_MAX_SUBSTEPS) {
        snprintf(msg, msg_len,
                 "h_comm_max / h_obs_max = %g / %g needs more than %g observer sub-steps per step",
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
    if (c->hist_count < 0 || c->hist_count > ROV_CTRL_HIST || c->hist_next < 0
        || c->hist_next >= ROV_CTRL_HIST || c->n_iso < 0) {
        snprintf(msg, msg_len, "history count %d, index %d or isolation count %d out of range",
                 c->hist_count, c->hist_next, c->n_iso);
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

void rov_ctrl_thrust_map(double phi, const double T[ROV_CTRL_NT], double d_a, double F[3])
{
    /* eq. (2) */
    const double S = T[0] + T[1] + T[2] + T[3];
    const double B = -T[0] - T[1] + T[2] + T[3];
    const double C = -T[0] + T[1] - T[2] + T[3];
    const double ca = cos(ROV_ALPHA), sa = sin(ROV_ALPHA);
    const double c = cos(phi), s = sin(phi);
    F[0] = c * S * ca - s * B * sa;
    F[1] = s * S * ca + c * B * sa;
    F[2] = C * d_a;
}

/* Generalised force in the world frame -> [S, B, C] in thrust units (inverse of eq. (2)). */
static void world_to_body(double phi, double d_a, const double F[3], double sbc[3])
{
    const double c = cos(phi), s = sin(phi);
    sbc[0] = (c * F[0] + s * F[1]) / cos(ROV_ALPHA);
    sbc[1] = (-s * F[0] + c * F[1]) / sin(ROV_ALPHA);
    sbc[2] = F[2] / d_a;
}

/* The nominal velocity dynamics of eq. (4) with the estimates xi in place of z4..z6 (the
 * commanded forces g u and the disturbance estimate are added by the caller). */
static void nominal_fv(const rov_ctrl_params *par, const double zp[3], const double xi[3],
                       double a[3])
{
    const double c3 = cos(zp[2]), s3 = sin(zp[2]);
    const double xb1 = xi[0] - par->Vcx, xb2 = xi[1] - par->Vcy;
    const double Nz = hypot(xb1, xb2);
    const double Vc = hypot(par->Vcx, par->Vcy);
    const double phi_c = atan2(par->Vcy, par->Vcx);
    const double f4 = (par->p2 * fabs(c3) + par->p3 * fabs(s3)) / par->p1;
    const double f5 = (par->p2 * fabs(s3) + par->p3 * fabs(c3)) / par->p1;
    const double phi4 = (-par->p4 * zp[0] + par->p5 * par->Vcx * Vc) / par->p1;
    const double phi5 = (-par->p4 * zp[1] + par->p5 * par->Vcy * Vc) / par->p1;
    const double phi6 = -(par->p8 * Vc * Vc * sin((zp[2] - phi_c) / 2.0) + par->p9) / par->p6;
    a[0] = -f4 * xb1 * Nz + phi4;
    a[1] = -f5 * xb2 * Nz + phi5;
    a[2] = -(par->p7 / par->p6) * xi[2] * fabs(xi[2]) + phi6;
}

/* Derivative of the observer's prediction y = [xi, zp] under held thrusts and disturbance. */
static void obs_deriv(const rov_ctrl_params *par, const double y[6], const double T[ROV_CTRL_NT],
                      const double d_hat[3], double dy[6])
{
    double a[3], F[3];
    nominal_fv(par, y + 3, y, a);
    rov_ctrl_thrust_map(y[5], T, par->d_a, F);
    dy[0] = a[0] + F[0] / par->p1 + d_hat[0];
    dy[1] = a[1] + F[1] / par->p1 + d_hat[1];
    dy[2] = a[2] + F[2] / par->p6 + d_hat[2];
    dy[3] = y[0];
    dy[4] = y[1];
    dy[5] = y[2];
}

/* Predict xi and z_p from t to t+h (RK4 sub-steps of at most h_obs_max): this is the integral of
 * w_dot = f(z_p, xi) + g u + d_hat - L1 xi of the reduced-order observer with z_p between samples
 * extrapolated by the estimate itself, so the next sample corrects xi by L1 (z_p - z_p_pred). */
static void obs_predict(rov_ctrl *c, double h)
{
    const rov_ctrl_params *par = &c->par;
    double y[6], k1[6], k2[6], k3[6], k4[6], yt[6];
    double n = ceil(h / par->h_obs_max * (1.0 - ROV_NSUB_SLACK));
    double dt;
    int i, j, ns;
    if (n < 1.0)
        n = 1.0;
    ns = (int)n;
    dt = h / n;
    for (i = 0; i < 3; ++i) {
        y[i] = c->xi[i];
        y[i + 3] = c->zp_pred[i];
    }
    for (j = 0; j < ns; ++j) {
        obs_deriv(par, y, c->T_model, c->d_hat, k1);
        for (i = 0; i < 6; ++i)
            yt[i] = y[i] + 0.5 * dt * k1[i];
        obs_deriv(par, yt, c->T_model, c->d_hat, k2);
        for (i = 0; i < 6; ++i)
            yt[i] = y[i] + 0.5 * dt * k2[i];
        obs_deriv(par, yt, c->T_model, c->d_hat, k3);
        for (i = 0; i < 6; ++i)
            yt[i] = y[i] + dt * k3[i];
        obs_deriv(par, yt, c->T_model, c->d_hat, k4);
        for (i = 0; i < 6; ++i)
            y[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    for (i = 0; i < 3; ++i) {
        c->xi_pred[i] = y[i];
        c->zp_pred[i] = y[i + 3];
        c->d_pred[i] = c->d_hat[i];
    }
}

/* Solve the 3x3 system M x = b by Cramer's rule (M is a column subset of K: det = +-4). */
static int solve3(double M[3][3], const double b[3], double x[3])
{
    const double det = M[0][0] * (M[1][1] * M[2][2] - M[1][2] * M[2][1]) -
                       M[0][1] * (M[1][0] * M[2][2] - M[1][2] * M[2][0]) +
                       M[0][2] * (M[1][0] * M[2][1] - M[1][1] * M[2][0]);
    int col, r, k;
    if (fabs(det) < 1e-12) /* exactly 0 or +-4 here: any threshold between serves */
        return -1;
    for (col = 0; col < 3; ++col) {
        double A[3][3];
        for (r = 0; r < 3; ++r)
            for (k = 0; k < 3; ++k)
                A[r][k] = (k == col) ? b[r] : M[r][k];
        x[col] = (A[0][0] * (A[1][1] * A[2][2] - A[1][2] * A[2][1]) -
                  A[0][1] * (A[1][0] * A[2][2] - A[1][2] * A[2][0]) +
                  A[0][2] * (A[1][0] * A[2][1] - A[1][1] * A[2][0])) /
                 det;
    }
    return 0;
}

/* Thrust allocation: thruster `fixed` (0-based) delivers T_fixed, the other three produce the
 * rest of F_des.  Saturation is consistent: only the demanded part is scaled, by the largest
 * factor in [0, 1] that keeps every command within T_max, so the direction of the demanded
 * generalised force is kept (the constant part from the fixed thruster is always honoured). */
static double allocate(const rov_ctrl_params *par, double phi, const double F_des[3], int fixed,
                       double T_fixed, double T[ROV_CTRL_NT])
{
    double sbc[3], M[3][3], a[3], cf[3], bf[3];
    double sigma = 1.0;
    int idx[3], n = 0, j, r;
    for (j = 0; j < ROV_CTRL_NT; ++j)
        if (j != fixed)
            idx[n++] = j;
    for (r = 0; r < 3; ++r) {
        for (j = 0; j < 3; ++j)
            M[r][j] = K_MAP[r][idx[j]];
        bf[r] = -K_MAP[r][fixed] * T_fixed;
    }
    world_to_body(phi, par->d_a, F_des, sbc);
    if (solve3(M, sbc, a) != 0 || solve3(M, bf, cf) != 0) {
        /* cannot happen (det = +-4 for every column subset); keep a defined command */
        a[0] = a[1] = a[2] = 0.0;
        cf[0] = cf[1] = cf[2] = 0.0;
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

/* Residual generalised force above the pre-fault baseline, in body thrust units [S, B, C]. */
static void residual_sbc(const rov_ctrl *c, double phi, double r[3])
{
    const rov_ctrl_params *par = &c->par;
    double F[3];
    F[0] = par->p1 * (c->d_hat[0] - c->d_base[0]);
    F[1] = par->p1 * (c->d_hat[1] - c->d_base[1]);
    F[2] = par->p6 * (c->d_hat[2] - c->d_base[2]);
    world_to_body(phi, par->d_a, F, r);
}

static double dot_col(const double r[3], int k)
{
    return K_MAP[0][k] * r[0] + K_MAP[1][k] * r[1] + K_MAP[2][k] * r[2];
}

/* Move a thrust dT of thruster k out of the disturbance estimate into the explicit fault
 * estimate: d_hat + g B(phi) T_model stays the same, so the observer is not disturbed. */
static void transfer_to_fault(rov_ctrl *c, int k, double dT, double phi)
{
    const rov_ctrl_params *par = &c->par;
    double Tk[ROV_CTRL_NT] = {0.0, 0.0, 0.0, 0.0}, F[3];
    Tk[k] = dT;
    rov_ctrl_thrust_map(phi, Tk, par->d_a, F);
    c->d_hat[0] -= F[0] / par->p1;
    c->d_hat[1] -= F[1] / par->p1;
    c->d_hat[2] -= F[2] / par->p6;
    c->fault_estimate += dT;
}

/* Prop. 7 (detection) and Prop. 9 made well-posed (isolation), at communication point t. */
static void fdi_update(rov_ctrl *c, double t, double h, const double zp[3])
{
    const rov_ctrl_params *par = &c->par;
    double r[3];
    int i, k;

    if (!c->fault_detected) {
        int small = 1, over = 0;
        const double g = h / ROV_BASE_TAU < 1.0 ? h / ROV_BASE_TAU : 1.0;
        for (i = 0; i < 3; ++i) {
            c->d_lp[i] += g * (c->d_hat[i] - c->d_lp[i]);
            if (fabs(c->s[i]) > ROV_ARM_FRACTION * par->s_threshold[i])
                small = 0;
            if (fabs(c->s[i]) > par->s_threshold[i])
                over = 1;
        }
        if (t >= c->t_hist) {
            for (i = 0; i < 3; ++i)
                c->hist[c->hist_next][i] = c->d_lp[i];
            c->hist_next = (c->hist_next + 1) % ROV_CTRL_HIST;
            if (c->hist_count < ROV_CTRL_HIST)
                c->hist_count++;
            c->t_hist = t + ROV_HIST_DT;
        }
        /* Assumption 5: only once a sliding motion is established does s != 0 mean a fault */
        if (!c->armed) {
            if (small) {
                if (c->t_sliding_since < 0.0)
                    c->t_sliding_since = t;
                if (t - c->t_sliding_since >= par->t_arm)
                    c->armed = 1;
            } else {
                c->t_sliding_since = -1.0;
            }
        } else if (over) {
            /* the baseline is the oldest snapshot, taken before the fault took effect */
            const int oldest = c->hist_count < ROV_CTRL_HIST ? 0 : c->hist_next;
            c->fault_detected = 1;
            c->t_detect = t;
            for (i = 0; i < 3; ++i)
                c->d_base[i] = c->hist_count > 0 ? c->hist[oldest][i] : c->d_lp[i];
            for (k = 0; k < ROV_CTRL_NT; ++k)
                c->J[k] = 0.0;
            c->n_iso = 0;
        }
    }
    if (!c->fault_detected)
        return;

    residual_sbc(c, zp[2], r);
    if (c->fault_thruster == 0) {
        /* per-sample least squares r ~ dT_k K_k for each single-thruster hypothesis: the scalar
         * dT_k is free at every sample, so either sign, abrupt or incipient, and a yaw that moves
         * (the residual is taken in the body frame at the current phi) are all covered */
        const double rr = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
        int best = 0, second = 1;
        for (k = 0; k < ROV_CTRL_NT; ++k) {
            const double p = dot_col(r, k);
            c->J[k] += rr - p * p / 3.0;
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
        if (t - c->t_detect >= par->iso_window_min - ROV_WINDOW_EPS &&
            (c->isolation_confidence >= par->iso_confidence_min ||
             t - c->t_detect >= par->iso_window_max - ROV_WINDOW_EPS)) {
            c->fault_thruster = best + 1;
            c->t_isolate = t;
            c->fault_estimate = c->T_model[best];
            c->reconfigured = par->reconfig_enabled;
        }
    }
    if (c->fault_thruster != 0) {
        const int k0 = c->fault_thruster - 1;
        const double dT = dot_col(r, k0) / 3.0;
        if (c->reconfigured) {
            /* eq. (16): the failed thruster's thrust is estimated and compensated explicitly */
            transfer_to_fault(c, k0, dT, zp[2]);
            c->fault_estimate = clip(c->fault_estimate, par->T_max);
        } else {
            c->fault_estimate = c->T_model[k0] + dT;
        }
    }
}

/* The command at t from z_p(t) and the corrected estimates: eq. (6), (7), allocation. */
static void compute_command(rov_ctrl *c, const double zp[3], const double zd[3])
{
    const rov_ctrl_params *par = &c->par;
    double eps[3], a[3], F_des[3];
    int i, fixed;
    double T_fixed;

    eps[0] = zp[0] - zd[0];
    eps[1] = zp[1] - zd[1];
    eps[2] = wrap_pi(zp[2] - zd[2]);
    for (i = 0; i < 3; ++i)
        c->s[i] = c->xi[i] + par->lambda[i] * eps[i]; /* eq. (6) with Lambda, zd_dot = 0 */

    nominal_fv(par, zp, c->xi, a);
    for (i = 0; i < 3; ++i) {
        /* eq. (7): u_eq with the estimates (zd_dot = zd_ddot = 0) plus the bounded robust
         * terms: the observer's disturbance estimate within its bound, and rho sat(s/width) */
        const double v = clip(c->d_hat[i], par->rho_obs[i]);
        a[i] = -a[i] - par->lambda[i] * c->xi[i] - v - par->rho[i] * sat_bl(c->s[i], par->width[i]);
    }
    F_des[0] = par->p1 * a[0];
    F_des[1] = par->p1 * a[1];
    F_des[2] = par->p6 * a[2];

    if (c->reconfigured) {
        fixed = c->fault_thruster - 1;
        T_fixed = c->fault_estimate;
    } else {
        fixed = par->redundant_thruster - 1;
        T_fixed = par->T_redundant;
    }
    c->sat_scale = allocate(par, zp[2], F_des, fixed, T_fixed, c->T);
    for (i = 0; i < ROV_CTRL_NT; ++i)
        c->T_model[i] = c->T[i];
    if (c->reconfigured)
        c->T[fixed] = 0.0; /* the failed thruster is dropped; it still acts with fault_estimate */
    rov_ctrl_thrust_map(zp[2], c->T_model, par->d_a, c->u);
}

void rov_ctrl_init(rov_ctrl *c, const rov_ctrl_params *par, double t0, const double zp0[3],
                   const double zd[3])
{
    int i;
    memset(c, 0, sizeof *c);
    c->par = *par;
    c->par.reserved = 0;
    c->L1 = 2.0 * par->obs_omega;
    c->L2 = par->obs_omega * par->obs_omega;
    c->t = t0;
    for (i = 0; i < 3; ++i) {
        c->zp_pred[i] = zp0[i];
        c->zd_prev[i] = zd[i];
    }
    c->t_sliding_since = -1.0;
    c->t_detect = -1.0;
    c->t_isolate = -1.0;
    c->t_hist = t0;
    compute_command(c, zp0, zd);
}

static int all_finite(const double *v, int n)
{
    int i;
    for (i = 0; i < n; ++i)
        if (!isfinite(v[i]))
            return 0;
    return 1;
}

int rov_ctrl_finite(const rov_ctrl *c)
{
    /* everything a later step reads or an importer sees: one NaN here spreads to the thrusts */
    return isfinite(c->L1) && isfinite(c->L2) && isfinite(c->t) && all_finite(c->xi_pred, 3)
           && all_finite(c->d_pred, 3) && all_finite(c->zp_pred, 3) && all_finite(c->zd_prev, 3)
           && all_finite(c->xi, 3) && all_finite(c->d_hat, 3) && all_finite(c->s, 3)
           && all_finite(c->T, ROV_CTRL_NT) && all_finite(c->T_model, ROV_CTRL_NT)
           && all_finite(c->u, 3) && isfinite(c->sat_scale) && isfinite(c->t_sliding_since)
           && isfinite(c->t_detect) && isfinite(c->t_isolate) && isfinite(c->fault_estimate)
           && isfinite(c->isolation_confidence) && all_finite(c->J, ROV_CTRL_NT)
           && all_finite(c->d_lp, 3) && all_finite(&c->hist[0][0], 3 * ROV_CTRL_HIST)
           && isfinite(c->t_hist) && all_finite(c->d_base, 3);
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
    rov_ctrl n; /* work on a copy: a non-finite result leaves c as it was */
    double nu[3];
    int i;
    /* memcpy, not assignment: padding is copied too, so a state is byte-for-byte reproducible */
    memcpy(&n, c, sizeof n);

    if (!(isfinite(t) && isfinite(h) && h > 0.0) || !all_finite(zp, 3) || !all_finite(zd, 3))
        return -1;
    if (h > c->par.h_comm_max * (1.0 + ROV_NSUB_SLACK))
        return -2;
    if (!n.started) {
        /* inputs set after initialisation are a fresh measurement at t0, not a displacement */
        for (i = 0; i < 3; ++i)
            n.zp_pred[i] = zp[i];
    }
    /* correction: xi = w + L1 z_p, d_hat = w2 + L2 z_p with the new sample */
    for (i = 0; i < 3; ++i)
        nu[i] = zp[i] - n.zp_pred[i];
    nu[2] = wrap_pi(nu[2]);
    for (i = 0; i < 3; ++i) {
        n.xi[i] = n.xi_pred[i] + n.L1 * nu[i];
        n.d_hat[i] = n.d_pred[i] + n.L2 * nu[i];
        n.zp_pred[i] = zp[i];
    }
    if (n.started && !n.fault_detected)
        for (i = 0; i < 3; ++i)
            if (fabs(zd[i] - n.zd_prev[i]) > ROV_ZD_EPS) {
                /* a set-point move restarts the reaching phase (Assumption 5) */
                n.armed = 0;
                n.t_sliding_since = -1.0;
            }

    compute_command(&n, zp, zd); /* s at t, needed by detection */
    if (n.par.fdi_enabled) {
        fdi_update(&n, t, h, zp);
        compute_command(&n, zp, zd); /* with the updated estimates / reconfiguration */
    }
    obs_predict(&n, h);

    if (!rov_ctrl_finite(&n))
        return -1;
    for (i = 0; i < 3; ++i)
        n.zd_prev[i] = zd[i];
    n.t = t + h;
    n.started = 1;
    memcpy(c, &n, sizeof n);
    return 0;
}
