/*
 * Unit tests of controller_c/rov_controller.c, independent of the plant code: parameter checks,
 * the thrust map against hand-derived values, allocation (redundant thruster held, demanded force
 * produced, saturation within T_max keeping the direction), the step contract (state untouched on
 * bad input, Gauss-Seidel semantics), the observer against a model integrated here (exact
 * velocities recovered without differentiation, a constant disturbance estimated), the noise
 * estimate and the gains and covariances that follow from it, detection/isolation/reconfiguration
 * of a stuck thruster of every index, an unexplained disturbance cleared before a real fault, the
 * reference model of a move (limits, arrival, detection kept armed).
 * Built and run by tests/test_controller_core.py; one line per failed check, exit 1 on failure.
 */
#include "rov_controller.h"

#include <float.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "check.h"

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

static const double SQ = 0.70710678118654752440; /* cos(pi/4) = sin(pi/4) */

/* ---- a model of eq. (1)-(2) written here, so the observer is checked against other code ---- */

typedef struct {
    double p[9], Vcx, Vcy, d_a;
    int stuck;       /* 0 or 1..4 */
    double T_stuck;  /* actual thrust of the stuck thruster */
    double F_extra[3]; /* an extra constant generalised force [N, N, N m] */
} model;

static void model_nominal(model *m)
{
    const double p[9] = {3000.0, 807.0, 1345.0, 10.8, 923.0, 1000.0, 738.0, 336.0, 50.0};
    memcpy(m->p, p, sizeof p);
    m->Vcx = m->Vcy = 0.1;
    m->d_a = 1.3 * SQ;
    m->stuck = 0;
    m->T_stuck = 0.0;
    m->F_extra[0] = m->F_extra[1] = m->F_extra[2] = 0.0;
}

static void model_deriv(const model *m, const double z[6], const double Tc[4], double dz[6])
{
    double T[4];
    int i;
    for (i = 0; i < 4; ++i)
        T[i] = (m->stuck == i + 1) ? m->T_stuck : Tc[i];
    {
        const double S = T[0] + T[1] + T[2] + T[3], B = -T[0] - T[1] + T[2] + T[3];
        const double C = -T[0] + T[1] - T[2] + T[3];
        const double c = cos(z[2]), s = sin(z[2]);
        const double Tx = c * S * SQ - s * B * SQ + m->F_extra[0];
        const double Ty = s * S * SQ + c * B * SQ + m->F_extra[1];
        const double Mz = C * m->d_a + m->F_extra[2];
        const double Vx = z[3] - m->Vcx, Vy = z[4] - m->Vcy, V = hypot(Vx, Vy);
        const double Vc = hypot(m->Vcx, m->Vcy), phic = atan2(m->Vcy, m->Vcx);
        const double *p = m->p;
        dz[0] = z[3];
        dz[1] = z[4];
        dz[2] = z[5];
        dz[3] = (Tx - (p[1] * fabs(c) + p[2] * fabs(s)) * Vx * V - p[3] * z[0] + p[4] * m->Vcx * Vc) / p[0];
        dz[4] = (Ty - (p[1] * fabs(s) + p[2] * fabs(c)) * Vy * V - p[3] * z[1] + p[4] * m->Vcy * Vc) / p[0];
        dz[5] = (Mz - p[6] * z[5] * fabs(z[5]) - p[7] * Vc * Vc * sin((z[2] - phic) / 2.0) - p[8]) / p[5];
    }
}

static void model_step(const model *m, double z[6], const double T[4], double h)
{
    const int n = 10;
    const double dt = h / n;
    double k1[6], k2[6], k3[6], k4[6], zt[6];
    int j, i;
    for (j = 0; j < n; ++j) {
        model_deriv(m, z, T, k1);
        for (i = 0; i < 6; ++i) zt[i] = z[i] + 0.5 * dt * k1[i];
        model_deriv(m, zt, T, k2);
        for (i = 0; i < 6; ++i) zt[i] = z[i] + 0.5 * dt * k2[i];
        model_deriv(m, zt, T, k3);
        for (i = 0; i < 6; ++i) zt[i] = z[i] + dt * k3[i];
        model_deriv(m, zt, T, k4);
        for (i = 0; i < 6; ++i) z[i] += dt / 6.0 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
    }
}

typedef struct {
    double e_max[3];     /* max |z_v - xi| after t_from */
    double err_end[3];   /* |z_p - z_d| at the end */
    double T_abs_max;
} loop_stats;

/* Gauss-Seidel loop of the controller with the model above, h = 10 ms. */
static void closed_loop(rov_ctrl *c, const rov_ctrl_params *par, model *m, double t_end,
                        double t_from, const double zd[3], loop_stats *st)
{
    const double h = 0.01;
    double z[6] = {0, 0, 0, 0, 0, 0};
    long n, nsteps = lround(t_end / h);
    int i;
    memset(st, 0, sizeof *st);
    rov_ctrl_init(c, par, 0.0, z, zd);
    for (n = 0; n < nsteps; ++n) {
        const double t = n * h;
        CHECK(rov_ctrl_step(c, t, h, z, zd) == 0, "step at t = %g", t);
        for (i = 0; i < 4; ++i)
            if (fabs(c->T[i]) > st->T_abs_max) st->T_abs_max = fabs(c->T[i]);
        if (t >= t_from)
            for (i = 0; i < 3; ++i)
                if (fabs(z[3 + i] - c->xi[i]) > st->e_max[i]) st->e_max[i] = fabs(z[3 + i] - c->xi[i]);
        model_step(m, z, c->T, h);
    }
    for (i = 0; i < 3; ++i)
        st->err_end[i] = fabs(z[i] - zd[i]);
}

