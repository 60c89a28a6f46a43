/*
 * Unit tests of controller_c/rov_controller.c, independent of the plant code: parameter checks,
 * the thrust map against hand-derived values, allocation (redundant thruster held, demanded force
 * produced, saturation within T_max keeping the direction), the step contract (state untouched on
 * bad input, Gauss-Seidel semantics), the observer against a model integrated here (exact
 * velocities recovered without differentiation, a constant disturbance estimated), the noise
 * estimate and the gains and covariances that follow from it, detection/isolation/reconfiguration
 * of a stuck thruster of every index, an unexplained disturbance cleared before a real fault, the
 * reference model of a move (limits, arrival, detection kept armed).  Then what each term is for
 * (docs/mutation.md: a mutation of any single term fails one of these): eq. (6)-(7) term by term
 * by one-step probes with zero innovation, the noise-widened boundary layer, the baseline and
 * K^T/4 compensation and the Q-filter, consistent saturation, the CUSUM's delays and allowance,
 * the baseline's low-pass, isolation of each thruster and sign and the unexplained cases,
 * reconfiguration, the quintic's endpoint conditions and durations, and the Kalman filter against
 * an independent implementation and the closed form of its step response.
 * Built and run by tests/test_controller_core.py; one line per failed check, exit 1 on failure.
 */
#include "rov_controller.h"

#include <float.h>
#include <stddef.h>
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

/* rov_ctrl_finite sees a NaN or an infinity in any number of the state (every double before the
 * ints), and finite numbers are finite even when their sum overflows. */
