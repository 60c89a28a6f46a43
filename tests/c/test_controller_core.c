/*
 * Unit tests of controller_c/rov_controller.c, independent of the plant code: parameter checks,
 * the thrust map against hand-derived values, allocation (redundant thruster held, demanded force
 * produced, saturation within T_max keeping the direction), the step contract (state untouched on
 * bad input, Gauss-Seidel semantics), the observer against a model integrated here (exact
 * velocities recovered without differentiation, a constant disturbance estimated, bounded error),
 * and detection/isolation/reconfiguration of a stuck thruster of every index in that model.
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
        {"obs_omega", &bad.obs_omega, 0.0}, {"width2", &bad.width[1], -0.1},
        {"rho_obs3", &bad.rho_obs[2], NAN}, {"rho1", &bad.rho[0], -1.0},
        {"p1", &bad.p1, 0.0}, {"p6", &bad.p6, -5.0}, {"d_a", &bad.d_a, 0.0},
        {"T_max", &bad.T_max, 0.0}, {"h_obs_max", &bad.h_obs_max, 0.0},
        {"h_comm_max", &bad.h_comm_max, -1.0}, {"s_threshold3", &bad.s_threshold[2], 0.0},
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
    bad.hist_next = ROV_CTRL_HIST;
    CHECK(rov_ctrl_check_state(&bad, msg, sizeof msg) != 0 && strstr(msg, "history"),
          "hist_next out of range: %s", msg);
    bad = c;
    bad.hist_count = -1;
    CHECK(rov_ctrl_check_state(&bad, msg, sizeof msg) != 0, "hist_count -1 accepted");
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
    {
        const double far[3] = {-50.0, 80.0, -2.0};
        const double zp[3] = {0.0, 0.0, 0.0};
        double Fu[3];
        rov_ctrl_init(&c, &par, 0.0, zp, far);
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

static void test_observer(void)
{
    rov_ctrl_params par;
    rov_ctrl c;
    model m;
    loop_stats st;
    const double zd[3] = {1.0, 1.0, M_PI / 6};
    rov_ctrl_default_params(&par);
    /* exact model: the velocity estimates converge to the model's velocities */
    model_nominal(&m);
    closed_loop(&c, &par, &m, 40.0, 5.0, zd, &st);
    CHECK(st.e_max[0] < 1e-5 && st.e_max[1] < 1e-5 && st.e_max[2] < 1e-5,
          "observation error with the exact model: %g %g %g", st.e_max[0], st.e_max[1], st.e_max[2]);
    CHECK(st.err_end[0] < 1e-4 && st.err_end[1] < 1e-4 && st.err_end[2] < 1e-4,
          "not regulated: %g %g %g", st.err_end[0], st.err_end[1], st.err_end[2]);
    CHECK(st.T_abs_max <= par.T_max, "|T| = %g", st.T_abs_max);
    CHECK(!c.fault_detected && c.armed, "detected %d armed %d", c.fault_detected, c.armed);
    /* a constant unmodelled force within the bound is estimated (integral action: no offset) */
    model_nominal(&m);
    m.F_extra[0] = 150.0;
    m.F_extra[2] = -40.0;
    closed_loop(&c, &par, &m, 40.0, 5.0, zd, &st);
    CHECK_CLOSE(c.d_hat[0], 150.0 / 3000.0, 1e-6, "d_hat1 of a 150 N force");
    CHECK_CLOSE(c.d_hat[2], -40.0 / 1000.0, 1e-6, "d_hat3 of a -40 N m moment");
    CHECK(st.err_end[0] < 1e-4 && st.err_end[2] < 1e-4, "offset with a constant force: %g %g",
          st.err_end[0], st.err_end[2]);
    CHECK(st.e_max[0] < 1e-4 && st.e_max[2] < 1e-4, "observation error: %g %g", st.e_max[0], st.e_max[2]);
    CHECK(!c.fault_detected, "a force within the uncertainty bound was taken for a fault");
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
            CHECK(c.isolation_confidence > 0.9, "T%d: confidence %g", k, c.isolation_confidence);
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

static void test_setpoint_move_disarms(void)
{
    rov_ctrl_params par;
    rov_ctrl c;
    model m;
    loop_stats st;
    const double zd[3] = {1.0, 1.0, M_PI / 6}, zd2[3] = {1.5, 1.0, M_PI / 6};
    double z[6] = {1.0, 1.0, M_PI / 6, 0, 0, 0};
    rov_ctrl_default_params(&par);
    model_nominal(&m);
    closed_loop(&c, &par, &m, 10.0, 5.0, zd, &st);
    CHECK(c.armed, "not armed after 10 s");
    (void)z;
    {
        const double zp[3] = {1.0, 1.0, M_PI / 6};
        CHECK(rov_ctrl_step(&c, 10.0, 0.01, zp, zd2) == 0, "step");
        CHECK(!c.armed && !c.fault_detected, "a set-point move: armed %d detected %d", c.armed,
              c.fault_detected);
    }
}

static void test_yaw_wrap(void)
{
    rov_ctrl_params par;
    rov_ctrl c, d;
    const double zd[3] = {0.0, 0.0, 179.0 * M_PI / 180.0};
    const double z1[3] = {0.0, 0.0, -179.0 * M_PI / 180.0};
    double z2[3] = {0.0, 0.0, -179.0 * M_PI / 180.0 + 2.0 * M_PI};
    rov_ctrl_default_params(&par);
    /* -179 deg is 2 deg from +179 deg: the yaw error is taken the short way round */
    rov_ctrl_init(&c, &par, 0.0, z1, zd);
    CHECK(rov_ctrl_step(&c, 0.0, 0.01, z1, zd) == 0, "step");
    CHECK_CLOSE(c.s[2], par.lambda[2] * (2.0 * M_PI / 180.0), 1e-12, "s3 across +-pi");
    /* a measured yaw that wraps by 2 pi between samples is not a rotation */
    memcpy(&d, &c, sizeof d);
    CHECK(rov_ctrl_step(&c, 0.01, 0.01, z1, zd) == 0 && rov_ctrl_step(&d, 0.01, 0.01, z2, zd) == 0, "steps");
    CHECK_CLOSE(c.xi[2], d.xi[2], 1e-9, "xi3 after a 2 pi wrap of the measurement");
    /* (the command may differ: eq. (1)'s p8 sin((phi - phi_c)/2) is not 2 pi-periodic, so the
     * nominal model is evaluated at the yaw as measured) */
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
    test_observer();
    test_fdi(quick);
    test_setpoint_move_disarms();
    test_yaw_wrap();
    test_huge_inputs();
    return check_summary();
}