/* ---- tests ---------------------------------------------------------------------------------- */

static void test_params(void)
{
    rov_ctrl_params par, bad;
    char msg[256];
    struct {
        const char *name;
        double *field;
        double value;
    } cases[] = {
        {"lambda1", &bad.lambda[0], 0.0}, {"lambda3", &bad.lambda[2], -1.0},
        {"q_dist2", &bad.q_dist[1], 0.0}, {"width2", &bad.width[1], -0.1},
        {"sigma_floor3", &bad.sigma_floor[2], 0.0}, {"sigma_design1", &bad.sigma_design[0], -0.01},
        {"noise_memory", &bad.noise_memory, 0.0}, {"ref_a_max", &bad.ref_a_max, 0.0},
        {"ref_r_max", &bad.ref_r_max, -1.0}, {"detect_h", &bad.detect_h, 0.0},
        {"base_tau", &bad.base_tau, NAN}, {"iso_memory", &bad.iso_memory, 0.0},
        {"force_noise_yaw", &bad.force_noise[1], 0.0}, {"iso_explained_min", &bad.iso_explained_min, 2.0},
        {"rho_obs3", &bad.rho_obs[2], NAN}, {"rho1", &bad.rho[0], -1.0},
        {"p1", &bad.p1, 0.0}, {"p6", &bad.p6, -5.0}, {"d_a", &bad.d_a, 0.0},
        {"T_max", &bad.T_max, 0.0}, {"h_obs_max", &bad.h_obs_max, 0.0},
        {"h_comm_max", &bad.h_comm_max, -1.0}, {"detect_kappa", &bad.detect_kappa, 0.0},
        {"Vcx", &bad.Vcx, INFINITY}, {"iso_window_min", &bad.iso_window_min, 0.0},
        {"iso_confidence_min", &bad.iso_confidence_min, 1.5},
        {"T_redundant", &bad.T_redundant, 3500.0},
        {"iso_window_max", &bad.iso_window_max, 0.05},
    };
    size_t i;
    rov_ctrl_default_params(&par);
    CHECK(rov_ctrl_check_params(&par, msg, sizeof msg) == 0, "defaults refused: %s", msg);
    for (i = 0; i < sizeof cases / sizeof cases[0]; ++i) {
        bad = par;
        *cases[i].field = cases[i].value;
        CHECK(rov_ctrl_check_params(&bad, msg, sizeof msg) != 0, "%s = %g accepted", cases[i].name,
              cases[i].value);
        CHECK(strstr(msg, cases[i].name) != NULL, "message for %s does not name it: %s",
              cases[i].name, msg);
    }
    bad = par;
    bad.redundant_thruster = 5;
    CHECK(rov_ctrl_check_params(&bad, msg, sizeof msg) != 0 && strstr(msg, "redundant_thruster"),
          "redundant_thruster 5: %s", msg);
    bad = par;
    bad.fdi_enabled = 2;
    CHECK(rov_ctrl_check_params(&bad, msg, sizeof msg) != 0 && strstr(msg, "fdi_enabled"),
          "fdi_enabled 2: %s", msg);
    /* finite and > 0, but a step would need 2.5e297 observer sub-steps (never ending, and the
     * sub-step count does not fit an int) */
    bad = par;
    bad.h_obs_max = 1e-300;
    CHECK(rov_ctrl_check_params(&bad, msg, sizeof msg) != 0 && strstr(msg, "h_obs_max"),
          "h_obs_max 1e-300: %s", msg);
    /* exactly at the bound is accepted: 0.025 / 2.5e-8 = 1e6 sub-steps */
    bad = par;
    bad.h_obs_max = bad.h_comm_max / ROV_CTRL_MAX_SUBSTEPS;
    CHECK(rov_ctrl_check_params(&bad, msg, sizeof msg) == 0, "h_obs_max at the bound refused: %s",
          msg);
    bad.h_obs_max *= 0.99;
    CHECK(rov_ctrl_check_params(&bad, msg, sizeof msg) != 0, "h_obs_max below the bound accepted");
}