static void test_finite(void)
{
    rov_ctrl_params par;
    rov_ctrl c, bad;
    const double zp[3] = {0.1, -0.2, 0.3}, zd[3] = {1.0, 1.0, M_PI / 6};
    const double nonfinite[3] = {NAN, INFINITY, -INFINITY};
    const size_t first = offsetof(rov_ctrl, t);
    const size_t n = (offsetof(rov_ctrl, started) - first) / sizeof(double);
    size_t i;
    int k, missed = 0;
    rov_ctrl_default_params(&par);
    rov_ctrl_init(&c, &par, 0.0, zp, zd);
    for (k = 0; k < 10; ++k)
        rov_ctrl_step(&c, 0.01 * k, 0.01, zp, zd);
    CHECK(rov_ctrl_finite(&c), "a stepped controller is not finite");
    CHECK(n > 100, "only %d numbers", (int)n);
    for (i = 0; i < n; ++i)
        for (k = 0; k < 3; ++k) {
            memcpy(&bad, &c, sizeof c);
            memcpy((char *)&bad + first + i * sizeof(double), &nonfinite[k], sizeof(double));
            if (rov_ctrl_finite(&bad)) {
                CHECK(0, "number %d of the state (byte %d) = %g not seen", (int)i,
                      (int)(first + i * sizeof(double)), nonfinite[k]);
                ++missed;
            }
        }
    CHECK(missed == 0, "%d non-finite numbers not seen", missed);
    /* sums to +inf, and (+inf) + (-inf) = NaN: still finite */
    memcpy(&bad, &c, sizeof c);
    bad.t_grow = bad.E_iso = bad.r_iso_peak2 = DBL_MAX;
    CHECK(rov_ctrl_finite(&bad), "DBL_MAX numbers taken for non-finite");
    bad.t = bad.t0 = bad.zh[0] = -DBL_MAX;
    CHECK(rov_ctrl_finite(&bad), "+-DBL_MAX numbers taken for non-finite");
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
    /* each thruster held (at rest, off the set point's heading so no force component vanishes):
     * the three others produce what is demanded on top of it */
    for (k = 0; k < ROV_CTRL_NT; ++k) {
        const double zp[3] = {0.3, -0.2, -1.1};
        double F0[3];
        par.redundant_thruster = 1;
        par.T_redundant = 0.0;
        rov_ctrl_init(&c, &par, 0.0, zp, zp);
        rov_ctrl_thrust_map(zp[2], c.T, par.d_a, F0); /* the demand, from the free allocation */
        par.redundant_thruster = k + 1;
        par.T_redundant = k % 2 ? 700.0 : -450.0;
        rov_ctrl_init(&c, &par, 0.0, zp, zp);
        CHECK(c.T[k] == par.T_redundant, "redundant T%d = %g", k + 1, c.T[k]);
        rov_ctrl_thrust_map(zp[2], c.T, par.d_a, F);
        CHECK(fabs(F[0] - F0[0]) + fabs(F[1] - F0[1]) + fabs(F[2] - F0[2]) < 1e-9,
              "T%d held at %g: force [%g %g %g], demanded [%g %g %g]", k + 1, par.T_redundant, F[0], F[1],
              F[2], F0[0], F0[1], F0[2]);
    }
    par.redundant_thruster = 3;
    par.T_redundant = -800.0;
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

/* ---- what each term is for: exact probes of one step --------------------------------------- */

/* Design values of controller_c/README.md ("Sliding surfaces (6) and control (7)"). */
static const double LAMBDA_D[3] = {0.3, 0.3, 0.5}, RHO_D[3] = {0.5, 0.5, 3.0}, WIDTH_D[3] = {0.05, 0.05, 0.15};

/* A controller settled on the set point in the noise-free closed loop with the exact model. */
static void settled(rov_ctrl *c, const rov_ctrl_params *par)
{
    model m;
    loop_stats st;
    const double zd[3] = {1.0, 1.0, M_PI / 6};
    model_nominal(&m);
    closed_loop(c, par, &m, 20.0, 100.0, zd, &st);
}

/* One step of c at its next time with the measurement equal to the prediction: zero innovation,
 * so the estimates the command uses are the predictions, whatever the gains; set point kept. */
static void probe_step(rov_ctrl *c)
{
    const double zp[3] = {c->zh_pred[0], c->zh_pred[1], c->zh_pred[2]};
    const double zd[3] = {c->zd_in[0], c->zd_in[1], c->zd_in[2]};
    CHECK(rov_ctrl_step(c, c->t, 0.01, zp, zd) == 0, "probe step at t = %g", c->t);
}

/* The reference at the next step: z_d = target + dz, zd_dot = v, zd_ddot = a on axis i (tau = 0
 * of a trajectory that starts at the step), the target on the others. */
static void set_ref(rov_ctrl *c, int i, double dz, double v, double a)
{
    int j;
    c->ref_t0 = c->t;
    c->ref_T = 1e3;
    for (j = 0; j < 3; ++j) {
        memset(c->ref_c[j], 0, sizeof c->ref_c[j]);
        c->ref_c[j][0] = c->zd_target[j];
    }
    c->ref_c[i][0] += dz;
    c->ref_c[i][1] = v;
    c->ref_c[i][2] = 0.5 * a;
}

/* u[i] after one probe step with the reference (dz, v, a) on axis i. */
static double u_with_ref(const rov_ctrl *c0, int i, double dz, double v, double a, rov_ctrl *out)
{
    memcpy(out, c0, sizeof *out);
    set_ref(out, i, dz, v, a);
    probe_step(out);
    return out->u[i];
}

/* Eq. (6)-(7) term by term: the command's sensitivity to each reference quantity, inside and
 * outside the boundary layer, against Lambda, rho and the layer width of the design. */
static void test_eq7_terms(void)
{
    rov_ctrl_params par;
    rov_ctrl c0, a, b;
    int i;
    rov_ctrl_default_params(&par);
    settled(&c0, &par);
    for (i = 0; i < 3; ++i) {
        const double m = i < 2 ? par.p1 : par.p6, L = LAMBDA_D[i], rho = RHO_D[i];
        const double u0 = u_with_ref(&c0, i, 0.0, 0.0, 0.0, &a);
        const double w = a.width_eff[i];
        double d;
        CHECK_CLOSE(w, WIDTH_D[i], 1e-12, "noise-free boundary layer = the design width");
        CHECK(fabs(a.s[i]) < 0.01 * w, "axis %d: not settled inside the layer, s = %g", i, a.s[i]);
        /* zd_ddot enters with gain 1: u changes by m da */
        d = u_with_ref(&c0, i, 0.0, 0.0, 1e-3, &b) - u0;
        CHECK_CLOSE(d / (m * 1e-3), 1.0, 1e-6, "du/d(zd_ddot) / m");
        /* inside the layer: s_dot = -(rho / w) s, so a position error dz gives s = -Lambda dz
         * and the command rho Lambda dz / w */
        d = u_with_ref(&c0, i, 1e-4, 0.0, 0.0, &b) - u0;
        CHECK_CLOSE(b.s[i] - a.s[i], -L * 1e-4, 1e-12, "ds/dz_d = -Lambda (eq. 6)");
        CHECK_CLOSE(d / (m * 1e-4), rho * L / w, 1e-6 * rho * L / w, "du/dz_d / m = rho Lambda / width");
        /* a speed error: -Lambda (xi - zd_dot) and the layer's rho / w */
        d = u_with_ref(&c0, i, 0.0, 1e-4, 0.0, &b) - u0;
        CHECK_CLOSE(d / (m * 1e-4), L + rho / w, 1e-6 * (L + rho / w), "du/d(zd_dot) / m = Lambda + rho / width");
        /* outside the layer the robust term is rho sign(s): the slope is Lambda alone and the
         * jump across s = 0 is 2 rho */
        {
            const double V = 3.0 * w, up = u_with_ref(&c0, i, 0.0, V, 0.0, &b);
            const double up2 = u_with_ref(&c0, i, 0.0, V + 1e-4, 0.0, &b);
            const double dn = u_with_ref(&c0, i, 0.0, -V, 0.0, &b);
            CHECK(b.sat_scale == 1.0, "axis %d: probe saturates", i);
            CHECK_CLOSE((up2 - up) / (m * 1e-4), L, 1e-6, "outside the layer du/d(zd_dot) / m = Lambda (eq. 7)");
            CHECK_CLOSE((up - dn) / m - 2.0 * L * V, 2.0 * rho, 1e-6 * rho, "jump of the robust term = 2 rho");
        }
    }
}

/* 3x3 helpers of the independent filter below: symmetric matrices as full arrays */
static void unpack6(const double s[6], double M[3][3])
{
    M[0][0] = s[0]; M[0][1] = M[1][0] = s[1]; M[0][2] = M[2][0] = s[2];
    M[1][1] = s[3]; M[1][2] = M[2][1] = s[4]; M[2][2] = s[5];
}

/* A M B^T */
static void amb(double A[3][3], double M[3][3], double B[3][3], double out[3][3])
{
    double T[3][3];
    int i, j, k;
    for (i = 0; i < 3; ++i)
        for (j = 0; j < 3; ++j) {
            T[i][j] = 0.0;
            for (k = 0; k < 3; ++k) T[i][j] += A[i][k] * M[k][j];
        }
    for (i = 0; i < 3; ++i)
        for (j = 0; j < 3; ++j) {
            out[i][j] = 0.0;
            for (k = 0; k < 3; ++k) out[i][j] += T[i][k] * B[j][k];
        }
}

static void transition(double h, double F[3][3])
{
    const double f[3][3] = {{1.0, h, 0.5 * h * h}, {0.0, 1.0, h}, {0.0, 0.0, 1.0}};
    memcpy(F, f, sizeof f);
}

/* A controller settled on the set point with the design point's noise (2 cm, 0.1 deg) for 20 s. */
/* The noise std of the residual's S and B components [N] as the controller's isolation takes
 * them (README "Isolation"): the noise-only variances of d_hat1,2 turned into the body frame. */
static void signature_noise(const rov_ctrl *c, double *sd_S, double *sd_B)
{
    const double cph = cos(c->zh[2]), sph = sin(c->zh[2]);
    const double vx = c->X[0][5] * c->par.p1 * c->par.p1, vy = c->X[1][5] * c->par.p1 * c->par.p1;
    *sd_S = sqrt(cph * cph * vx + sph * sph * vy) / SQ;
    *sd_B = sqrt(sph * sph * vx + cph * cph * vy) / SQ;
}

static void noisy_settled(rov_ctrl *c, const rov_ctrl_params *par)
{
    model m;
    unsigned long long rng = 777;
    const double zd[3] = {1.0, 1.0, M_PI / 6};
    double z[6] = {0, 0, 0, 0, 0, 0};
    model_nominal(&m);
    rov_ctrl_init(c, par, 0.0, z, zd);
    noisy_loop(c, &m, 0.0, 20.0, zd, z, 0.02, 0.1 * M_PI / 180.0, &rng);
}

/* The boundary layer widens with the measured noise so that the robust term's noise stays at
 * force_noise: width = rho m std(s) / force_noise, std(s) of eq. (6) from the noise-only
 * covariance X after the correction (README: 0.12 m/s and 0.19 rad/s at the design point). */
static void test_width_from_noise(void)
{
    rov_ctrl_params par;
    rov_ctrl c;
    const double readme[2] = {0.12, 0.12}, fn[3] = {400.0, 400.0, 200.0};
    int i;
    rov_ctrl_default_params(&par);
    noisy_settled(&c, &par);
    for (i = 0; i < 3; ++i) {
        /* the stored X is predicted to the next step: undo F X F^T */
        double F[3][3], Fi[3][3], Xm[3][3], Xp[3][3];
        const double h = 0.01, mm = i < 2 ? par.p1 : par.p6, L = LAMBDA_D[i];
        double var_s, w;
        transition(h, F);
        transition(-h, Fi); /* F(h)^-1 = F(-h) */
        unpack6(c.X[i], Xm);
        amb(Fi, Xm, Fi, Xp);
        var_s = Xp[1][1] + 2.0 * L * Xp[0][1] + L * L * Xp[0][0];
        w = RHO_D[i] * mm * sqrt(var_s) / fn[i];
        if (i < 2) /* (the yaw's noise width, 0.14 rad/s, stays under its 0.15 floor) */
            CHECK(fabs(w / readme[i] - 1.0) < 0.1, "axis %d: noise width %g at the design point, README %g", i, w,
                  readme[i]);
        w = fmax(w, WIDTH_D[i]);
        CHECK_CLOSE(c.width_eff[i], w, 1e-9 * w, "width_eff = max(width, rho m std(s) / force_noise)");
    }
    /* The disturbance estimate's step response with the converged gains (the error dynamics of
     * the triple-integrator filter at h = 10 ms) against the closed form: the steady-state filter
     * has the poles of a third-order Butterworth filter of radius omega = (q / (sigma^2 h))^(1/6)
     * (README "Choice of q": 5.4 1/s in x, y at 2 cm, 12 1/s in yaw at 0.1 deg), whose step
     * response omega^3 / (s^3 + 2 omega s^2 + 2 omega^2 s + omega^3) reaches 50 % at
     * 2.135 / omega: 0.39 s and 0.18 s.  (The README's "50 % of a step" column gives half these.) */
    for (i = 0; i < 3; i += 2) {
        const double h = 0.01, R = rov_ctrl_sigma(&c, i) * rov_ctrl_sigma(&c, i);
        const double omega = pow(0.1 / (R * h), 1.0 / 6.0), t50_design = 2.1352 / omega;
        const double K[3] = {c.P[i][0] / (c.P[i][0] + R), c.P[i][1] / (c.P[i][0] + R), c.P[i][2] / (c.P[i][0] + R)};
        double tr[3] = {0.0, 0.0, 1.0}, es[3] = {0.0, 0.0, 0.0}, t50 = -1.0;
        int n;
        for (n = 1; n <= 200 && t50 < 0.0; ++n) {
            double nu;
            int a;
            /* truth and estimate predicted over h, then corrected with the noise-free position */
            tr[0] += h * tr[1] + 0.5 * h * h * tr[2];
            tr[1] += h * tr[2];
            es[0] += h * es[1] + 0.5 * h * h * es[2];
            es[1] += h * es[2];
            nu = tr[0] - es[0];
            for (a = 0; a < 3; ++a)
                es[a] += K[a] * nu;
            if (es[2] >= 0.5)
                t50 = n * h;
        }
        CHECK(fabs(omega / (i < 2 ? 5.4 : 12.0) - 1.0) < 0.1, "axis %d: omega %g 1/s at the design point", i, omega);
        CHECK(fabs(t50 / t50_design - 1.0) < 0.1, "axis %d: 50 %% of a disturbance step after %g s, closed form %g s",
              i, t50, t50_design);
    }
}

/* The disturbance compensation of eq. (7): the baseline through the normal allocation (T1 held),
 * its change over the baseline through the four-thruster minimum-norm inverse K^T / 4, both
 * within their bounds; the control sees d_hat through the Q-filter (time constant two steps). */
static void test_compensation(void)
{
    rov_ctrl_params par;
    rov_ctrl c0, a, b;
    int i, k;
    rov_ctrl_default_params(&par);
    par.fdi_enabled = 0; /* the baseline stays where it is put */
    settled(&c0, &par);
    memcpy(&a, &c0, sizeof a);
    probe_step(&a);
    for (i = 0; i < 3; ++i) {
        const double m = i < 2 ? par.p1 : par.p6, dd = 0.01;
        double F[3] = {0.0, 0.0, 0.0}, sbc[3];
        /* baseline moved by dd: the command moves by -m dd on axis i, T1 stays at T_redundant */
        memcpy(&b, &c0, sizeof b);
        b.d_hat[i] += dd;
        b.d_ctrl[i] += dd;
        b.d_base[i] += dd;
        probe_step(&b);
        for (k = 0; k < 3; ++k)
            CHECK_CLOSE(b.u[k] - a.u[k], k == i ? -m * dd : 0.0, 1e-6, "baseline compensation");
        CHECK_CLOSE(b.T[0], a.T[0], 1e-9, "T1 moved by the baseline");
        /* a change over the baseline: T += K^T [S B C] / 4 of its force, on all four thrusters */
        memcpy(&b, &c0, sizeof b);
        b.d_hat[i] += dd;
        b.d_ctrl[i] += dd;
        probe_step(&b);
        F[i] = -m * dd;
        {
            const double cp = cos(a.zh[2]), sp = sin(a.zh[2]);
            sbc[0] = (cp * F[0] + sp * F[1]) / SQ;
            sbc[1] = (-sp * F[0] + cp * F[1]) / SQ;
            sbc[2] = F[2] / par.d_a;
        }
        {
            static const double K[3][4] = {{1, 1, 1, 1}, {-1, -1, 1, 1}, {-1, 1, -1, 1}};
            for (k = 0; k < 4; ++k) {
                const double dT = (K[0][k] * sbc[0] + K[1][k] * sbc[1] + K[2][k] * sbc[2]) / 4.0;
                CHECK_CLOSE(b.T[k] - a.T[k], dT, 1e-6, "change allocated by K^T/4");
            }
        }
        for (k = 0; k < 3; ++k)
            CHECK_CLOSE(b.u[k] - a.u[k], F[k], 1e-6, "change compensated in full");
        /* the Q-filter: d_ctrl moves a third of the way per step (h / (h + 2 h)) */
        memcpy(&b, &c0, sizeof b);
        b.d_hat[i] += dd;
        probe_step(&b);
        CHECK_CLOSE(b.d_ctrl[i] - a.d_ctrl[i], dd / 3.0, 1e-12, "Q-filter step");
    }
}

/* Detection armed exactly t_arm after the start; a CUSUM alarm after the delay a known step of the
 * yaw residual gives: floor(h_det / ((|C| - kappa) h)) + 1 steps, none below kappa, either sign. */
static int steps_to_alarm(const rov_ctrl *c0, const double C[2], int n_pre, int n_max, rov_ctrl *c)
{
    int n;
    memcpy(c, c0, sizeof *c);
    for (n = 0; n < n_max; ++n) {
        if (n == 0 || n == n_pre) /* the residual C [N]: d_hat3 above the baseline */
            c->d_hat[2] = c->d_base[2] + C[n == 0 ? 0 : 1] * c->par.d_a / c->par.p6;
        probe_step(c);
        if (c->fault_detected)
            return n + 1 - n_pre;
    }
    return -1;
}

static void test_cusum(void)
{
    rov_ctrl_params par;
    rov_ctrl c0, c;
    const double z0[3] = {0.0, 0.0, 0.0};
    const double h = 0.01;
    int n, armed_at = -1;
    struct {
        double C;
        int steps;
    } cases[] = {{1000.0, 1}, {600.0, 3}, {530.0, 7}, {-600.0, 3}, {-1000.0, 1}, {450.0, -1}, {-450.0, -1}};
    size_t j;
    rov_ctrl_default_params(&par);
    rov_ctrl_init(&c, &par, 0.0, z0, z0);
    for (n = 0; n < 200 && armed_at < 0; ++n) {
        CHECK(rov_ctrl_step(&c, n * h, h, z0, z0) == 0, "step");
        if (rov_ctrl_fdi_state(&c) == ROV_FDI_MONITORING)
            armed_at = n;
    }
    CHECK(armed_at == lround(par.t_arm / h), "armed at step %d, t_arm %g s", armed_at, par.t_arm);
    settled(&c0, &par);
    CHECK(c0.armed && c0.cusum[0] < 1e-9 && c0.cusum[1] < 1e-9, "not armed and at rest");
    for (j = 0; j < sizeof cases / sizeof cases[0]; ++j) {
        const double C[2] = {cases[j].C, cases[j].C};
        const int s = steps_to_alarm(&c0, C, 0, 100, &c);
        CHECK(s == cases[j].steps, "C = %g N: alarm after %d steps, expected %d", cases[j].C, s, cases[j].steps);
    }
    {
        /* the CUSUM does not bank credit: 20 steps below kappa, then 600 N takes 3 steps */
        const double C[2] = {-450.0, 600.0};
        CHECK(steps_to_alarm(&c0, C, 20, 100, &c) == 3, "after a negative excursion");
    }
    {
        /* the allowance is at least 6 std of the residual's noise, sigma_C = p6 / d_a std(d_hat3)
         * from the filter's noise-only variance (README: 57 N at the design point); with the
         * fixed allowance at 100 N, 6 sigma_C - 50 N is no alarm and 6 sigma_C + 150 N one after
         * 2 steps */
        rov_ctrl cn;
        double sC, C1[2], C2[2];
        noisy_settled(&cn, &par);
        sC = cn.sigma_C;
        CHECK_CLOSE(sC, par.p6 / par.d_a * sqrt(cn.X[2][5]), 1e-9 * sC, "sigma_C = p6 / d_a std(d_hat3)");
        CHECK(fabs(sC / 57.0 - 1.0) < 0.15, "sigma_C %g N at the design point, README 57 N", sC);
        cn.par.detect_kappa = 100.0;
        C1[0] = C1[1] = 6.0 * sC - 50.0;
        C2[0] = C2[1] = 6.0 * sC + 150.0;
        CHECK(steps_to_alarm(&cn, C1, 0, 50, &c) == -1, "%g N below 6 sigma_C alarmed", C1[0]);
        CHECK(steps_to_alarm(&cn, C2, 0, 50, &c) == 2, "%g N: not 2 steps over 6 sigma_C", C2[0]);
    }
}

/* The baseline follows what stays below the allowance over base_tau: a held 400 N yaw residual
 * decays as (1 - h / base_tau)^n. */
static void test_baseline(void)
{
    rov_ctrl_params par;
    rov_ctrl c0, c;
    int n;
    rov_ctrl_default_params(&par);
    settled(&c0, &par);
    memcpy(&c, &c0, sizeof c);
    c.d_hat[2] = c.d_base[2] + 400.0 * par.d_a / par.p6;
    for (n = 0; n < 100; ++n)
        probe_step(&c);
    CHECK(!c.fault_detected, "400 N alarmed");
    CHECK_CLOSE(c.r_sbc[2], 400.0 * pow(1.0 - 0.01 / par.base_tau, 100), 0.05, "baseline low-pass over base_tau");
}

/* Isolation of a residual r = dT K_k held constant: each thruster, each sign, decided exactly
 * iso_window_min after the alarm; the fault estimate; reconfiguration drops the thruster and keeps
 * the estimate current; a yaw-only residual and a two-thruster one are cleared as unexplained
 * iso_window_max after they stopped growing, detection re-armed t_rearm later. */
static void set_residual(rov_ctrl *c, const double dT[4])
{
    double F[3];
    rov_ctrl_thrust_map(c->zh[2], dT, c->par.d_a, F);
    c->d_hat[0] = c->d_base[0] + F[0] / c->par.p1;
    c->d_hat[1] = c->d_base[1] + F[1] / c->par.p1;
    c->d_hat[2] = c->d_base[2] + F[2] / c->par.p6;
}

static void test_isolation_probe(void)
{
    rov_ctrl_params par;
    rov_ctrl c0, c;
    int k, sgn, n, reconf;
    rov_ctrl_default_params(&par);
    settled(&c0, &par);
    for (reconf = 1; reconf >= 0; --reconf)
        for (k = 1; k <= 4; ++k)
            for (sgn = -1; sgn <= 1; sgn += 2) {
                double dT[4] = {0.0, 0.0, 0.0, 0.0}, T_before = 0.0;
                memcpy(&c, &c0, sizeof c);
                c.par.reconfig_enabled = reconf;
                dT[k - 1] = 1500.0 * sgn;
                set_residual(&c, dT);
                if (reconf && k == 1) {
                    /* the alarm step widens the translational disturbance prior by (C / p1)^2
                     * (README "Before isolation"): against a twin without FDI, the same step */
                    rov_ctrl off;
                    double a;
                    memcpy(&off, &c, sizeof off);
                    off.par.fdi_enabled = 0;
                    probe_step(&off);
                    probe_step(&c);
                    CHECK(c.fault_detected && c.t_detect == c0.t, "T1 %+d: no alarm at the first step", sgn);
                    a = c.r_sbc[2] / par.p1;
                    CHECK_CLOSE(c.P[0][5] - off.P[0][5], a * a, 1e-9 * a * a, "x prior widened by (C/p1)^2");
                    CHECK_CLOSE(c.P[1][5] - off.P[1][5], a * a, 1e-9 * a * a, "y prior widened by (C/p1)^2");
                    CHECK(c.P[2][5] == off.P[2][5], "yaw prior widened too");
                    memcpy(&c, &c0, sizeof c);
                    set_residual(&c, dT);
                }
                for (n = 0; n < 30 && c.fault_thruster == 0; ++n) {
                    T_before = c.T_model[k - 1];
                    probe_step(&c);
                }
                CHECK(c.fault_thruster == k, "T%d %+d: isolated T%d", k, sgn, c.fault_thruster);
                CHECK(c.t_detect == c0.t, "T%d %+d: detected at %g, not at the first step %g", k, sgn, c.t_detect, c0.t);
                CHECK_CLOSE(c.t_isolate - c.t_detect, par.iso_window_min, 1e-9, "isolated after iso_window_min");
                CHECK(c.isolation_confidence > 0.99, "confidence %g", c.isolation_confidence);
                CHECK_CLOSE(c.fault_estimate, T_before + 1500.0 * sgn, 1.0, "fault estimate = T_cmd + dT");
                if (!reconf) {
                    /* without reconfiguration the estimate stays the command plus the residual */
                    CHECK(!c.reconfigured && c.T[k - 1] != 0.0, "reconfigured with reconfig_enabled 0");
                    T_before = c.T_model[k - 1];
                    probe_step(&c);
                    CHECK_CLOSE(c.fault_estimate, T_before + 1500.0 * sgn, 5.0, "fault estimate after isolation");
                    continue;
                }
                {
                    double r[3];
                    probe_step(&c);
                    CHECK(c.T[k - 1] == 0.0 && c.T_model[k - 1] == c.fault_estimate,
                          "T%d: commanded %g, modelled %g, estimate %g", k, c.T[k - 1], c.T_model[k - 1],
                          c.fault_estimate);
                    /* the residual moved into the estimate */
                    r[0] = c.r_sbc[0]; r[1] = c.r_sbc[1]; r[2] = c.r_sbc[2];
                    CHECK(fabs(r[0]) + fabs(r[1]) + fabs(r[2]) < 5.0, "residual left after the transfer: %g %g %g", r[0], r[1], r[2]);
                    /* an incipient fault keeps growing: 300 N more along K_k lands in the estimate */
                    {
                        const double f0 = c.fault_estimate;
                        dT[k - 1] = 300.0 * sgn;
                        set_residual(&c, dT);
                        probe_step(&c);
                        CHECK_CLOSE(c.fault_estimate - f0, 300.0 * sgn, 1.0, "fault estimate kept current");
                    }
                }
            }
    /* at the design point's noise a fault of T2 that alarms (C over kappa) but whose S and B are
     * within iso_z std of their noise (d_hat1,2 at 2 cm): no thruster is declared on a sign noise
     * could have made, the alarm is cleared as unexplained */
    {
        rov_ctrl cn;
        double dT[4] = {0.0, 0.0, 0.0, 0.0}, sd_S, sd_B, sd_min, kappa;
        noisy_settled(&cn, &par);
        signature_noise(&cn, &sd_S, &sd_B); /* at the settled yaw of 30 deg */
        sd_min = sd_S < sd_B ? sd_S : sd_B;
        kappa = par.detect_kappa > par.detect_kappa_sigma * cn.sigma_C ? par.detect_kappa
                                                                        : par.detect_kappa_sigma * cn.sigma_C;
        /* halfway between what alarms and what is significant */
        dT[1] = 0.5 * (kappa + par.iso_z * sd_min);
        CHECK(kappa + 20.0 < par.iso_z * sd_min, "no room between kappa %g N and iso_z std %g N", kappa,
              par.iso_z * sd_min);
        set_residual(&cn, dT);
        for (n = 0; n < 200; ++n)
            probe_step(&cn);
        CHECK(cn.n_alarms == 1 && cn.fault_thruster == 0 && cn.n_unexplained == 1,
              "%g N under noise: alarms %d, isolated T%d, unexplained %d", dT[1], cn.n_alarms, cn.fault_thruster,
              cn.n_unexplained);
    }
    /* each of S and B is tested against its own noise: with 5 cm in x and 0.5 cm in y at a yaw of
     * 0, S (x) is noisier than B (y); a fault between iso_z std of B and iso_z std of S alarms and is
     * not declared */
    {
        rov_ctrl cn;
        model mm;
        unsigned long long rng = 99;
        const double zd[3] = {1.0, 1.0, 0.0};
        double z[6] = {0, 0, 0, 0, 0, 0}, dT[4] = {0.0, 0.0, 0.0, 0.0}, sd_S, sd_B;
        model_nominal(&mm);
        rov_ctrl_init(&cn, &par, 0.0, z, zd);
        for (n = 0; n < 2000; ++n) {
            const double zm[3] = {z[0] + 0.05 * test_normal(&rng), z[1] + 0.005 * test_normal(&rng),
                                  z[2] + 0.1 * M_PI / 180 * test_normal(&rng)};
            CHECK(rov_ctrl_step(&cn, n * 0.01, 0.01, zm, zd) == 0, "step");
            model_step(&mm, z, cn.T, 0.01);
        }
        signature_noise(&cn, &sd_S, &sd_B); /* near a yaw of 0: S ~ x, B ~ y */
        CHECK(par.iso_z * sd_B + 100.0 < par.iso_z * sd_S && par.detect_kappa + 100.0 < par.iso_z * sd_S,
              "noise std of S %g N, B %g N", sd_S, sd_B);
        /* above what alarms and what B needs, below what S needs */
        dT[1] = par.iso_z * sd_B > par.detect_kappa ? par.iso_z * sd_B : par.detect_kappa;
        dT[1] = 0.5 * (dT[1] + par.iso_z * sd_S);
        set_residual(&cn, dT);
        for (n = 0; n < 200; ++n)
            probe_step(&cn);
        CHECK(cn.n_alarms == 1 && cn.fault_thruster == 0 && cn.n_unexplained == 1,
              "%g N with S in its noise: alarms %d, isolated T%d, unexplained %d", dT[1], cn.n_alarms,
              cn.fault_thruster, cn.n_unexplained);
    }
    /* not a single-thruster fault: a pure yaw moment, and T1 + T2 at 1500 N and 750 N (confidence
     * 0.75 < 0.8 although T1's signature explains 86 % of it) */
    for (k = 0; k < 2; ++k) {
        const double dT_yaw[4] = {-375.0, 375.0, -375.0, 375.0}, dT_two[4] = {1500.0, 750.0, 0.0, 0.0};
        double t_clear = -1.0, t_rearm = -1.0;
        memcpy(&c, &c0, sizeof c);
        set_residual(&c, k == 0 ? dT_yaw : dT_two);
        for (n = 0; n < 300; ++n) {
            const int before = c.n_unexplained;
            const int was_armed = c.armed;
            probe_step(&c);
            if (c.n_unexplained > before)
                t_clear = c.t - 0.01;
            if (!was_armed && c.armed && t_clear >= 0.0)
                t_rearm = c.t - 0.01;
        }
        CHECK(c.fault_thruster == 0 && c.n_alarms == 1 && c.n_unexplained == 1,
              "case %d: isolated T%d, alarms %d, unexplained %d", k, c.fault_thruster, c.n_alarms, c.n_unexplained);
        CHECK_CLOSE(t_clear - c.t_detect, par.iso_window_max, 1e-9, "cleared iso_window_max after the alarm");
        CHECK_CLOSE(t_rearm - t_clear, par.t_rearm, 1e-9, "re-armed t_rearm after the clear");
    }
}

/* Saturation keeps the direction of the demanded force: only the demanded part of the free
 * thrusters is scaled, by sat_scale, around what the fixed thruster needs (T1 at 500 N needs
 * 500 N (1, -1, -1, 1), the null vector of K). */
static void test_saturation_direction(void)
{
    rov_ctrl_params par;
    rov_ctrl c0, sat, free;
    const double n[4] = {1.0, -1.0, -1.0, 1.0};
    int k;
    rov_ctrl_default_params(&par);
    settled(&c0, &par);
    memcpy(&sat, &c0, sizeof sat);
    set_ref(&sat, 0, -20.0, -1.0, -1.0); /* far behind and leaving: more than T_max can give */
    sat.ref_c[2][0] += 1.0;
    memcpy(&free, &sat, sizeof free);
    free.par.T_max = 1e9;
    probe_step(&sat);
    probe_step(&free);
    CHECK(sat.sat_scale < 0.9 && free.sat_scale == 1.0, "scales %g %g", sat.sat_scale, free.sat_scale);
    for (k = 1; k < 4; ++k)
        CHECK_CLOSE(sat.T[k] - 500.0 * n[k], sat.sat_scale * (free.T[k] - 500.0 * n[k]), 1e-6,
                    "saturated command = the fixed part + sat_scale x the demanded part");
    CHECK_CLOSE(sat.T[0], 500.0, 1e-6, "T1 held under saturation");
}

/* A sensor glitch does not inflate the noise estimate: second differences beyond 4 std are
 * clipped (README "Measurement noise from the measurements"). */
static void test_noise_glitch(void)
{
    rov_ctrl_params par;
    rov_ctrl c;
    const double zd[3] = {1.0, 1.0, M_PI / 6};
    double s0;
    int n;
    rov_ctrl_default_params(&par);
    noisy_settled(&c, &par);
    s0 = rov_ctrl_sigma(&c, 0);
    for (n = 0; n < 3; ++n) {
        double zm[3] = {c.zh_pred[0] + (n == 0 ? 0.5 : 0.0), c.zh_pred[1], c.zh_pred[2]};
        CHECK(rov_ctrl_step(&c, c.t, 0.01, zm, zd) == 0, "step");
    }
    CHECK(fabs(rov_ctrl_sigma(&c, 0) / s0 - 1.0) < 0.1, "a 0.5 m glitch moved the noise estimate from %g to %g m",
          s0, rov_ctrl_sigma(&c, 0));
}

/* The reference model: the quintic's endpoint conditions (continuous with the reference state it
 * is planned from, at the target with zero speed and acceleration after T), and its duration
 * T = max(1.875 D / v_max, sqrt(5.7735 D / a_max), 2 |v0| / a_max), shared by x, y and yaw. */
static void quintic_at(const double k[6], double tau, double out[3])
{
    out[0] = k[0] + tau * (k[1] + tau * (k[2] + tau * (k[3] + tau * (k[4] + tau * k[5]))));
    out[1] = k[1] + tau * (2 * k[2] + tau * (3 * k[3] + tau * (4 * k[4] + tau * 5 * k[5])));
    out[2] = 2 * k[2] + tau * (6 * k[3] + tau * (12 * k[4] + tau * 20 * k[5]));
}

static void test_reference(void)
{
    rov_ctrl_params par;
    rov_ctrl c;
    const double z0[3] = {0.0, 0.0, 0.0}, h = 0.01;
    int n, i;
    rov_ctrl_default_params(&par);
    /* a short move is acceleration-limited: 10 cm in sqrt(5.7735 * 0.1 / 0.05) = 3.4 s */
    {
        const double zd[3] = {0.06, 0.08, 0.0};
        rov_ctrl_init(&c, &par, 0.0, z0, zd);
        CHECK_CLOSE(c.ref_T, sqrt(5.773502691896258 * 0.1 / 0.05), 1e-9, "duration of a 10 cm move");
    }
    /* a turn sets the duration of a small translation: pi/2 at 0.1 rad/s takes 1.875 pi/2 / 0.1 */
    {
        const double zd[3] = {0.06, 0.08, M_PI / 2};
        rov_ctrl_init(&c, &par, 0.0, z0, zd);
        CHECK_CLOSE(c.ref_T, 1.875 * (M_PI / 2) / 0.1, 1e-9, "duration set by the yaw");
    }
    /* replanned mid-way: 5 m along x, then at 12 s a new set point; the new trajectory starts
     * from the reference state and ends at rest on the target */
    {
        const double zd1[3] = {5.0, 0.0, 0.0}, zd2[3] = {2.0, 3.0, 0.5};
        double old_c[3][6], old_t0 = 0.0, st[3], end[3], v0;
        rov_ctrl_init(&c, &par, 0.0, z0, zd1);
        for (n = 0; n <= 1200; ++n) {
            const double *zd = n < 1200 ? zd1 : zd2;
            const double zp[3] = {c.zh_pred[0], c.zh_pred[1], c.zh_pred[2]};
            if (n == 1200) {
                memcpy(old_c, c.ref_c, sizeof old_c);
                old_t0 = c.ref_t0;
            }
            CHECK(rov_ctrl_step(&c, n * h, h, zp, zd) == 0, "step");
        }
        v0 = hypot(c.ref_c[0][1], c.ref_c[1][1]);
        CHECK(v0 > 0.1 && fabs(c.ref_c[0][2]) > 1e-4, "not replanned mid-move (v0 %g, a0 %g)", v0, 2 * c.ref_c[0][2]);
        for (i = 0; i < 3; ++i) {
            /* continuous with the previous plan at the previous communication point */
            quintic_at(old_c[i], 12.0 - h - old_t0, st);
            CHECK_CLOSE(c.ref_c[i][0], st[0], 1e-9, "replanned from z_d");
            CHECK_CLOSE(c.ref_c[i][1], st[1], 1e-9, "replanned from zd_dot");
            CHECK_CLOSE(2 * c.ref_c[i][2], st[2], 1e-9, "replanned from zd_ddot");
            quintic_at(c.ref_c[i], c.ref_T, end);
            CHECK_CLOSE(end[0], c.zd_target[i], 1e-9, "quintic ends on the target");
            CHECK_CLOSE(end[1], 0.0, 1e-9, "quintic ends at rest");
            CHECK_CLOSE(end[2], 0.0, 1e-9, "quintic ends without acceleration");
        }
        {
            const double D = hypot(zd2[0] - c.ref_c[0][0], zd2[1] - c.ref_c[1][0]);
            const double T = fmax(fmax(1.875 * D / 0.25, sqrt(5.773502691896258 * D / 0.05)), 2 * v0 / 0.05);
            CHECK_CLOSE(c.ref_T, T, 1e-9, "duration of the replanned move");
        }
    }
    /* stopped at speed where the reference is: no distance left, the duration is the room to
     * brake, 2 |v0| / a_max */
    {
        const double zd1[3] = {5.0, 0.0, 0.0};
        double v0 = 0.0;
        rov_ctrl_init(&c, &par, 0.0, z0, zd1);
        for (n = 0; n <= 1200; ++n) {
            const double zp[3] = {c.zh_pred[0], c.zh_pred[1], c.zh_pred[2]};
            const double stop[3] = {c.z_d[0], c.z_d[1], c.z_d[2]};
            if (n == 1200)
                v0 = hypot(c.zd_dot[0], c.zd_dot[1]);
            CHECK(rov_ctrl_step(&c, n * h, h, zp, n < 1200 ? zd1 : stop) == 0, "step");
        }
        CHECK(v0 > 0.1, "not moving: %g m/s", v0);
        CHECK_CLOSE(c.ref_T, 2.0 * v0 / par.ref_a_max, 1e-9, "duration of a stop at speed");
    }
}

/* The Kalman filter against an independent implementation of the same triple-integrator filter:
 * covariance and noise-only covariance propagated over steps of 4, 10 and 25 ms with the closed-
 * form process noise q [h^5/20 h^4/8 h^3/6; h^3/3 h^2/2; h], corrected with K = P e1 / (P11 + R)
 * (Joseph form here); the estimates move by K nu.  Then the 50 % time of the disturbance
 * estimate's step response with the converged gains against the README table. */
static void test_kalman(void)
{
    rov_ctrl_params par;
    rov_ctrl c, prev;
    model m;
    unsigned long long rng = 4242;
    const double zd[3] = {1.0, 1.0, M_PI / 6}, hs[3] = {0.004, 0.01, 0.025};
    const double sig[3] = {0.02, 0.02, 0.1 * M_PI / 180.0};
    double z[6] = {0, 0, 0, 0, 0, 0}, t = 0.0, worst_P = 0.0, worst_X = 0.0, worst_K = 0.0;
    int n, i, a, b;
    rov_ctrl_default_params(&par);
    model_nominal(&m);
    rov_ctrl_init(&c, &par, 0.0, z, zd);
    for (n = 0; n < 3000; ++n) {
        const double h = hs[n % 3];
        double zm[3];
        memcpy(&prev, &c, sizeof prev);
        for (i = 0; i < 3; ++i)
            zm[i] = z[i] + sig[i] * test_normal(&rng);
        CHECK(rov_ctrl_step(&c, t, h, zm, zd) == 0, "step");
        if (n > 0) {
            for (i = 0; i < 3; ++i) {
                double P[3][3], X[3][3], F[3][3], IK[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}, Pp[3][3], Xp[3][3];
                double K[3], Pn[3][3], Xn[3][3], Pc[3][3], Xc[3][3];
                const double R = rov_ctrl_sigma(&c, i) * rov_ctrl_sigma(&c, i), q = 0.1;
                const double Q[3][3] = {{q * pow(h, 5) / 20, q * pow(h, 4) / 8, q * pow(h, 3) / 6},
                                        {q * pow(h, 4) / 8, q * pow(h, 3) / 3, q * h * h / 2},
                                        {q * pow(h, 3) / 6, q * h * h / 2, q * h}};
                const double nu = i < 2 ? zm[i] - prev.zh_pred[i] : remainder(zm[i] - prev.zh_pred[i], 2 * M_PI);
                unpack6(prev.P[i], P);
                unpack6(prev.X[i], X);
                for (a = 0; a < 3; ++a)
                    K[a] = P[a][0] / (P[0][0] + R);
                for (a = 0; a < 3; ++a)
                    IK[a][0] -= K[a];
                amb(IK, P, IK, Pp);
                amb(IK, X, IK, Xp);
                for (a = 0; a < 3; ++a)
                    for (b = 0; b < 3; ++b) {
                        Pp[a][b] += K[a] * K[b] * R;
                        Xp[a][b] += K[a] * K[b] * R;
                    }
                transition(h, F);
                amb(F, Pp, F, Pn);
                amb(F, Xp, F, Xn);
                unpack6(c.P[i], Pc);
                unpack6(c.X[i], Xc);
                for (a = 0; a < 3; ++a)
                    for (b = 0; b < 3; ++b) {
                        const double sP = sqrt(Pn[a][a] * Pn[b][b]), sX = sqrt(Xn[a][a] * Xn[b][b]);
                        Pn[a][b] += Q[a][b];
                        worst_P = fmax(worst_P, fabs(Pc[a][b] - Pn[a][b]) / (sP + sqrt(Q[a][a] * Q[b][b])));
                        worst_X = fmax(worst_X, fabs(Xc[a][b] - Xn[a][b]) / sX);
                    }
                worst_K = fmax(worst_K, fabs(c.zh[i] - prev.zh_pred[i] - K[0] * nu) / (fabs(K[0] * nu) + 1e-300));
                worst_K = fmax(worst_K, fabs(c.xi[i] - prev.xi_pred[i] - K[1] * nu) / (fabs(K[1] * nu) + 1e-300));
                worst_K = fmax(worst_K, fabs(c.d_hat[i] - prev.d_hat[i] - K[2] * nu) / (fabs(K[2] * nu) + 1e-300));
            }
        }
        model_step(&m, z, c.T, h);
        t += h;
    }
    CHECK(worst_P < 1e-9, "covariance differs from the independent filter by %g (relative)", worst_P);
    CHECK(worst_X < 1e-9, "noise-only covariance differs from the independent filter by %g", worst_X);
    CHECK(worst_K < 1e-9, "estimates not moved by K nu: %g", worst_K);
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


/* Velocity aiding (rov_ctrl_step_v): ignored where sigma_vel is 0 (bit for bit, whatever the input),
 * checked where it is used; with a DVL-grade velocity (3 cm/s) and a gyro (0.1 deg/s) at 2 cm the
 * filter's velocity error is what its covariance claims and several times smaller than position-only,
 * and a stuck thruster is detected and isolated within a fraction of the position-only delays. */
static void velocity_run(const rov_ctrl_params *par, int aided, double *t_det, double *t_iso, int *thr,
                         double *dev, double *verr2, double *vvar)
{
    const double zd[3] = {1.0, 1.0, M_PI / 6}, h = 0.01, sxy = 0.02, sphi = 0.1 * M_PI / 180.0;
    const double sv = 0.03, sr = 0.1 * M_PI / 180.0;
    unsigned long long rng = 424242u;
    rov_ctrl c;
    model m;
    double z[6] = {0, 0, 0, 0, 0, 0};
    long n, nn = 0;
    model_nominal(&m);
    rov_ctrl_init(&c, par, 0.0, z, zd);
    *dev = *verr2 = *vvar = 0.0;
    for (n = 0; n < 4500; ++n) {
        const double t = n * h;
        double zm[3], vm[3];
        if (n == 3000) {
            m.stuck = 2;
            m.T_stuck = 2000.0;
        }
        zm[0] = z[0] + sxy * test_normal(&rng);
        zm[1] = z[1] + sxy * test_normal(&rng);
        zm[2] = z[2] + sphi * test_normal(&rng);
        vm[0] = z[3] + sv * test_normal(&rng);
        vm[1] = z[4] + sv * test_normal(&rng);
        vm[2] = z[5] + sr * test_normal(&rng);
        CHECK(rov_ctrl_step_v(&c, t, h, zm, aided ? vm : NULL, zd) == 0, "step at t = %g", t);
        if (n >= 2000 && n < 3000) {
            *verr2 += (z[3] - c.xi[0]) * (z[3] - c.xi[0]);
            *vvar += c.P[0][3];
            nn++;
        }
        model_step(&m, z, c.T, h);
        if (n >= 3000 && hypot(z[0] - zd[0], z[1] - zd[1]) > *dev)
            *dev = hypot(z[0] - zd[0], z[1] - zd[1]);
    }
    *verr2 /= (double)nn;
    *vvar /= (double)nn;
    *t_det = c.t_detect - 30.0;
    *t_iso = c.t_isolate - 30.0;
    *thr = c.fault_thruster;
}

static void test_velocity_aiding(void)
{
    rov_ctrl_params par;
    rov_ctrl a, b;
    const double zd[3] = {1.0, 1.0, M_PI / 6}, zp[3] = {0.9, 1.1, 0.5};
    const double junk[3] = {5.0, -7.0, 2.0}, nan3[3] = {NAN, NAN, NAN};
    double td0, ti0, dev0, ve0, vv0, td1, ti1, dev1, ve1, vv1;
    int thr0, thr1, k;
    rov_ctrl_default_params(&par);
    CHECK(par.sigma_vel[0] == 0.0 && par.sigma_vel[1] == 0.0 && par.sigma_vel[2] == 0.0,
          "velocity aiding on by default");
    /* not measured: the velocity input changes nothing, and a NaN there is no error */
    rov_ctrl_init(&a, &par, 0.0, zp, zd);
    rov_ctrl_init(&b, &par, 0.0, zp, zd);
    for (k = 0; k < 50; ++k) {
        CHECK(rov_ctrl_step(&a, 0.01 * k, 0.01, zp, zd) == 0, "step");
        CHECK(rov_ctrl_step_v(&b, 0.01 * k, 0.01, zp, k % 2 ? junk : nan3, zd) == 0, "step_v");
    }
    CHECK(memcmp(&a, &b, sizeof a) == 0, "an unused velocity input changed the controller");
    /* measured on one axis: a NaN there is refused and leaves the state as it was */
    par.sigma_vel[1] = 0.03;
    CHECK(rov_ctrl_check_params(&par, NULL, 0) == 0, "sigma_vel2 = 0.03 refused");
    rov_ctrl_init(&b, &par, 0.0, zp, zd);
    CHECK(rov_ctrl_step_v(&b, 0.0, 0.01, zp, junk, zd) == 0, "first step_v");
    a = b;
    {
        const double v_bad[3] = {0.0, NAN, 0.0};
        CHECK(rov_ctrl_step_v(&b, 0.01, 0.01, zp, v_bad, zd) == -1, "NaN on a measured axis accepted");
        CHECK(memcmp(&a, &b, sizeof a) == 0, "state changed by a refused step_v");
    }
    par.sigma_vel[1] = -1.0;
    CHECK(rov_ctrl_check_params(&par, NULL, 0) != 0, "sigma_vel2 = -1 accepted");
    /* one sample: the velocity update is the Kalman update of H = [0 1 0] applied to the estimate
     * and covariance the position update left (sequential = joint, the noises being independent) */
    {
        rov_ctrl pa, pb;
        rov_ctrl_params pv, pp;
        const double z1[3] = {0.95, 1.04, 0.52}, v1[3] = {0.02, -0.03, 0.004};
        double Pm[6], R, S, K[3], post[6], Sv, Kv[3], e;
        int i2;
        rov_ctrl_default_params(&pp);
        pv = pp;
        pv.sigma_vel[0] = pv.sigma_vel[1] = 0.03;
        pv.sigma_vel[2] = 0.002;
        rov_ctrl_init(&pa, &pv, 0.0, zp, zd);
        rov_ctrl_init(&pb, &pp, 0.0, zp, zd);
        CHECK(rov_ctrl_step_v(&pa, 0.0, 0.01, zp, v1, zd) == 0 && rov_ctrl_step(&pb, 0.0, 0.01, zp, zd) == 0, "start");
        for (i2 = 0; i2 < 3; ++i2)
            CHECK(memcmp(pa.P[i2], pb.P[i2], sizeof pa.P[i2]) == 0, "the start used the velocity");
        memcpy(Pm, pb.P[1], sizeof Pm); /* the prior of axis 2 at the next sample */
        CHECK(rov_ctrl_step_v(&pa, 0.01, 0.01, z1, v1, zd) == 0 && rov_ctrl_step(&pb, 0.01, 0.01, z1, zd) == 0, "sample");
        R = rov_ctrl_sigma(&pb, 1) * rov_ctrl_sigma(&pb, 1);
        S = Pm[0] + R;
        K[0] = Pm[0] / S, K[1] = Pm[1] / S, K[2] = Pm[2] / S;
        post[1] = Pm[1] - K[0] * K[1] * S;
        post[3] = Pm[3] - K[1] * K[1] * S;
        post[4] = Pm[4] - K[1] * K[2] * S;
        Sv = post[3] + 0.03 * 0.03;
        Kv[0] = post[1] / Sv, Kv[1] = post[3] / Sv, Kv[2] = post[4] / Sv;
        e = v1[1] - pb.xi[1];
        CHECK_CLOSE(pa.zh[1], pb.zh[1] + Kv[0] * e, 1e-12, "aided y after one sample");
        CHECK_CLOSE(pa.xi[1], pb.xi[1] + Kv[1] * e, 1e-12, "aided y velocity after one sample");
        CHECK_CLOSE(pa.d_hat[1], pb.d_hat[1] + Kv[2] * e, 1e-10, "aided y disturbance after one sample");
        CHECK(fabs(pa.xi[1] - pb.xi[1]) > 1e-6, "the velocity sample moved nothing");
    }
    /* position and velocity at rates of their own: a position held at 25 Hz (a sensor faster than
     * the 20 Hz ROV_MAX_SAMPLE_PERIOD assumes) while the velocity is new at 100 Hz, and a velocity
     * held at 10 Hz (a DVL) while the position is new at 100 Hz; each value is used once, so the
     * noise estimate stays the position's and the velocity error what P says */
    {
        int rates;
        for (rates = 0; rates < 2; ++rates) {
            const double sv = rates == 0 ? 0.03 : 0.01, h = 0.01;
            const int pos_every = rates == 0 ? 4 : 1, vel_every = rates == 0 ? 1 : 10;
            unsigned long long rng = 777u + (unsigned)rates;
            rov_ctrl_params pr;
            rov_ctrl c2;
            model m2;
            double z[6] = {0, 0, 0, 0, 0, 0}, zm[3] = {0, 0, 0}, vm[3] = {0, 0, 0}, err2 = 0.0, var = 0.0;
            long n, nn = 0;
            int q;
            rov_ctrl_default_params(&pr);
            pr.sigma_vel[0] = pr.sigma_vel[1] = sv;
            pr.sigma_vel[2] = 0.002;
            model_nominal(&m2);
            rov_ctrl_init(&c2, &pr, 0.0, z, zd);
            for (n = 0; n < 4000; ++n) {
                if (n % pos_every == 0) {
                    zm[0] = z[0] + 0.02 * test_normal(&rng);
                    zm[1] = z[1] + 0.02 * test_normal(&rng);
                    zm[2] = z[2] + 0.1 * M_PI / 180.0 * test_normal(&rng);
                }
                if (n % vel_every == 0)
                    for (q = 0; q < 3; ++q)
                        vm[q] = z[3 + q] + (q < 2 ? sv : 0.002) * test_normal(&rng);
                CHECK(rov_ctrl_step_v(&c2, n * h, h, zm, vm, zd) == 0, "step");
                if (n >= 2000) {
                    err2 += (z[3] - c2.xi[0]) * (z[3] - c2.xi[0]);
                    var += c2.P[0][3];
                    nn++;
                }
                model_step(&m2, z, c2.T, h);
            }
            CHECK(fabs(rov_ctrl_sigma(&c2, 0) / 0.02 - 1.0) < 0.3, "rates %d: position noise estimated %g m, not 0.02",
                  rates, rov_ctrl_sigma(&c2, 0));
            CHECK(err2 / nn < 2.0 * var / nn && err2 / nn > 0.25 * var / nn,
                  "rates %d: velocity error variance %g, filter's %g", rates, err2 / nn, var / nn);
            CHECK(c2.n_alarms == 0, "rates %d: %d alarms without a fault", rates, c2.n_alarms);
        }
    }
    /* the same noisy run and fault, position-only and aided */
    rov_ctrl_default_params(&par);
    velocity_run(&par, 0, &td0, &ti0, &thr0, &dev0, &ve0, &vv0);
    par.sigma_vel[0] = par.sigma_vel[1] = 0.03;
    par.sigma_vel[2] = 0.1 * M_PI / 180.0;
    velocity_run(&par, 1, &td1, &ti1, &thr1, &dev1, &ve1, &vv1);
    CHECK(ve1 < 2.0 * vv1 && ve1 > 0.25 * vv1, "aided: velocity error variance %g, filter's %g", ve1, vv1);
    CHECK(ve1 < 0.25 * ve0, "aided velocity error variance %g not under a quarter of position-only %g", ve1, ve0);
    CHECK(thr0 == 2 && thr1 == 2, "isolated T%d position-only, T%d aided (T2 stuck)", thr0, thr1);
    CHECK(td1 > 0.0 && td1 < 0.1 && ti1 < 0.3 && ti1 < 0.7 * ti0,
          "aided: detected %g s, isolated %g s after the fault (position-only %g, %g)", td1, ti1, td0, ti0);
    CHECK(dev1 < 0.1 && dev1 < 0.5 * dev0, "aided: post-fault deviation %g m (position-only %g m)", dev1, dev0);
    fprintf(stderr, "velocity aiding: detect %.3f/%.3f s, isolate %.3f/%.3f s, deviation %.3f/%.3f m, "
            "velocity error var %.3g/%.3g (filter %.3g) position-only/aided\n", td0, td1, ti0, ti1, dev0, dev1,
            ve0, ve1, vv1);
}

int main(int argc, char **argv)
{
    const int quick = argc > 1 && strcmp(argv[1], "quick") == 0;
    test_params();
    test_check_state();
    test_finite();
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
    test_eq7_terms();
    if (!quick) /* 20 s of noisy loop: valgrind checks the same calls in the tests above */
        test_width_from_noise();
    test_compensation();
    test_cusum();
    test_baseline();
    test_isolation_probe();
    test_reference();
    test_saturation_direction();
    test_noise_glitch();
    test_velocity_aiding();
    if (!quick)
        test_kalman();
    return check_summary();
}