/* A struct that did not come from init/step (an FMU state from a file) is checked before use. */
static void test_check_state(void)
{
    rov_ctrl_params par;
    rov_ctrl c, bad;
    char msg[256];
    const double zp[3] = {0.1, -0.2, 0.3}, zd[3] = {1.0, 1.0, M_PI / 6};
    int k;
    rov_ctrl_default_params(&par);
    rov_ctrl_init(&c, &par, 0.0, zp, zd);
    for (k = 0; k < 10; ++k)
        rov_ctrl_step(&c, 0.01 * k, 0.01, zp, zd);
    CHECK(rov_ctrl_check_state(&c, msg, sizeof msg) == 0, "a stepped controller refused: %s", msg);

    bad = c;
    bad.reconfigured = 1; /* reconfigured without an isolated thruster: T[-1] */
    CHECK(rov_ctrl_check_state(&bad, msg, sizeof msg) != 0 && strstr(msg, "fault_thruster"),
          "reconfigured with fault_thruster 0: %s", msg);
    bad = c;
    bad.fault_detected = 1;
    bad.fault_thruster = 5;
    CHECK(rov_ctrl_check_state(&bad, msg, sizeof msg) != 0, "fault_thruster 5 accepted");
    bad = c;
    bad.fault_thruster = 2; /* isolated but never detected */
    CHECK(rov_ctrl_check_state(&bad, msg, sizeof msg) != 0, "isolated without detection accepted");
    bad = c;
    bad.n_alarms = -1;
    CHECK(rov_ctrl_check_state(&bad, msg, sizeof msg) != 0 && strstr(msg, "counts"),
          "n_alarms -1: %s", msg);
    bad = c;
    bad.P[2][5] = -1.0; /* a negative variance would give a NaN gain */
    CHECK(rov_ctrl_check_state(&bad, msg, sizeof msg) != 0 && strstr(msg, "variance"),
          "negative variance: %s", msg);
    bad = c;
    bad.armed = 7;
    CHECK(rov_ctrl_check_state(&bad, msg, sizeof msg) != 0, "armed 7 accepted");
    bad = c;
    bad.par.redundant_thruster = 0;
    CHECK(rov_ctrl_check_state(&bad, msg, sizeof msg) != 0 && strstr(msg, "redundant_thruster"),
          "redundant_thruster 0: %s", msg);
    bad = c;
    bad.xi_pred[1] = NAN;
    CHECK(rov_ctrl_check_state(&bad, msg, sizeof msg) != 0 && strstr(msg, "finite"),
          "NaN prediction: %s", msg);
    CHECK(rov_ctrl_check_state(&bad, NULL, 0) != 0, "NaN prediction with no message buffer");
}

static void test_thrust_map(void)
{
    const double d_a = 0.9;
    double F[3];
    const double T1[4] = {1, 0, 0, 0}, T3[4] = {0, 0, 1, 0}, null[4] = {1, -1, -1, 1};
    /* T1 at phi = 0: S = 1, B = -1, C = -1 -> Tx = cos a, Ty = -sin a (direction phi - a) */
    rov_ctrl_thrust_map(0.0, T1, d_a, F);
    CHECK_CLOSE(F[0], SQ, 1e-15, "Tx of T1");
    CHECK_CLOSE(F[1], -SQ, 1e-15, "Ty of T1");
    CHECK_CLOSE(F[2], -d_a, 1e-15, "Mz of T1");
    /* T3 at phi = 30 deg points along phi + a = 75 deg, yaw sign - */
    rov_ctrl_thrust_map(M_PI / 6, T3, d_a, F);
    CHECK_CLOSE(F[0], cos(M_PI / 6 + M_PI / 4), 1e-15, "Tx of T3");
    CHECK_CLOSE(F[1], sin(M_PI / 6 + M_PI / 4), 1e-15, "Ty of T3");
    CHECK_CLOSE(F[2], -d_a, 1e-15, "Mz of T3");
    /* the null vector of K produces nothing */
    rov_ctrl_thrust_map(1.234, null, d_a, F);
    CHECK(fabs(F[0]) + fabs(F[1]) + fabs(F[2]) < 1e-12, "null vector gives [%g %g %g]", F[0], F[1], F[2]);
}

static void test_init_allocation(void)
{
    rov_ctrl_params par;
    rov_ctrl c;
    const double zd[3] = {1.0, 1.0, M_PI / 6};
    double F[3];
    int k;
    rov_ctrl_default_params(&par);
    /* at rest on the set point the command must balance exactly the nominal static forces */
    rov_ctrl_init(&c, &par, 0.0, zd, zd);
    CHECK(c.T[0] == 500.0, "redundant T1 = %g, not 500", c.T[0]);
    rov_ctrl_thrust_map(zd[2], c.T, par.d_a, F);
    {
        const double Vc = hypot(par.Vcx, par.Vcy);
        /* eq. (4) with z_v = 0: drag of the relative velocity -Vc plus the current force */
        const double Fx = -(par.p2 * fabs(cos(zd[2])) + par.p3 * fabs(sin(zd[2]))) * par.Vcx * Vc
                          + par.p4 * zd[0] - par.p5 * par.Vcx * Vc;
        const double Fy = -(par.p2 * fabs(sin(zd[2])) + par.p3 * fabs(cos(zd[2]))) * par.Vcy * Vc
                          + par.p4 * zd[1] - par.p5 * par.Vcy * Vc;
        const double Mz = par.p8 * Vc * Vc * sin((zd[2] - M_PI / 4) / 2) + par.p9;
        CHECK_CLOSE(F[0], Fx, 1e-9, "Tx at rest");
        CHECK_CLOSE(F[1], Fy, 1e-9, "Ty at rest");
        CHECK_CLOSE(F[2], Mz, 1e-9, "Mz at rest");
    }
    /* another redundant thruster and value */
    par.redundant_thruster = 3;
    par.T_redundant = -800.0;
    rov_ctrl_init(&c, &par, 0.0, zd, zd);
    CHECK(c.T[2] == -800.0, "redundant T3 = %g", c.T[2]);
    /* far from the set point the demand saturates: within T_max, one at the bound, u = map(T) */
    rov_ctrl_default_params(&par);
    par.rho[0] = par.rho[1] = 3.0; /* a robust term beyond what the thrusters can give */
    /* a reference model so fast that the reference is at the set point after one step */
    par.ref_v_max = par.ref_a_max = par.ref_r_max = par.ref_alpha_max = 1e9;
    {
        const double far[3] = {-50.0, 80.0, -2.0};
        const double zp[3] = {0.0, 0.0, 0.0};
        double Fu[3];
        rov_ctrl_init(&c, &par, 0.0, zp, far);
        CHECK(rov_ctrl_step(&c, 0.0, 0.01, zp, far) == 0 && rov_ctrl_step(&c, 0.01, 0.01, zp, far) == 0,
              "steps");
        CHECK(c.sat_scale < 1.0, "no saturation for a 94 m error (scale %g)", c.sat_scale);
        CHECK(c.T[0] == 500.0, "redundant thruster not honoured under saturation: %g", c.T[0]);
        {
            double mx = 0.0;
            for (k = 0; k < 4; ++k)
                mx = fabs(c.T[k]) > mx ? fabs(c.T[k]) : mx;
            CHECK(mx <= par.T_max && mx > par.T_max - 1e-9, "max |T| = %.17g", mx);
        }
        rov_ctrl_thrust_map(zp[2], c.T, par.d_a, Fu);
        CHECK(fabs(Fu[0] - c.u[0]) + fabs(Fu[1] - c.u[1]) + fabs(Fu[2] - c.u[2]) < 1e-9,
              "u is not the force of the commands");
    }
}

static void test_step_contract(void)
{
    rov_ctrl_params par;
    rov_ctrl c, before;
    const double zd[3] = {1.0, 1.0, M_PI / 6};
    const double z0[3] = {0.0, 0.0, 0.0};
    double zp[3] = {0.0, 0.0, 0.0};
    rov_ctrl_default_params(&par);
    rov_ctrl_init(&c, &par, 0.0, z0, zd);
    CHECK(c.t_detect == -1.0 && c.t_isolate == -1.0 && c.fault_thruster == 0 && !c.fault_detected,
          "FDI outputs not idle after init");
    CHECK(rov_ctrl_step(&c, 0.0, 0.01, zp, zd) == 0, "first step");
    memcpy(&before, &c, sizeof c);
    zp[1] = NAN;
    CHECK(rov_ctrl_step(&c, 0.01, 0.01, zp, zd) == -1, "NaN input accepted");
    CHECK(memcmp(&c, &before, sizeof c) == 0, "state changed by a refused step");
    zp[1] = 0.0;
    CHECK(rov_ctrl_step(&c, 0.01, 0.0, zp, zd) == -1, "h = 0 accepted");
    CHECK(rov_ctrl_step(&c, 0.01, 0.03, zp, zd) == -2, "h above h_comm_max accepted");
    CHECK(memcmp(&c, &before, sizeof c) == 0, "state changed by a refused step");
    /* Gauss-Seidel semantics: the command of a step reacts to the measurement given to it */
    {
        rov_ctrl a, b;
        memcpy(&a, &before, sizeof a);
        memcpy(&b, &before, sizeof b);
        const double zp_b[3] = {0.0, 0.0, 0.1};
        CHECK(rov_ctrl_step(&a, 0.01, 0.01, zp, zd) == 0 && rov_ctrl_step(&b, 0.01, 0.01, zp_b, zd) == 0,
              "steps");
        CHECK(a.T[1] != b.T[1], "the command did not react to z_p(t)");
    }
    /* inputs given at the first step replace the initial measurement (no jump into xi) */
    {
        const double zp1[3] = {0.5, -0.2, 0.3};
        rov_ctrl_init(&c, &par, 0.0, z0, zd);
        CHECK(rov_ctrl_step(&c, 0.0, 0.01, zp1, zd) == 0, "step");
        CHECK(fabs(c.xi[0]) + fabs(c.xi[1]) + fabs(c.xi[2]) == 0.0, "xi jumped to [%g %g %g]",
              c.xi[0], c.xi[1], c.xi[2]);
    }
}

/* zero-mean unit normal, reproducible (the test must not depend on libc's rand) */
static double test_normal(unsigned long long *state)
{
    double u[2];
    int i;
    for (i = 0; i < 2; ++i) {
        *state = *state * 6364136223846793005ULL + 1442695040888963407ULL;
        u[i] = ((double)(*state >> 11) + 0.5) / 9007199254740992.0;
    }
    return sqrt(-2.0 * log(u[0])) * cos(2.0 * M_PI * u[1]);
}

/* Gauss-Seidel loop at 10 ms with measurement noise sigma_xy, sigma_phi on the model above. */
static void noisy_loop(rov_ctrl *c, model *m, double t0, double t1, const double zd[3], double z[6],
                       double sxy, double sphi, unsigned long long *rng)
{
    const double h = 0.01;
    long n;
    for (n = lround(t0 / h); n < lround(t1 / h); ++n) {
        const double t = n * h;
        double zm[3];
        zm[0] = z[0] + sxy * test_normal(rng);
        zm[1] = z[1] + sxy * test_normal(rng);
        zm[2] = z[2] + sphi * test_normal(rng);
        CHECK(rov_ctrl_step(c, t, h, zm, zd) == 0, "step at t = %g", t);
        model_step(m, z, c->T, h);
    }
}

static void test_filter(void)
{
    rov_ctrl_params par;
    rov_ctrl c;
    model m;
    loop_stats st;
    const double zd[3] = {1.0, 1.0, M_PI / 6};
    rov_ctrl_default_params(&par);
    /* exact model, no noise: the velocity estimates converge to the model's velocities */
    model_nominal(&m);
    closed_loop(&c, &par, &m, 40.0, 5.0, zd, &st);
    CHECK(st.e_max[0] < 1e-4 && st.e_max[1] < 1e-4 && st.e_max[2] < 1e-4,
          "observation error with the exact model: %g %g %g", st.e_max[0], st.e_max[1], st.e_max[2]);
    CHECK(st.err_end[0] < 1e-4 && st.err_end[1] < 1e-4 && st.err_end[2] < 1e-4,
          "not regulated: %g %g %g", st.err_end[0], st.err_end[1], st.err_end[2]);
    CHECK(st.T_abs_max <= par.T_max, "|T| = %g", st.T_abs_max);
    CHECK(!c.fault_detected && c.armed && c.n_alarms == 0, "detected %d armed %d alarms %d",
          c.fault_detected, c.armed, c.n_alarms);
    /* without noise the noise estimate forgets the design point (5 s memory) */
    CHECK(rov_ctrl_sigma(&c, 0) < 1e-3 && rov_ctrl_sigma(&c, 2) < 1e-4, "noise estimate %g m, %g rad",
          rov_ctrl_sigma(&c, 0), rov_ctrl_sigma(&c, 2));
    /* a constant unmodelled force is estimated (integral action: no offset) */
    model_nominal(&m);
    m.F_extra[0] = 150.0;
    m.F_extra[2] = -40.0;
    closed_loop(&c, &par, &m, 40.0, 5.0, zd, &st);
    CHECK_CLOSE(c.d_hat[0], 150.0 / 3000.0, 1e-5, "d_hat1 of a 150 N force");
    CHECK_CLOSE(c.d_hat[2], -40.0 / 1000.0, 1e-5, "d_hat3 of a -40 N m moment");
    CHECK(st.err_end[0] < 1e-4 && st.err_end[2] < 1e-4, "offset with a constant force: %g %g",
          st.err_end[0], st.err_end[2]);
    CHECK(c.n_alarms == 0, "a 40 N m moment (under a tenth of kappa) raised an alarm");
}

/* The filter measures the sensor it is connected to: the noise estimate, the gains that follow
 * from it (smaller with more noise), the estimate's noise (the Kalman filter's own covariance is
 * honest), and no alarm and no saturation at the design point or at 5 cm / 0.5 deg. */
static void test_noise(void)
{
    const double zd[3] = {1.0, 1.0, M_PI / 6};
    const double sx[3] = {0.005, 0.02, 0.05}, sp[3] = {0.05, 0.1, 0.5};
    double gain_prev = 1e300;
    int j;
    for (j = 0; j < 3; ++j) {
        rov_ctrl_params par;
        rov_ctrl c;
        model m;
        unsigned long long rng = 12345u + (unsigned)j;
        double z[6] = {0, 0, 0, 0, 0, 0}, err2 = 0.0, var_pred = 0.0, T_abs = 0.0;
        const double sphi = sp[j] * M_PI / 180.0, h = 0.01;
        long n, nn = 0;
        int i;
        rov_ctrl_default_params(&par);
        model_nominal(&m);
        rov_ctrl_init(&c, &par, 0.0, z, zd);
        noisy_loop(&c, &m, 0.0, 30.0, zd, z, sx[j], sphi, &rng);
        CHECK(fabs(rov_ctrl_sigma(&c, 0) / sx[j] - 1.0) < 0.15 && fabs(rov_ctrl_sigma(&c, 2) / sphi - 1.0) < 0.15,
              "sigma %g cm / %g deg: estimated %g m, %g rad", sx[j] * 100, sp[j], rov_ctrl_sigma(&c, 0),
              rov_ctrl_sigma(&c, 2));
        /* the steady-state gain on the disturbance falls as the noise grows */
        CHECK(c.P[0][2] / (c.P[0][0] + c.R_hat[0]) < gain_prev, "the disturbance gain did not fall with the noise");
        gain_prev = c.P[0][2] / (c.P[0][0] + c.R_hat[0]);
        for (n = 0; n < 2000; ++n) { /* 20 s more, scoring the velocity estimate against P */
            const double t = 30.0 + n * h;
            double zm[3];
            zm[0] = z[0] + sx[j] * test_normal(&rng);
            zm[1] = z[1] + sx[j] * test_normal(&rng);
            zm[2] = z[2] + sphi * test_normal(&rng);
            CHECK(rov_ctrl_step(&c, t, h, zm, zd) == 0, "step");
            err2 += (z[3] - c.xi[0]) * (z[3] - c.xi[0]);
            var_pred += c.P[0][3];
            nn++;
            for (i = 0; i < 4; ++i)
                T_abs = fabs(c.T[i]) > T_abs ? fabs(c.T[i]) : T_abs;
            model_step(&m, z, c.T, h);
        }
        /* the velocity error's variance is what the filter claims, within a factor 2 (the
         * claim includes the random-walk disturbance model, the truth has none: not larger) */
        CHECK(err2 / nn < 2.0 * var_pred / nn && err2 / nn > 0.1 * var_pred / nn,
              "sigma %g: velocity error variance %g, filter's %g", sx[j], err2 / nn, var_pred / nn);
        CHECK(c.n_alarms == 0, "sigma %g cm: %d alarms without a fault (last at %g s)", sx[j] * 100, c.n_alarms, c.t_detect);
        CHECK(T_abs < par.T_max, "sigma %g cm: thrust saturates (%g N)", sx[j] * 100, T_abs);
        CHECK(fabs(z[0] - zd[0]) < 5 * sx[j] && fabs(z[2] - zd[2]) < 5 * sphi + 1e-3, "sigma %g: off by %g m, %g rad",
              sx[j], z[0] - zd[0], z[2] - zd[2]);
    }
}

static void test_fdi(int quick)
{
    int k;
    for (k = quick ? 2 : 1; k <= (quick ? 2 : 4); ++k) {
        int sgn;
        for (sgn = quick ? 1 : -1; sgn <= 1; sgn += 2) {
            rov_ctrl_params par;
            rov_ctrl c;
            model m;
            const double zd[3] = {1.0, 1.0, M_PI / 6}, h = 0.01;
            double z[6] = {0, 0, 0, 0, 0, 0};
            long n;
            int i;
            rov_ctrl_default_params(&par);
            model_nominal(&m);
            rov_ctrl_init(&c, &par, 0.0, z, zd);
            for (n = 0; n < 4500; ++n) {
                const double t = n * h;
                if (n == 2000) {
                    m.stuck = k;
                    m.T_stuck = 1500.0 * sgn;
                }
                CHECK(rov_ctrl_step(&c, t, h, z, zd) == 0, "step");
                if (n < 2000)
                    CHECK(!c.fault_detected, "T%d: detection before the fault at t = %g", k, t);
                model_step(&m, z, c.T, h);
            }
            CHECK(c.fault_detected && c.t_detect > 20.0 && c.t_detect <= 20.1,
                  "T%d %+d: t_detect = %g", k, sgn, c.t_detect);
            CHECK(c.fault_thruster == k, "T%d %+d: isolated T%d", k, sgn, c.fault_thruster);
            CHECK(c.t_isolate <= 20.5, "T%d: t_isolate = %g", k, c.t_isolate);
            CHECK(c.isolation_confidence >= 0.8, "T%d: confidence %g", k, c.isolation_confidence);
            CHECK_CLOSE(c.fault_estimate, 1500.0 * sgn, 5.0, "fault_estimate");
            CHECK(c.T[k - 1] == 0.0, "failed thruster still commanded: %g", c.T[k - 1]);
            if (k != par.redundant_thruster)
                CHECK(c.T[par.redundant_thruster - 1] != par.T_redundant, "redundant thruster not brought in");
            for (i = 0; i < 3; ++i) /* 25 s after the fault */
                CHECK(fabs(z[i] - zd[i]) < 1e-3, "T%d: axis %d off by %g after reconfiguration", k, i,
                      fabs(z[i] - zd[i]));
        }
    }
}

/* The residual's CUSUM fires on the yaw-moment change of a thruster fault and on nothing else;
 * an alarm no thruster explains is cleared, detection re-armed, and a later fault isolated. */
static void test_unexplained_then_fault(void)
{
    rov_ctrl_params par;
    rov_ctrl c;
    model m;
    const double zd[3] = {1.0, 1.0, M_PI / 6}, h = 0.01;
    double z[6] = {0, 0, 0, 0, 0, 0};
    long n;
    rov_ctrl_default_params(&par);
    model_nominal(&m);
    rov_ctrl_init(&c, &par, 0.0, z, zd);
    for (n = 0; n < 6000; ++n) {
        const double t = n * h;
        if (n == 2000)
            m.F_extra[2] = 900.0; /* a pure yaw moment: no thruster's signature */
        if (n == 4000) {
            m.stuck = 3;
            m.T_stuck = 2000.0;
        }
        CHECK(rov_ctrl_step(&c, t, h, z, zd) == 0, "step");
        if (n == 3500) {
            CHECK(c.n_alarms >= 1 && c.n_unexplained == c.n_alarms && !c.fault_detected && c.fault_thruster == 0,
                  "yaw moment: alarms %d, unexplained %d, detected %d, isolated T%d", c.n_alarms,
                  c.n_unexplained, c.fault_detected, c.fault_thruster);
            CHECK(c.armed && rov_ctrl_fdi_state(&c) == ROV_FDI_MONITORING, "not re-armed after the clear");
        }
        model_step(&m, z, c.T, h);
    }
    CHECK(c.fault_thruster == 3 && c.t_detect > 40.0 && c.t_detect < 40.1 && c.t_isolate < 40.4,
          "T3 after an unexplained alarm: isolated T%d, detect %g, isolate %g", c.fault_thruster, c.t_detect,
          c.t_isolate);
}

/* A set-point move follows the reference model: within its speed and acceleration, detection
 * stays armed, and the vehicle arrives on time. */
static void test_move(void)
{
    rov_ctrl_params par;
    rov_ctrl c;
    model m;
    loop_stats st;
    const double zd[3] = {1.0, 1.0, M_PI / 6}, zd2[3] = {4.0, -3.0, -M_PI / 3}, h = 0.01;
    double z[6] = {0, 0, 0, 0, 0, 0}, v_max = 0.0, a_max = 0.0, r_max = 0.0, T_move;
    long n;
    rov_ctrl_default_params(&par);
    model_nominal(&m);
    closed_loop(&c, &par, &m, 40.0, 5.0, zd, &st);
    memcpy(z, (double[6]){1.0, 1.0, M_PI / 6, 0, 0, 0}, sizeof z);
    for (n = 4000; n < 10000; ++n) {
        const double t = n * h;
        CHECK(rov_ctrl_step(&c, t, h, z, zd2) == 0, "step");
        if (n == 4000) {
            T_move = c.ref_T;
            /* the rest-to-rest quintic's duration for 5 m within v_max and a_max */
            CHECK_CLOSE(T_move, fmax(1.875 * 5.0 / par.ref_v_max, sqrt(5.773502691896258 * 5.0 / par.ref_a_max)),
                        1e-9, "trajectory duration");
        }
        v_max = fmax(v_max, hypot(c.zd_dot[0], c.zd_dot[1]));
        a_max = fmax(a_max, hypot(c.zd_ddot[0], c.zd_ddot[1]));
        r_max = fmax(r_max, fabs(c.zd_dot[2]));
        CHECK(c.armed && c.n_alarms == 0, "t = %g: armed %d, alarms %d during the move", t, c.armed, c.n_alarms);
        model_step(&m, z, c.T, h);
    }
    CHECK(v_max <= par.ref_v_max * (1 + 1e-9) && a_max <= par.ref_a_max * 1.01 && r_max <= par.ref_r_max,
          "reference beyond its limits: %g m/s, %g m/s2, %g rad/s", v_max, a_max, r_max);
    CHECK(rov_ctrl_ref_arrived(&c) && fabs(z[0] - 4.0) < 1e-3 && fabs(z[1] + 3.0) < 1e-3
              && fabs(z[2] + M_PI / 3) < 1e-3,
          "not arrived: %g %g %g", z[0], z[1], z[2]);
}

static void test_yaw_wrap(void)
{
    rov_ctrl_params par;
    rov_ctrl c, d;
    const double zd[3] = {0.0, 0.0, 179.0 * M_PI / 180.0};
    const double z1[3] = {0.0, 0.0, -179.0 * M_PI / 180.0};
    double z2[3] = {0.0, 0.0, -179.0 * M_PI / 180.0 + 2.0 * M_PI};
    rov_ctrl_default_params(&par);
    /* -179 deg is 2 deg from +179 deg: the reference turns the short way round */
    rov_ctrl_init(&c, &par, 0.0, z1, zd);
    CHECK(rov_ctrl_step(&c, 0.0, 0.01, z1, zd) == 0, "step");
    CHECK_CLOSE(c.zd_target[2], -181.0 * M_PI / 180.0, 1e-12, "yaw target across +-pi");
    /* a measured yaw that wraps by 2 pi between samples is not a rotation */
    memcpy(&d, &c, sizeof d);
    CHECK(rov_ctrl_step(&c, 0.01, 0.01, z1, zd) == 0 && rov_ctrl_step(&d, 0.01, 0.01, z2, zd) == 0, "steps");
    CHECK_CLOSE(c.xi[2], d.xi[2], 1e-9, "xi3 after a 2 pi wrap of the measurement");
    z2[2] -= 4.0 * M_PI;
    CHECK(rov_ctrl_step(&d, 0.02, 0.01, z2, zd) == 0, "step");
    CHECK(fabs(d.xi[2]) < 1.0, "xi3 = %g after a -4 pi wrap", d.xi[2]);
}

/* argv[1] = "quick": one FDI case instead of eight (for valgrind, which is ~100x slower) */
/* Hardening finding H3: finite but huge inputs overflow eq. (5)-(7); the result must never be a
 * non-finite command reported as success. */
static void test_huge_inputs(void)
{
    static const char *const name[6] = {"x", "y", "phi", "x_ref", "y_ref", "phi_ref"};
    const double huge[4] = {DBL_MAX, -DBL_MAX, 1e300, -1e300};
    rov_ctrl_params par;
    rov_ctrl c, before;
    char msg[300], needle[80];
    int i, k, n_refused = 0;
    rov_ctrl_default_params(&par);

    {
        const double zp[3] = {DBL_MAX, 0.0, 0.0}, zd[3] = {1.0, 1.0, 0.5};
        CHECK(rov_ctrl_init_checked(&c, &par, 0.0, zp, zd, msg, sizeof msg) == -1, "x = DBL_MAX accepted");
        CHECK(strcmp(msg, "initial command not finite: input x = 1.79769e+308 m") == 0, "message: %s", msg);
        CHECK(!rov_ctrl_finite(&c), "rov_ctrl_finite misses the NaN command");
    }
    for (i = 0; i < 6; ++i) {
        for (k = 0; k < 4; ++k) {
            double zp[3] = {0.0, 0.0, 0.0}, zd[3] = {1.0, 1.0, 0.5};
            const double zp0[3] = {0.0, 0.0, 0.0}, zd0[3] = {1.0, 1.0, 0.5};
            int rc, j;
            if (i < 3)
                zp[i] = huge[k];
            else
                zd[i - 3] = huge[k];
            rc = rov_ctrl_init_checked(&c, &par, 0.0, zp, zd, msg, sizeof msg);
            if (rc == 0) {
                CHECK(rov_ctrl_finite(&c) && msg[0] == '\0', "%s = %g: accepted, not finite", name[i], huge[k]);
                for (j = 0; j < ROV_CTRL_NT; ++j)
                    CHECK(fabs(c.T[j]) <= par.T_max, "%s = %g: T%d = %g", name[i], huge[k], j + 1, c.T[j]);
            } else {
                ++n_refused;
                snprintf(needle, sizeof needle, "input %s = %g ", name[i], huge[k]);
                CHECK(rc == -1 && strstr(msg, needle) != NULL, "%s = %g: rc %d, message %s", name[i], huge[k],
                      rc, msg);
            }
            /* the same input arriving at a step: refused with the state kept, or finite */
            rov_ctrl_init(&c, &par, 0.0, zp0, zd0);
            CHECK(rov_ctrl_step(&c, 0.0, 0.01, zp0, zd0) == 0, "nominal first step");
            memcpy(&before, &c, sizeof c);
            for (j = 0; j < 3; ++j) {
                rc = rov_ctrl_step(&c, 0.01 * (j + 1), 0.01, zp, zd);
                if (rc != 0)
                    break;
                CHECK(rov_ctrl_finite(&c), "%s = %g: step %d succeeded with a non-finite state", name[i],
                      huge[k], j);
            }
            if (rc != 0)
                CHECK(rc == -1 && (j > 0 || memcmp(&c, &before, sizeof c) == 0),
                      "%s = %g: rc %d or state changed by the refused step", name[i], huge[k], rc);
        }
    }
    CHECK(n_refused >= 4, "only %d refusals: x, y = +-DBL_MAX overflow eq. (7)", n_refused);

    /* neither alone overflows, together they do: both named */
    {
        const double zp[3] = {1e300, 0.0, 0.0}, zd[3] = {-DBL_MAX, 0.0, 0.0};
        CHECK(rov_ctrl_init_checked(&c, &par, 0.0, zp, zd, msg, sizeof msg) == -1, "x - x_ref = inf accepted");
        CHECK(strcmp(msg, "initial command not finite: inputs x = 1e+300 m, x_ref = -1.79769e+308 m") == 0,
              "message: %s", msg);
    }
    /* a short buffer is cut, not overrun; no buffer at all is fine */
    {
        const double zp[3] = {DBL_MAX, DBL_MAX, 0.0}, zd[3] = {0.0, 0.0, 0.0};
        char small[12];
        memset(small, 'z', sizeof small);
        CHECK(rov_ctrl_init_checked(&c, &par, 0.0, zp, zd, small, sizeof small) == -1
                  && memchr(small, '\0', sizeof small) != NULL,
              "short buffer");
        CHECK(rov_ctrl_init_checked(&c, &par, 0.0, zp, zd, NULL, 0) == -1, "NULL buffer");
        CHECK(rov_ctrl_init_checked(&c, &par, 0.0, zp, zd, msg, sizeof msg) == -1
                  && strstr(msg, "inputs x = 1.79769e+308 m, y = 1.79769e+308 m") != NULL,
              "two culprits: %s", msg);
    }
}

int main(int argc, char **argv)
{
    const int quick = argc > 1 && strcmp(argv[1], "quick") == 0;
    test_params();
    test_check_state();
    test_thrust_map();
    test_init_allocation();
    test_step_contract();
    test_filter();
    test_noise();
    test_fdi(quick);
    test_unexplained_then_fault();
    test_move();
    test_yaw_wrap();
    test_huge_inputs();
    return check_summary();
}
