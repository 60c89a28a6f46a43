/*
 * Unit tests of plant_c/rov_plant.c: eq. (1)-(2) against hand-derived values, the redundancy of
 * the thruster map, saturation, faults (11)/(12) and their latching, the exact fault-time split of
 * rov_plant_step, the sub-step count, parameter checks and non-finite detection; the sensor: its
 * counter-based normal generator (moments, normality, independence over 1e5 draws), the
 * sample-index rule, sampling inside a step and at Model Exchange events.
 * Built and run by tests/test_plant_core.py; prints one line per failed check, exits 1 on failure.
 */
#include "rov_plant.h"

#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "check.h"

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

static double max_abs_diff(const double *a, const double *b, int n)
{
    double d = 0.0;
    int i;
    for (i = 0; i < n; ++i)
        if (fabs(a[i] - b[i]) > d)
            d = fabs(a[i] - b[i]);
    return d;
}

/* Field-wise: memcmp would also compare the struct's padding bytes. */
static int same_state(const rov_plant *a, const rov_plant *b)
{
    return a->t == b->t && memcmp(a->z, b->z, sizeof a->z) == 0
           && memcmp(a->T_cmd, b->T_cmd, sizeof a->T_cmd) == 0
           && memcmp(&a->T_pre, &b->T_pre, sizeof a->T_pre) == 0
           && a->fault_latched == b->fault_latched && a->t_start == b->t_start
           && a->sensor_k == b->sensor_k && memcmp(a->meas, b->meas, sizeof a->meas) == 0;
}

/* Nominal parameters without current or cable moment: z = 0, T = 0 is then an equilibrium. */
static void quiet_params(rov_plant_params *par)
{
    rov_plant_default_params(par);
    par->Vcx = 0.0;
    par->Vcy = 0.0;
    par->p9 = 0.0;
}

static void test_defaults(void)
{
    rov_plant_params par;
    char msg[200];
    rov_plant_default_params(&par);
    CHECK(par.p1 == 3000.0 && par.p2 == 807.0 && par.p3 == 1345.0 && par.p4 == 10.8
              && par.p5 == 923.0 && par.p6 == 1000.0 && par.p7 == 738.0 && par.p8 == 336.0
              && par.p9 == 50.0,
          "nominal p1..p9 of DESIGN.md section 3");
    CHECK_CLOSE(par.d_a, 1.3 * sqrt(0.5), 1e-15, "d_a = (0.8 + 0.5) sin(pi/4)");
    CHECK_CLOSE(par.d_a, 0.919, 5e-4, "d_a rounds to 0.919 m");
    CHECK(par.T_max == 3000.0 && par.Vcx == 0.1 && par.Vcy == 0.1 && par.h_max == 1e-3,
          "T_max, Vc, h_max");
    CHECK(par.fault_thruster == 0 && par.fault_type == 0, "no fault by default");
    CHECK(rov_plant_check_params(&par, msg, sizeof msg) == 0, "defaults rejected: %s", msg);
}

static void expect_rejected(const rov_plant_params *par, const char *needle)
{
    char msg[200];
    int rc = rov_plant_check_params(par, msg, sizeof msg);
    CHECK(rc == -1, "expected rejection with \"%s\", got rc %d", needle, rc);
    CHECK(strstr(msg, needle) != NULL, "message \"%s\" lacks \"%s\"", msg, needle);
}

static void test_check_params(void)
{
    rov_plant_params base, par;
    char msg[200];
    rov_plant_default_params(&base);

    par = base; par.p1 = -1.0;           expect_rejected(&par, "p1 = -1 must be > 0");
    par = base; par.p6 = 0.0;            expect_rejected(&par, "p6 = 0 must be > 0");
    par = base; par.T_max = -5.0;        expect_rejected(&par, "T_max = -5 must be > 0");
    par = base; par.h_max = 0.0;         expect_rejected(&par, "h_max = 0 must be > 0");
    par = base; par.p3 = NAN;            expect_rejected(&par, "p3 = nan must be finite");
    par = base; par.Vcy = INFINITY;      expect_rejected(&par, "Vcy = inf must be finite");
    par = base; par.z0[5] = -INFINITY;   expect_rejected(&par, "phi_dot0 = -inf must be finite");
    par = base; par.p1 = NAN;            expect_rejected(&par, "p1 = nan must be finite");
    par = base; par.fault_time = NAN;    expect_rejected(&par, "fault_time");
    par = base; par.fault_thruster = 5;  expect_rejected(&par, "fault_thruster = 5");
    par = base; par.fault_thruster = -1; expect_rejected(&par, "fault_thruster = -1");
    par = base; par.fault_type = 3;      expect_rejected(&par, "fault_type = 3");
    par = base; par.fault_type = 2; par.fault_tau = 0.0;
    expect_rejected(&par, "fault_tau = 0 must be > 0");
    par = base; par.fault_thruster = 2; par.fault_type = 1; par.fault_value = 3000.5;
    expect_rejected(&par, "fault_value = 3000.5");
    par = base; par.fault_thruster = 2; par.fault_type = 1; par.fault_value = -3000.0;
    CHECK(rov_plant_check_params(&par, msg, sizeof msg) == 0, "|T-bar| = T_max allowed: %s", msg);
    /* T-bar only matters when a fault is configured */
    par = base; par.fault_thruster = 0; par.fault_type = 1; par.fault_value = 1e6;
    CHECK(rov_plant_check_params(&par, msg, sizeof msg) == 0, "unconfigured T-bar: %s", msg);
    par = base; par.fault_type = 1; par.fault_tau = -1.0;
    CHECK(rov_plant_check_params(&par, msg, sizeof msg) == 0, "tau unused for type 1: %s", msg);
    /* a short buffer truncates, never overflows; a NULL buffer is allowed */
    par = base; par.p1 = -1.0;
    {
        char tiny[6] = "xxxxx";
        CHECK(rov_plant_check_params(&par, tiny, 4) == -1 && tiny[3] == '\0' && tiny[4] == 'x',
              "truncation");
        CHECK(rov_plant_check_params(&par, NULL, 0) == -1, "NULL msg");
    }
}

static void test_equilibrium_and_current(void)
{
    rov_plant_params par;
    const double z0[ROV_PLANT_NZ] = {0, 0, 0, 0, 0, 0};
    const double T0[ROV_PLANT_NT] = {0, 0, 0, 0};
    double dz[ROV_PLANT_NZ];
    double Vc, expect;
    quiet_params(&par);
    rov_plant_derivatives(&par, z0, T0, dz);
    CHECK(max_abs_diff(dz, z0, ROV_PLANT_NZ) == 0.0, "z = 0 is an equilibrium without current");

    /* At rest in a current along +x at phi = 0: drag p2 Vcx|Vc| plus current force p5 Vcx|Vc|. */
    rov_plant_default_params(&par);
    par.Vcx = 0.3;
    par.Vcy = 0.0;
    rov_plant_derivatives(&par, z0, T0, dz);
    expect = (par.p2 + par.p5) * 0.3 * 0.3 / par.p1;
    CHECK_CLOSE(dz[3], expect, 1e-15, "x_dd at rest in current");
    CHECK(dz[4] == 0.0, "no lateral force from a current along x");
    /* phi_c = 0, phi = 0: sin term vanishes, only the cable moment p9 remains */
    CHECK_CLOSE(dz[5], -par.p9 / par.p6, 1e-15, "yaw acceleration = -p9/p6");

    /* Drifting with the current (V = 0): no drag, only p5 and the cable restoring term p4. */
    rov_plant_default_params(&par);
    {
        double z[ROV_PLANT_NZ] = {2.0, -1.0, 0.4, par.Vcx, par.Vcy, 0.0};
        const double phi_c = M_PI / 4.0;
        Vc = hypot(par.Vcx, par.Vcy);
        rov_plant_derivatives(&par, z, T0, dz);
        CHECK_CLOSE(dz[0], par.Vcx, 0.0, "x_dot");
        CHECK_CLOSE(dz[3], (-par.p4 * 2.0 + par.p5 * par.Vcx * Vc) / par.p1, 1e-15, "x_dd drift");
        CHECK_CLOSE(dz[4], (par.p4 * 1.0 + par.p5 * par.Vcy * Vc) / par.p1, 1e-15, "y_dd drift");
        CHECK_CLOSE(dz[5], (-par.p8 * Vc * Vc * sin((0.4 - phi_c) / 2.0) - par.p9) / par.p6, 1e-15,
                    "phi_dd drift");
    }
}

static void test_drag_terms(void)
{
    rov_plant_params par;
    const double T0[ROV_PLANT_NT] = {0, 0, 0, 0};
    double dz[ROV_PLANT_NZ];
    quiet_params(&par);
    par.p4 = 0.0;
    {
        /* phi = 0: x-drag uses p2, y-drag uses p3; |V| couples the axes */
        double z[ROV_PLANT_NZ] = {0, 0, 0, 0.3, -0.4, 0};
        rov_plant_derivatives(&par, z, T0, dz);
        CHECK_CLOSE(dz[3], -par.p2 * 0.3 * 0.5 / par.p1, 1e-15, "x drag at phi = 0");
        CHECK_CLOSE(dz[4], par.p3 * 0.4 * 0.5 / par.p1, 1e-15, "y drag at phi = 0");
    }
    {
        /* phi = -pi/2: the side walls swap */
        double z[ROV_PLANT_NZ] = {0, 0, -M_PI / 2.0, 0.3, -0.4, -2.0};
        rov_plant_derivatives(&par, z, T0, dz);
        CHECK_CLOSE(dz[3], -par.p3 * 0.3 * 0.5 / par.p1, 1e-12, "x drag at phi = -pi/2");
        CHECK_CLOSE(dz[4], par.p2 * 0.4 * 0.5 / par.p1, 1e-12, "y drag at phi = -pi/2");
        CHECK_CLOSE(dz[5], par.p7 * 4.0 / par.p6, 1e-15, "yaw drag opposes phi_dot");
    }
}

static void test_thruster_map(void)
{
    rov_plant_params par;
    const double z0[ROV_PLANT_NZ] = {0, 0, 0, 0, 0, 0};
    double dz[ROV_PLANT_NZ], dz0[ROV_PLANT_NZ];
    const double c = cos(M_PI / 4.0);
    quiet_params(&par);
    {
        /* all four forward: S = 4t along the body diagonal at a = pi/4 */
        const double T[ROV_PLANT_NT] = {100, 100, 100, 100};
        rov_plant_derivatives(&par, z0, T, dz);
        CHECK_CLOSE(dz[3], 400.0 * c / par.p1, 1e-15, "Tx of S");
        CHECK_CLOSE(dz[4], 0.0, 1e-15, "Ty of S at phi = 0");
        CHECK_CLOSE(dz[5], 0.0, 1e-15, "Mz of S");
    }
    {
        /* B = 4t: across the diagonal */
        const double T[ROV_PLANT_NT] = {-100, -100, 100, 100};
        rov_plant_derivatives(&par, z0, T, dz);
        CHECK_CLOSE(dz[3], 0.0, 1e-15, "Tx of B at phi = 0");
        CHECK_CLOSE(dz[4], 400.0 * c / par.p1, 1e-15, "Ty of B");
    }
    {
        /* C = 4t: pure yaw, Mz = C d_a */
        const double T[ROV_PLANT_NT] = {-100, 100, -100, 100};
        rov_plant_derivatives(&par, z0, T, dz);
        CHECK_CLOSE(dz[3], 0.0, 1e-15, "Tx of C");
        CHECK_CLOSE(dz[4], 0.0, 1e-15, "Ty of C");
        CHECK_CLOSE(dz[5], 400.0 * par.d_a / par.p6, 1e-15, "Mz of C");
    }
    {
        /* the null vector [1,-1,-1,1] of K produces nothing: the redundant thruster */
        const double T0[ROV_PLANT_NT] = {0, 0, 0, 0};
        const double Tn[ROV_PLANT_NT] = {700, -700, -700, 700};
        double z[ROV_PLANT_NZ] = {0.3, -0.2, 1.1, 0.05, -0.02, 0.1};
        rov_plant_derivatives(&par, z, T0, dz0);
        rov_plant_derivatives(&par, z, Tn, dz);
        CHECK(max_abs_diff(dz, dz0, ROV_PLANT_NZ) < 1e-15, "null-space thrust changed dz by %g",
              max_abs_diff(dz, dz0, ROV_PLANT_NZ));
    }
    {
        /* (Tx, Ty) rotate with phi: |(Tx, Ty)| is independent of the heading */
        const double T[ROV_PLANT_NT] = {300, -50, 120, 800};
        double z[ROV_PLANT_NZ] = {0, 0, 0, 0, 0, 0};
        double n0, n1;
        rov_plant_derivatives(&par, z, T, dz0);
        z[2] = 2.3;
        rov_plant_derivatives(&par, z, T, dz);
        n0 = hypot(dz0[3], dz0[4]);
        n1 = hypot(dz[3], dz[4]);
        CHECK_CLOSE(n1, n0, 1e-15, "force magnitude invariant under heading");
        CHECK_CLOSE(atan2(dz[4], dz[3]) - atan2(dz0[4], dz0[3]), 2.3, 1e-12,
                    "force turns with phi");
    }
}

static void test_symmetry_in_motion(void)
{
    /* Pure surge thrust at phi = 0 without current: y and phi stay exactly at rest. */
    rov_plant_params par;
    rov_plant m;
    int k;
    quiet_params(&par);
    rov_plant_init(&m, &par, 0.0);
    m.T_cmd[0] = m.T_cmd[1] = m.T_cmd[2] = m.T_cmd[3] = 500.0;
    for (k = 0; k < 20; ++k)
        CHECK(rov_plant_step(&m, 0.1) == 0, "step %d", k);
    CHECK(m.z[0] > 0.0 && m.z[3] > 0.0, "surge moved forward");
    CHECK(m.z[1] == 0.0 && m.z[2] == 0.0 && m.z[4] == 0.0 && m.z[5] == 0.0,
          "surge leaked into y/phi: %g %g %g %g", m.z[1], m.z[2], m.z[4], m.z[5]);
    CHECK_CLOSE(m.t, 2.0, 1e-14, "time advanced by the steps");

    /* Turning the body by pi reverses every thruster's direction (eq. 2) while the drag of
     * eq. (1) only sees |cos phi|, |sin phi|: x and y mirror, phi shifts by pi. */
    {
        rov_plant a, b;
        rov_plant_params par_b = par;
        par_b.z0[2] = M_PI;
        rov_plant_init(&a, &par, 0.0);
        rov_plant_init(&b, &par_b, 0.0);
        a.T_cmd[0] = 300; a.T_cmd[1] = -1200; a.T_cmd[2] = 40; a.T_cmd[3] = 900;
        memcpy(b.T_cmd, a.T_cmd, sizeof a.T_cmd);
        for (k = 0; k < 10; ++k) {
            rov_plant_step(&a, 0.25);
            rov_plant_step(&b, 0.25);
        }
        CHECK(fabs(a.z[0]) > 0.1 && fabs(a.z[1]) > 0.1 && fabs(a.z[2]) > 0.1, "the run moved");
        CHECK_CLOSE(b.z[0], -a.z[0], 1e-12, "x mirrored");
        CHECK_CLOSE(b.z[1], -a.z[1], 1e-12, "y mirrored");
        CHECK_CLOSE(b.z[2], a.z[2] + M_PI, 1e-12, "phi shifted by pi");
        CHECK_CLOSE(b.z[3], -a.z[3], 1e-12, "x_dot mirrored");
        CHECK_CLOSE(b.z[4], -a.z[4], 1e-12, "y_dot mirrored");
        CHECK_CLOSE(b.z[5], a.z[5], 1e-12, "phi_dot unchanged");
    }
    /* Pure yaw commands of opposite sign turn exactly opposite ways and do not translate. */
    {
        rov_plant a, b;
        rov_plant_init(&a, &par, 0.0);
        rov_plant_init(&b, &par, 0.0);
        a.T_cmd[0] = a.T_cmd[2] = -400.0;
        a.T_cmd[1] = a.T_cmd[3] = 400.0;
        for (k = 0; k < ROV_PLANT_NT; ++k)
            b.T_cmd[k] = -a.T_cmd[k];
        for (k = 0; k < 10; ++k) {
            rov_plant_step(&a, 0.25);
            rov_plant_step(&b, 0.25);
        }
        CHECK(a.z[2] > 0.1 && b.z[2] == -a.z[2] && b.z[5] == -a.z[5], "yaw mirror %g %g", a.z[2],
              b.z[2]);
        CHECK(a.z[0] == 0.0 && a.z[1] == 0.0, "pure yaw translated: %g %g", a.z[0], a.z[1]);
    }
}

static void test_saturation(void)
{
    rov_plant_params par;
    rov_plant m;
    double T[ROV_PLANT_NT];
    rov_plant_default_params(&par);
    rov_plant_init(&m, &par, 0.0);
    m.T_cmd[0] = 5000.0;
    m.T_cmd[1] = -1e9;
    m.T_cmd[2] = 2999.5;
    m.T_cmd[3] = -3000.0;
    rov_plant_actual_thrust(&m, 0.0, T);
    CHECK(T[0] == 3000.0 && T[1] == -3000.0 && T[2] == 2999.5 && T[3] == -3000.0,
          "saturation: %g %g %g %g", T[0], T[1], T[2], T[3]);
    /* the dynamics see the saturated thrust: commanding 5000 equals commanding 3000 */
    {
        rov_plant a, b;
        rov_plant_init(&a, &par, 0.0);
        rov_plant_init(&b, &par, 0.0);
        a.T_cmd[2] = 5000.0;
        b.T_cmd[2] = 3000.0;
        rov_plant_step(&a, 0.5);
        rov_plant_step(&b, 0.5);
        CHECK(max_abs_diff(a.z, b.z, ROV_PLANT_NZ) == 0.0, "saturated step differs");
    }
    /* an infinite command is a saturated one (the FMI layer refuses it before it gets here) */
    m.T_cmd[0] = INFINITY;
    m.T_cmd[1] = -INFINITY;
    rov_plant_actual_thrust(&m, 0.0, T);
    CHECK(T[0] == 3000.0 && T[1] == -3000.0, "inf saturates: %g %g", T[0], T[1]);
}

static void test_fault_values(void)
{
    rov_plant_params par;
    rov_plant m;
    double T[ROV_PLANT_NT];
    rov_plant_default_params(&par);
    par.fault_thruster = 2;
    par.fault_type = ROV_FAULT_ABRUPT;
    par.fault_time = 70.0;
    par.fault_value = 2000.0;
    rov_plant_init(&m, &par, 0.0);
    m.T_cmd[1] = 4000.0;
    rov_plant_actual_thrust(&m, 69.999, T);
    CHECK(T[1] == 3000.0, "before t_j the saturated command acts: %g", T[1]);
    rov_plant_actual_thrust(&m, 70.0, T);
    CHECK(T[1] == 3000.0, "at t_j before the event: left limit: %g", T[1]);
    rov_plant_actual_thrust(&m, 70.001, T);
    CHECK(T[1] == 2000.0, "past t_j without the event: faulted anyway: %g", T[1]);
    rov_plant_update_fault(&m, 70.0);
    rov_plant_actual_thrust(&m, 70.0, T);
    CHECK(T[1] == 2000.0 && T[0] == 0.0, "eq. (11) holds from t_j on (inclusive): %g", T[1]);
    par.fault_value = 0.0;
    rov_plant_init(&m, &par, 0.0);
    m.T_cmd[1] = 800.0;
    rov_plant_actual_thrust(&m, 100.0, T);
    CHECK(T[1] == 0.0, "dead thruster: %g", T[1]);

    /* eq. (12): T_pre + (T-bar - T_pre)(1 - exp(-(t - t_j)/theta)) */
    par.fault_type = ROV_FAULT_INCIPIENT;
    par.fault_value = -1000.0;
    par.fault_tau = 4.0;
    rov_plant_init(&m, &par, 0.0);
    m.T_cmd[1] = 600.0;
    rov_plant_actual_thrust(&m, 70.0, T);
    CHECK(T[1] == 600.0, "eq. (12) is continuous at t_j: %g", T[1]);
    rov_plant_update_fault(&m, 69.0);
    CHECK(!m.fault_latched, "latched before t_j");
    rov_plant_update_fault(&m, 70.0);
    CHECK(m.fault_latched && m.T_pre == 600.0, "latch at the event: %d %g", m.fault_latched,
          m.T_pre);
    m.T_cmd[1] = -2500.0; /* later commands no longer matter */
    rov_plant_update_fault(&m, 71.0);
    CHECK(m.T_pre == 600.0, "latch is once only: %g", m.T_pre);
    rov_plant_actual_thrust(&m, 74.0, T);
    CHECK_CLOSE(T[1], 600.0 + (-1000.0 - 600.0) * (1.0 - exp(-1.0)), 1e-12, "one tau after t_j");
    rov_plant_actual_thrust(&m, 70.0 + 400.0, T);
    CHECK_CLOSE(T[1], -1000.0, 1e-9, "settles at T-bar");
    CHECK(T[0] == 0.0 && T[2] == 0.0 && T[3] == 0.0, "only the faulty thruster changes");
    /* T_j(t_j^-) is the thrust that acted, so a command beyond T_max latches T_max: eq. (12)
     * starts where the thruster was, without a jump */
    rov_plant_init(&m, &par, 0.0);
    m.T_cmd[1] = -5000.0;
    rov_plant_update_fault(&m, 70.0);
    CHECK(m.T_pre == -3000.0, "latched an unsaturated command: %g", m.T_pre);
    rov_plant_actual_thrust(&m, 70.0, T);
    CHECK(T[1] == -3000.0, "eq. (12) jumps at t_j from a saturated command: %g", T[1]);
}

/* Reference for the split test: plain fixed steps that land exactly on t_j. */
static void run_split_reference(const rov_plant_params *par, const double T_cmd[ROV_PLANT_NT],
                                double t_j, double t_end, double z[ROV_PLANT_NZ])
{
    rov_plant m;
    rov_plant_init(&m, par, 0.0);
    memcpy(m.T_cmd, T_cmd, sizeof m.T_cmd);
    rov_plant_step(&m, t_j);
    rov_plant_step(&m, t_end - t_j);
    memcpy(z, m.z, sizeof m.z);
}

static void test_fault_split(void)
{
    /* A fault time inside a communication step must land on an internal grid point: one step
     * across t_j equals two steps meeting at t_j, and differs from a fault rounded to the step. */
    const double T_cmd[ROV_PLANT_NT] = {500, 1500, -800, 2500};
    int type;
    for (type = 1; type <= 2; ++type) {
        rov_plant_params par;
        rov_plant m;
        double z_ref[ROV_PLANT_NZ], z_round[ROV_PLANT_NZ];
        rov_plant_default_params(&par);
        par.h_max = 0.05;
        par.fault_thruster = 4;
        par.fault_type = type;
        par.fault_time = 0.1237;
        par.fault_value = -2000.0;
        par.fault_tau = 0.3;

        rov_plant_init(&m, &par, 0.0);
        memcpy(m.T_cmd, T_cmd, sizeof m.T_cmd);
        CHECK(rov_plant_step(&m, 0.5) == 0, "step");
        run_split_reference(&par, T_cmd, 0.1237, 0.5, z_ref);
        CHECK(max_abs_diff(m.z, z_ref, ROV_PLANT_NZ) < 1e-13, "type %d: split vs reference %g",
              type, max_abs_diff(m.z, z_ref, ROV_PLANT_NZ));
        CHECK(m.fault_latched && m.T_pre == 2500.0, "type %d: T_pre %g", type, m.T_pre);

        par.fault_time = 0.15; /* what rounding t_j to a 0.05 grid would give */
        run_split_reference(&par, T_cmd, 0.15, 0.5, z_round);
        CHECK(max_abs_diff(m.z, z_round, ROV_PLANT_NZ) > 1e-6,
              "type %d: test cannot tell an exact split from a rounded one (%g)", type,
              max_abs_diff(m.z, z_round, ROV_PLANT_NZ));
    }
}

static void test_latch_at_step_boundary(void)
{
    /* A step ending exactly at t_j latches the command held over it, T_j(t_j^-), not the one the
     * master sets for the next step. */
    rov_plant_params par;
    rov_plant m;
    double T[ROV_PLANT_NT];
    rov_plant_default_params(&par);
    par.fault_thruster = 3;
    par.fault_type = ROV_FAULT_INCIPIENT;
    par.fault_time = 0.5;
    par.fault_value = 0.0;
    par.fault_tau = 2.0;
    rov_plant_init(&m, &par, 0.0);
    m.T_cmd[2] = 1200.0;
    rov_plant_step(&m, 0.25);
    CHECK(!m.fault_latched, "latched too early");
    rov_plant_step(&m, 0.25);
    CHECK(m.fault_latched && m.T_pre == 1200.0, "latch at boundary: %d %g", m.fault_latched,
          m.T_pre);
    m.T_cmd[2] = -3000.0;
    rov_plant_actual_thrust(&m, 0.5, T);
    CHECK(T[2] == 1200.0, "T_3(t_j) = T_3(t_j^-): %g", T[2]);

    /* fault time at (or before) the start: latched with the first step's command */
    par.fault_time = 0.0;
    rov_plant_init(&m, &par, 0.0);
    m.T_cmd[2] = 4000.0;
    rov_plant_step(&m, 0.01);
    CHECK(m.fault_latched && m.T_pre == 3000.0, "latch at t0 (saturated): %g", m.T_pre);
}

/* What a Model Exchange importer does: integrate dz/dt = f(z, T_actual(t)) with its own solver up
 * to the time event t_j, handle the event (rov_plant_update_fault), continue. */
static void me_rk4(rov_plant *m, double t0, double t1, int n)
{
    const double dt = (t1 - t0) / n;
    double k1[ROV_PLANT_NZ], k2[ROV_PLANT_NZ], k3[ROV_PLANT_NZ], k4[ROV_PLANT_NZ];
    double zt[ROV_PLANT_NZ], T[ROV_PLANT_NT];
    int k, i;
    for (k = 0; k < n; ++k) {
        const double t = t0 + k * dt;
        rov_plant_actual_thrust(m, t, T);
        rov_plant_derivatives(&m->par, m->z, T, k1);
        for (i = 0; i < ROV_PLANT_NZ; ++i) zt[i] = m->z[i] + 0.5 * dt * k1[i];
        rov_plant_actual_thrust(m, t + 0.5 * dt, T);
        rov_plant_derivatives(&m->par, zt, T, k2);
        for (i = 0; i < ROV_PLANT_NZ; ++i) zt[i] = m->z[i] + 0.5 * dt * k2[i];
        rov_plant_derivatives(&m->par, zt, T, k3);
        for (i = 0; i < ROV_PLANT_NZ; ++i) zt[i] = m->z[i] + dt * k3[i];
        rov_plant_actual_thrust(m, t + dt, T);
        rov_plant_derivatives(&m->par, zt, T, k4);
        for (i = 0; i < ROV_PLANT_NZ; ++i)
            m->z[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    m->t = t1;
}

static void test_model_exchange_contract(void)
{
    int type;
    for (type = 1; type <= 2; ++type) {
        rov_plant_params par;
        rov_plant cs, me;
        rov_plant_default_params(&par);
        par.h_max = 0.01;
        par.fault_thruster = 1;
        par.fault_type = type;
        par.fault_time = 0.3;
        par.fault_value = -1500.0;
        par.fault_tau = 0.2;
        rov_plant_init(&cs, &par, 0.0);
        cs.T_cmd[0] = 2000; cs.T_cmd[1] = -300; cs.T_cmd[2] = 700; cs.T_cmd[3] = 1200;
        me = cs;
        rov_plant_step(&cs, 0.5);
        me_rk4(&me, 0.0, 0.3, 30);
        rov_plant_update_fault(&me, 0.3);
        CHECK(me.fault_latched && me.T_pre == 2000.0, "ME latch %g", me.T_pre);
        me_rk4(&me, 0.3, 0.5, 20);
        CHECK(max_abs_diff(cs.z, me.z, ROV_PLANT_NZ) < 1e-13, "type %d: ME path vs CS step %g",
              type, max_abs_diff(cs.z, me.z, ROV_PLANT_NZ));
    }
}

static void test_substep_count(void)
{
    /* 0.07 / 0.01 evaluates to 7.000000000000001: the step must still take 7 sub-steps of
     * 0.01 and equal seven steps of 0.01, not 8 sub-steps of 0.00875. */
    rov_plant_params par;
    rov_plant a, b, c;
    int k;
    rov_plant_default_params(&par);
    par.h_max = 0.01;
    par.z0[5] = 3.0; /* fast yaw so that the RK4 grid shows in the result */
    rov_plant_init(&a, &par, 0.0);
    rov_plant_init(&b, &par, 0.0);
    a.T_cmd[0] = a.T_cmd[2] = -3000.0;
    a.T_cmd[1] = a.T_cmd[3] = 3000.0;
    memcpy(b.T_cmd, a.T_cmd, sizeof a.T_cmd);
    c = a;
    c.par.h_max = 0.07 / 8.0;
    rov_plant_step(&a, 0.07);
    for (k = 0; k < 7; ++k)
        rov_plant_step(&b, 0.01);
    rov_plant_step(&c, 0.07);
    CHECK(max_abs_diff(a.z, b.z, ROV_PLANT_NZ) < 1e-14, "7 sub-steps vs 7 steps: %g",
          max_abs_diff(a.z, b.z, ROV_PLANT_NZ));
    CHECK(max_abs_diff(a.z, c.z, ROV_PLANT_NZ) > 1e-11,
          "test cannot tell 7 from 8 sub-steps (%g)", max_abs_diff(a.z, c.z, ROV_PLANT_NZ));
}

static void test_rk4_order(void)
{
    /* Error of one 1 s step against a 1e-4 reference falls 16x when h_max halves.  The run keeps
     * phi in (0, pi/2) and phi_dot > 0: at the kinks of |sin phi|, |cos phi| and phi_dot|phi_dot|
     * eq. (1) is not smooth enough for RK4 to show its order. */
    rov_plant_params par;
    double err[2];
    double z_ref[ROV_PLANT_NZ];
    int i;
    rov_plant_default_params(&par);
    par.z0[2] = 0.2;
    par.z0[3] = 0.5;
    par.z0[4] = 0.3;
    par.z0[5] = 0.8;
    for (i = -1; i < 2; ++i) {
        rov_plant m;
        par.h_max = i < 0 ? 1e-4 : (i == 0 ? 0.1 : 0.05);
        rov_plant_init(&m, &par, 0.0);
        m.T_cmd[0] = 2500; m.T_cmd[1] = 1700; m.T_cmd[2] = 900; m.T_cmd[3] = 3000;
        rov_plant_step(&m, 1.0);
        CHECK(m.z[2] > 0.2 && m.z[2] < M_PI / 2.0 && m.z[5] > 0.0, "left the smooth region");
        if (i < 0)
            memcpy(z_ref, m.z, sizeof z_ref);
        else
            err[i] = max_abs_diff(m.z, z_ref, ROV_PLANT_NZ);
    }
    CHECK(err[0] / err[1] > 12.0 && err[0] / err[1] < 20.0, "RK4 ratio %g (errors %g, %g)",
          err[0] / err[1], err[0], err[1]);
}

static void test_non_finite(void)
{
    rov_plant_params par;
    rov_plant m, before;
    rov_plant_default_params(&par);
    rov_plant_init(&m, &par, 0.0);
    m.T_cmd[0] = NAN;
    before = m;
    CHECK(rov_plant_step(&m, 0.1) == -1, "NaN command accepted");
    CHECK(same_state(&m, &before), "state changed by a failed step");

    /* overflow: quadratic drag at 1e200 m/s */
    rov_plant_init(&m, &par, 0.0);
    m.z[3] = 1e200;
    before = m;
    CHECK(rov_plant_step(&m, 0.1) == -1, "overflow accepted");
    CHECK(same_state(&m, &before), "state changed by an overflowing step");

    /* a failed step across t_j does not latch */
    par.fault_thruster = 1;
    par.fault_type = ROV_FAULT_INCIPIENT;
    par.fault_time = 0.05;
    par.fault_tau = 1.0;
    rov_plant_init(&m, &par, 0.0);
    m.T_cmd[1] = NAN;
    CHECK(rov_plant_step(&m, 0.1) == -1 && !m.fault_latched && m.t == 0.0, "latched on failure");

    rov_plant_init(&m, &par, 0.0);
    before = m;
    CHECK(rov_plant_step(&m, -0.1) == -1, "negative h accepted");
    CHECK(rov_plant_step(&m, NAN) == -1, "NaN h accepted");
    CHECK(rov_plant_step(&m, 0.0) == 0 && same_state(&m, &before), "h = 0 is a no-op");
}

static void test_substep_cap(void)
{
    /* Hardening finding H1: a garbage step is refused before integrating, not run for ever. */
    rov_plant_params par;
    rov_plant m, before;
    char msg[200];
    rov_plant_default_params(&par);
    rov_plant_init(&m, &par, 0.0);
    before = m;
    CHECK_CLOSE(rov_plant_substeps(&m, 1e300) / 1e303, 1.0, 2e-9, "sub-steps of 1e300 s at 1e-3 s (in 1e303; ROV_NSUB_SLACK)");
    CHECK(rov_plant_check_step(&m, 1e300, msg, sizeof msg) == -1, "1e300 s step accepted");
    CHECK(strcmp(msg, "step h = 1e+300 s needs 1e+303 RK4 sub-steps of h_max = 0.001 s (limit 1e+07); "
                      "refused") == 0,
          "message: %s", msg);
    CHECK(rov_plant_step(&m, 1e300) == -2 && same_state(&m, &before), "rov_plant_step(1e300) not refused");
    /* stopTime - startTime as some tools pass it when no stop time is set */
    CHECK(rov_plant_step(&m, DBL_MAX) == -2 && same_state(&m, &before), "DBL_MAX step not refused");
    /* the cap itself: exactly 1e7 sub-steps are accepted, one more is not */
    CHECK(rov_plant_check_step(&m, 1e4, msg, sizeof msg) == 0, "1e7 sub-steps refused: %s", msg);
    CHECK(rov_plant_check_step(&m, 1e4 + 1e-3, msg, sizeof msg) == -1, "1e7 + 1 sub-steps accepted");
    /* the two segments of a step split by the fault time count together */
    par.fault_thruster = 1;
    par.fault_type = ROV_FAULT_ABRUPT;
    par.fault_time = 0.0105;
    rov_plant_init(&m, &par, 0.0);
    CHECK(rov_plant_substeps(&m, 0.02) == 11.0 + 10.0, "split step: %g sub-steps", rov_plant_substeps(&m, 0.02));
    /* h is not rov_plant_check_step's business when it is not a step at all */
    CHECK(rov_plant_check_step(&m, 0.0, msg, sizeof msg) == 0 && msg[0] == '\0', "h = 0");
    CHECK(rov_plant_check_step(&m, NAN, NULL, 0) == 0, "NaN h (refused by rov_plant_step itself)");
}

static void test_h_max_lower_bound(void)
{
    rov_plant_params par;
    char msg[200];
    rov_plant_default_params(&par);
    par.h_max = 4.9e-324;
    expect_rejected(&par, "h_max = 4.94065645841247e-324 s must be >= 1e-09 s");
    par.h_max = 0.99e-9;
    expect_rejected(&par, "h_max");
    par.h_max = ROV_PLANT_H_MAX_MIN;
    CHECK(rov_plant_check_params(&par, msg, sizeof msg) == 0, "h_max = 1e-9 rejected: %s", msg);
}

static void test_init(void)
{
    rov_plant_params par;
    rov_plant m;
    int i;
    rov_plant_default_params(&par);
    for (i = 0; i < ROV_PLANT_NZ; ++i)
        par.z0[i] = 0.1 * (i + 1);
    rov_plant_init(&m, &par, 12.5);
    CHECK(m.t == 12.5, "t0");
    for (i = 0; i < ROV_PLANT_NZ; ++i)
        CHECK(m.z[i] == par.z0[i], "z0[%d]", i);
    for (i = 0; i < ROV_PLANT_NT; ++i)
        CHECK(m.T_cmd[i] == 0.0, "T_cmd[%d]", i);
    CHECK(!m.fault_latched, "fresh latch");
}

/* ---- sensor ----------------------------------------------------------------------------------- */

#define NDRAW 100000 /* per series; every tolerance below is 5 standard errors of this sample size */

static int cmp_double(const void *a, const void *b)
{
    const double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* Sample correlation of a and b (n values each). */
static double correlation(const double *a, const double *b, int n)
{
    double ma = 0, mb = 0, sab = 0, saa = 0, sbb = 0;
    int i;
    for (i = 0; i < n; ++i) {
        ma += a[i];
        mb += b[i];
    }
    ma /= n;
    mb /= n;
    for (i = 0; i < n; ++i) {
        sab += (a[i] - ma) * (b[i] - mb);
        saa += (a[i] - ma) * (a[i] - ma);
        sbb += (b[i] - mb) * (b[i] - mb);
    }
    return sab / sqrt(saa * sbb);
}

/* One series n(seed, k0 .. k0 + NDRAW - 1, c): moments and the Kolmogorov-Smirnov distance to the
 * standard normal.  Standard errors for N draws of a normal: mean 1/sqrt(N), std 1/sqrt(2N),
 * skewness sqrt(6/N), excess kurtosis sqrt(24/N), P(|n| > 3) sqrt(p(1-p)/N); the KS bound
 * sqrt(ln(2/alpha)/2)/sqrt(N) is for alpha = 1e-6. */
static void check_normal_series(uint32_t seed, uint64_t k0, unsigned c, double *buf)
{
    const double N = NDRAW, se = 1.0 / sqrt(N);
    const double p3 = erfc(3.0 / sqrt(2.0));
    double mean = 0, m2 = 0, m3 = 0, m4 = 0, tail = 0, d_ks = 0, sd;
    int i;
    for (i = 0; i < NDRAW; ++i) {
        buf[i] = rov_sensor_normal(seed, k0 + (uint64_t)i, c);
        mean += buf[i];
        tail += fabs(buf[i]) > 3.0;
    }
    mean /= N;
    for (i = 0; i < NDRAW; ++i) {
        const double d = buf[i] - mean;
        m2 += d * d;
        m3 += d * d * d;
        m4 += d * d * d * d;
    }
    m2 /= N, m3 /= N, m4 /= N;
    sd = sqrt(m2);
    CHECK(fabs(mean) < 5 * se, "seed %u c %u: mean %g", seed, c, mean);
    CHECK(fabs(sd - 1.0) < 5 * se / sqrt(2.0), "seed %u c %u: std %.6f", seed, c, sd);
    CHECK(fabs(m3 / (m2 * sd)) < 5 * sqrt(6.0 / N), "seed %u c %u: skewness %g", seed, c, m3 / (m2 * sd));
    CHECK(fabs(m4 / (m2 * m2) - 3.0) < 5 * sqrt(24.0 / N), "seed %u c %u: excess kurtosis %g", seed, c,
          m4 / (m2 * m2) - 3.0);
    CHECK(fabs(tail / N - p3) < 5 * sqrt(p3 * (1 - p3) / N), "seed %u c %u: P(|n| > 3) = %g, not %g", seed,
          c, tail / N, p3);
    /* normality: the whole distribution, not just four moments */
    qsort(buf, NDRAW, sizeof buf[0], cmp_double);
    for (i = 0; i < NDRAW; ++i) {
        const double F = 0.5 * erfc(-buf[i] / sqrt(2.0));
        d_ks = fmax(d_ks, fmax((i + 1) / N - F, F - i / N));
    }
    CHECK(d_ks < sqrt(log(2.0 / 1e-6) / 2.0) * se, "seed %u c %u: KS distance %g", seed, c, d_ks);
}

/* The generator as rov_plant.h documents it, written again here: for channels 0..3 it is the
 * formula of the three-channel sensor (counter 8k + 2c + j + 1), which the six-channel one must
 * reproduce bit for bit; channels 4..7 add 2^63 to the counter. */
static uint64_t ref_mix64(uint64_t x)
{
    x = (x ^ (x >> 30)) * UINT64_C(0xbf58476d1ce4e5b9);
    x = (x ^ (x >> 27)) * UINT64_C(0x94d049bb133111eb);
    return x ^ (x >> 31);
}

static double ref_normal(uint64_t seed, uint64_t k, unsigned c)
{
    const uint64_t G = UINT64_C(0x9e3779b97f4a7c15);
    const uint64_t key = ref_mix64((seed + 1u) * G);
    const uint64_t base = 8u * k + 2u * (uint64_t)(c % 4u) + (c >= 4u ? UINT64_C(1) << 63 : 0u);
    const uint64_t w0 = ref_mix64(key + ref_mix64((base + 1u) * G));
    const uint64_t w1 = ref_mix64(key + ref_mix64((base + 2u) * G));
    const double u1 = ((double)(w0 >> 11) + 1.0) / 9007199254740992.0;
    const double u2 = (double)(w1 >> 11) / 9007199254740992.0;
    return sqrt(-2.0 * log(u1)) * cos(2.0 * 3.14159265358979323846 * u2);
}

static void test_sensor_generator(void)
{
    /* several seeds, the six channels, indices from 0 and from far out: not tuned to one seed */
    static const uint32_t seeds[] = {0u, 1u, 2u, 12345u, 2147483647u};
    double *a = malloc(NDRAW * sizeof *a), *b = malloc(NDRAW * sizeof *b);
    const double tol = 5.0 / sqrt((double)NDRAW);
    size_t s;
    unsigned c;
    int i, differ = 0;
    if (a == NULL || b == NULL) {
        CHECK(0, "out of memory");
        free(a);
        free(b);
        return;
    }
    for (s = 0; s < sizeof seeds / sizeof seeds[0]; ++s)
        for (c = 0; c < ROV_SENSOR_NCH; ++c)
            check_normal_series(seeds[s], s == 4 ? UINT64_C(1) << 52 : 0u, c, a);

    /* independence: neighbouring indices, the channels of one sample, neighbouring seeds; the
     * squares too, since a shared Box-Muller radius leaves the values uncorrelated */
    {
        static const struct {
            uint32_t seed_b;
            uint64_t dk;
            unsigned c_b;
        } pairs[] = {{1u, 1u, 0}, {1u, 0u, 1}, {1u, 0u, 2}, {2u, 0u, 0}, {0u, 0u, 0}, {2u, 1u, 1},
                     /* a velocity channel against x of the same and of the neighbouring samples
                      * (8k + 2c would make n(k - 1, 4) = n(k, 0)) */
                     {1u, 0u, 3}, {1u, 0u, 4}, {1u, 0u, 5}, {1u, 1u, 4}, {1u, 1u, 5}};
        size_t p;
        for (p = 0; p < sizeof pairs / sizeof pairs[0]; ++p) {
            for (i = 0; i < NDRAW; ++i) {
                a[i] = rov_sensor_normal(1u, (uint64_t)i, 0);
                b[i] = rov_sensor_normal(pairs[p].seed_b, (uint64_t)i + pairs[p].dk, pairs[p].c_b);
            }
            CHECK(fabs(correlation(a, b, NDRAW)) < tol, "n(1, k, 0) vs n(%u, k + %u, %u): correlation %g",
                  pairs[p].seed_b, (unsigned)pairs[p].dk, pairs[p].c_b, correlation(a, b, NDRAW));
            for (i = 0; i < NDRAW; ++i) {
                a[i] *= a[i];
                b[i] *= b[i];
            }
            /* the squares' correlation has the standard error 1/sqrt(N) as well (independent case) */
            CHECK(fabs(correlation(a, b, NDRAW)) < tol, "n^2(1, k, 0) vs n^2(%u, k + %u, %u): correlation %g",
                  pairs[p].seed_b, (unsigned)pairs[p].dk, pairs[p].c_b, correlation(a, b, NDRAW));
        }
    }

    /* a pure function: same arguments, same bits, in any order; other arguments, other numbers */
    for (i = 999; i >= 0; --i) {
        const double v = rov_sensor_normal(3u, (uint64_t)i, 1);
        CHECK(v == rov_sensor_normal(3u, (uint64_t)i, 1), "n(3, %d, 1) not reproducible", i);
        differ += v != rov_sensor_normal(4u, (uint64_t)i, 1) && v != rov_sensor_normal(3u, (uint64_t)i, 2)
                  && v != rov_sensor_normal(3u, (uint64_t)i + 1u, 1);
        CHECK(isfinite(v) && fabs(v) <= 8.58, "n(3, %d, 1) = %g", i, v);
    }
    CHECK(differ == 1000, "%d of 1000 values coincide with another seed, channel or index", 1000 - differ);

    /* the documented formula; channels 0..2 as before the velocity channels, and no velocity
     * channel repeats a position channel of any nearby sample */
    differ = 0;
    for (i = 0; i < 2000; ++i) {
        const uint64_t k = i < 1000 ? (uint64_t)i : (UINT64_C(1) << 53) - 1000u + (uint64_t)i;
        const uint64_t seed = (uint64_t)(i % 7) * UINT64_C(2147483647) / 6u;
        int d;
        for (c = 0; c < ROV_SENSOR_NCH; ++c)
            CHECK(rov_sensor_normal(seed, k, c) == ref_normal(seed, k, c), "n(%llu, %llu, %u) is not the documented one",
                  (unsigned long long)seed, (unsigned long long)k, c);
        for (c = 3; c < ROV_SENSOR_NCH; ++c)
            for (d = -2; d <= 2; ++d) {
                unsigned c0;
                if ((d < 0 && k < (uint64_t)-d))
                    continue;
                for (c0 = 0; c0 < 3; ++c0)
                    differ += rov_sensor_normal(seed, k, c) == rov_sensor_normal(seed, k + (uint64_t)(int64_t)d, c0);
            }
    }
    CHECK(differ == 0, "%d velocity values equal a position value of a sample within 2", differ);
    free(a);
    free(b);
}

static void test_sensor_index(void)
{
    int on;
    /* 0.1 and the product 10 * 0.01 as importers compute it are both sample 10 */
    CHECK(rov_sensor_index(0.1, 0.0, 0.01, &on) == 10.0 && on, "t = 0.1");
    CHECK(rov_sensor_index(0.09999999999999999, 0.0, 0.01, &on) == 10.0 && on, "t = 0.1 - 1 ulp");
    CHECK(rov_sensor_index(0.1 + 2e-17, 0.0, 0.01, &on) == 10.0 && on, "t = 0.1 + 1 ulp");
    /* 1e-10 relative: within the FMI layer's tolerance for a communication point, so the same t */
    CHECK(rov_sensor_index(0.09999999999, 0.0, 0.01, &on) == 10.0 && on, "t = 0.09999999999");
    CHECK(rov_sensor_index(0.09999999, 0.0, 0.01, &on) == 9.0 && !on, "t = 0.09999999 (1e-7) is not");
    CHECK(rov_sensor_index(0.0999, 0.0, 0.01, &on) == 9.0 && !on, "t = 0.0999 is in sample 9");
    CHECK(rov_sensor_index(0.1049, 0.0, 0.01, &on) == 10.0 && !on, "t = 0.1049");
    {
        /* the sum of 0.01 ten thousand times is 100.00000000001425 */
        double t = 0.0;
        int i;
        for (i = 0; i < 10000; ++i)
            t += 0.01;
        CHECK(t != 100.0 && rov_sensor_index(t, 0.0, 0.01, &on) == 10000.0 && on, "summed t = %.17g", t);
        t = 0.0;
        for (i = 0; i < 1000; ++i)
            t += 0.003;
        CHECK(rov_sensor_index(t, 0.0, 0.01, &on) == 300.0 && on, "1000 * 0.003 = %.17g", t);
    }
    /* samples count from the start time */
    CHECK(rov_sensor_index(12.5, 12.5, 0.01, &on) == 0.0 && on, "t = t_start");
    CHECK(rov_sensor_index(12.53, 12.5, 0.01, &on) == 3.0 && on, "t_start + 3 periods");
    CHECK(rov_sensor_index(12.4, 12.5, 0.01, &on) == -1.0, "before the start");
    CHECK(rov_sensor_time(12.5, 0.01, 3.0) == 12.5 + 3.0 * 0.01, "t_k");
    /* a tiny period at a large time: the slack stays below 1e-3 of a period */
    CHECK(rov_sensor_index(1.0 + 0.5e-9, 0.0, 1e-9, &on) == floor((1.0 + 0.5e-9) / 1e-9 + 1e-3) && !on,
          "slack cap");
}

/* An open-loop plant with motion on every channel. */
static void moving_plant(rov_plant_params *par)
{
    rov_plant_default_params(par);
    par->z0[3] = 0.2;
    par->z0[4] = -0.1;
    par->z0[5] = 0.3;
}

static void set_thrust(rov_plant *m)
{
    m->T_cmd[0] = 500.0; m->T_cmd[1] = -300.0; m->T_cmd[2] = 800.0; m->T_cmd[3] = 200.0;
}

static void test_sensor_off(void)
{
    rov_plant_params par, biased;
    rov_plant a, b;
    double meas[ROV_SENSOR_NCH];
    int k, c;
    moving_plant(&par);
    par.z0[2] = -0.0;
    biased = par;
    biased.sensor.bias[0] = 0.5;
    biased.sensor.bias[2] = -0.01;
    biased.sensor.period = 0.0; /* unused while every sigma is 0 */
    CHECK(rov_plant_check_params(&biased, NULL, 0) == 0, "period 0 with the sensor off");
    rov_plant_init(&a, &par, 0.0);
    rov_plant_init(&b, &biased, 0.0);
    rov_plant_measured(&a, meas);
    CHECK(meas[2] == 0.0 && signbit(meas[2]), "bias 0 hands out z itself (-0.0 stays -0.0)");
    set_thrust(&a);
    set_thrust(&b);
    for (k = 0; k < 37; ++k) {
        rov_plant_step(&a, 0.0037);
        rov_plant_step(&b, 0.0037);
        rov_plant_measured(&a, meas);
        for (c = 0; c < ROV_SENSOR_NCH; ++c)
            CHECK(meas[c] == a.z[c], "off: measured %d = true", c);
        rov_plant_measured(&b, meas);
        for (c = 0; c < ROV_SENSOR_NCH; ++c)
            CHECK(meas[c] == b.z[c] + biased.sensor.bias[c], "off: measured %d = true + bias, continuously", c);
    }
    CHECK(memcmp(a.z, b.z, sizeof a.z) == 0, "the bias does not touch the dynamics");
}

static void test_sensor_sampling(void)
{
    rov_plant_params par, off;
    rov_plant on, ref, ref2;
    double meas[ROV_SENSOR_NCH];
    int k, c;
    moving_plant(&off);
    par = off;
    par.sensor.sigma[0] = 0.02;
    par.sensor.sigma[1] = 0.05;
    par.sensor.sigma[2] = 0.002;
    par.sensor.bias[1] = 0.3;
    par.sensor.sigma[3] = 0.01;
    par.sensor.sigma[4] = 0.003;
    par.sensor.sigma[5] = 0.001;
    par.sensor.bias[3] = -0.02;
    par.sensor.bias[5] = 0.004;
    par.sensor.seed = 42;
    CHECK(rov_plant_check_params(&par, NULL, 0) == 0, "sensor parameters");

    /* sample 0 at the start time */
    rov_plant_init(&on, &par, 2.0);
    rov_plant_measured(&on, meas);
    for (c = 0; c < ROV_SENSOR_NCH; ++c)
        CHECK(meas[c] == par.z0[c] + (par.sensor.bias[c] + par.sensor.sigma[c] * rov_sensor_normal(42u, 0u, (unsigned)c)),
              "sample 0 channel %d", c);

    /* a 25 ms step holds sample 2 (t = 2.02), the exact z there: a plant stepped to 2.02 */
    rov_plant_init(&ref, &off, 2.0);
    set_thrust(&on);
    set_thrust(&ref);
    rov_plant_step(&on, 0.025);
    rov_plant_step(&ref, 0.01);
    rov_plant_step(&ref, 0.01);
    CHECK(on.sensor_k == 2.0, "held sample %g after 25 ms", on.sensor_k);
    rov_plant_measured(&on, meas);
    for (c = 0; c < ROV_SENSOR_NCH; ++c)
        CHECK_CLOSE(meas[c] - ref.z[c], par.sensor.bias[c] + par.sensor.sigma[c] * rov_sensor_normal(42u, 2u, (unsigned)c),
                    1e-15, "sample 2 = z(t_2) + bias + sigma n(42, 2, c)");
    /* the split at the sample instants leaves the trajectory that of 10 ms steps */
    rov_plant_step(&ref, 0.005);
    CHECK(max_abs_diff(on.z, ref.z, ROV_PLANT_NZ) < 1e-15, "split step vs 10 ms steps: %g",
          max_abs_diff(on.z, ref.z, ROV_PLANT_NZ));
    /* the next 5 ms step ends on t_3: sampled at the end */
    rov_plant_step(&on, 0.005);
    rov_plant_step(&ref, 0.005);
    rov_plant_measured(&on, meas);
    CHECK(on.sensor_k == 3.0, "sample at the end of a step: %g", on.sensor_k);
    CHECK_CLOSE(meas[0] - ref.z[0], par.sensor.sigma[0] * rov_sensor_normal(42u, 3u, 0), 1e-15, "sample 3");
    /* the velocity channels measure z4..z6 of the same instant (ref.z[3] is x_dot(t_3)) */
    for (c = 3; c < ROV_SENSOR_NCH; ++c)
        CHECK(fabs((meas[c] - ref.z[c]) - (par.sensor.bias[c] + par.sensor.sigma[c] * ref_normal(42u, 3u, (unsigned)c)))
                  <= 1e-15, "sample 3 channel %d: %.17g", c, meas[c] - ref.z[c]);

    /* steps of 1, 2, 5, 10 ms: the same held values at the same sample instants, bit for bit */
    {
        static const double hs[] = {0.001, 0.002, 0.005, 0.01};
        double first[ROV_SENSOR_NCH * 10];
        size_t i;
        for (i = 0; i < sizeof hs / sizeof hs[0]; ++i) {
            const int per = (int)(0.01 / hs[i] + 0.5);
            rov_plant_init(&ref2, &par, 0.0);
            set_thrust(&ref2);
            for (k = 0; k < 10 * per; ++k) {
                rov_plant_step(&ref2, hs[i]);
                if ((k + 1) % per == 0) {
                    rov_plant_measured(&ref2, meas);
                    for (c = 0; c < ROV_SENSOR_NCH; ++c) {
                        const int j = ((k + 1) / per - 1) * ROV_SENSOR_NCH + c;
                        if (i == 0)
                            first[j] = meas[c];
                        else
                            CHECK(meas[c] == first[j], "h = %g, sample %d channel %d: %.17g vs %.17g", hs[i],
                                  (k + 1) / per, c, meas[c], first[j]);
                    }
                }
            }
        }
    }
}

/* Channels are independent: the velocity sigmas change no position value and the reverse (the
 * sample instants, hence the trajectory, are the same while any sigma is on). */
static void test_sensor_channels_independent(void)
{
    rov_plant_params pos, both, vel;
    rov_plant a, b, v;
    double ma[ROV_SENSOR_NCH], mb[ROV_SENSOR_NCH], mv[ROV_SENSOR_NCH];
    int k, c, moved = 0;
    moving_plant(&pos);
    pos.sensor.sigma[0] = 0.02;
    pos.sensor.sigma[1] = 0.02;
    pos.sensor.sigma[2] = 0.002;
    pos.sensor.seed = 9;
    both = pos;
    both.sensor.sigma[3] = 0.01;
    both.sensor.sigma[4] = 0.01;
    both.sensor.sigma[5] = 0.003;
    both.sensor.bias[4] = 0.05;
    vel = both;
    vel.sensor.sigma[0] = vel.sensor.sigma[1] = vel.sensor.sigma[2] = 0.0;
    rov_plant_init(&a, &pos, 0.0);
    rov_plant_init(&b, &both, 0.0);
    rov_plant_init(&v, &vel, 0.0);
    set_thrust(&a);
    set_thrust(&b);
    set_thrust(&v);
    for (k = 0; k < 50; ++k) {
        rov_plant_step(&a, 0.005);
        rov_plant_step(&b, 0.005);
        rov_plant_step(&v, 0.005);
        rov_plant_measured(&a, ma);
        rov_plant_measured(&b, mb);
        rov_plant_measured(&v, mv);
        for (c = 0; c < 3; ++c) {
            CHECK(ma[c] == mb[c], "step %d: position channel %d changed by the velocity sigmas", k, c);
            /* position sigma 0 with the sensor on: the held z(t_k), noise-free (odd steps end on t_k) */
            if (k % 2 == 1)
                CHECK(mv[c] == v.z[c], "step %d: noise-free position channel %d = z(t_k)", k, c);
        }
        for (c = 3; c < ROV_SENSOR_NCH; ++c) {
            CHECK(mb[c] == mv[c], "step %d: velocity channel %d changed by the position sigmas", k, c);
            /* the position-only sensor holds the true velocity of the sample instant */
            CHECK(fabs((mb[c] - ma[c]) - (both.sensor.bias[c]
                                          + both.sensor.sigma[c] * ref_normal(9u, (uint64_t)b.sensor_k, (unsigned)c)))
                      <= 1e-15, "step %d channel %d: noise of sample %g", k, c, b.sensor_k);
        }
        moved += ma[3] != mb[3];
    }
    CHECK(memcmp(a.z, b.z, sizeof a.z) == 0 && memcmp(a.z, v.z, sizeof a.z) == 0, "the sensor does not touch the dynamics");
    CHECK(moved == 50, "velocity noise on %d of 50 steps", moved);
}

static void test_sensor_checks(void)
{
    rov_plant_params base, par;
    char msg[300];
    rov_plant_default_params(&base);
    base.sensor.sigma[0] = 0.02;
    par = base; par.sensor.sigma[1] = -0.01;  expect_rejected(&par, "sensor_sigma_y = -0.01 must be >= 0");
    par = base; par.sensor.sigma[2] = NAN;    expect_rejected(&par, "sensor_sigma_phi = nan must be finite");
    par = base; par.sensor.sigma[0] = INFINITY; expect_rejected(&par, "sensor_sigma_x = inf must be finite");
    par = base; par.sensor.bias[0] = -INFINITY; expect_rejected(&par, "sensor_bias_x = -inf must be finite");
    par = base; par.sensor.sigma[3] = -1e-3;  expect_rejected(&par, "sensor_sigma_xdot = -0.001 must be >= 0");
    par = base; par.sensor.sigma[4] = -0.5;   expect_rejected(&par, "sensor_sigma_ydot = -0.5 must be >= 0");
    par = base; par.sensor.sigma[5] = NAN;    expect_rejected(&par, "sensor_sigma_phidot = nan must be finite");
    par = base; par.sensor.sigma[4] = INFINITY; expect_rejected(&par, "sensor_sigma_ydot = inf must be finite");
    par = base; par.sensor.bias[3] = NAN;     expect_rejected(&par, "sensor_bias_xdot = nan must be finite");
    par = base; par.sensor.bias[4] = INFINITY; expect_rejected(&par, "sensor_bias_ydot = inf must be finite");
    par = base; par.sensor.bias[5] = -INFINITY; expect_rejected(&par, "sensor_bias_phidot = -inf must be finite");
    /* a velocity sigma alone turns the sensor on (and makes the period matter) */
    par = base; par.sensor.sigma[0] = 0.0; par.sensor.sigma[5] = 1e-3; par.sensor.period = 0.0;
    expect_rejected(&par, "sensor_period = 0 s must be >= 1e-09 s while a sensor_sigma is > 0");
    CHECK(rov_sensor_on(&par.sensor), "sigma_phidot alone turns the sensor on");
    par = base; par.sensor.seed = -1;         expect_rejected(&par, "sensor_seed = -1 must be >= 0");
    par = base; par.sensor.period = 0.0;      expect_rejected(&par, "sensor_period = 0 s must be >= 1e-09 s");
    par = base; par.sensor.period = -0.01;    expect_rejected(&par, "sensor_period = -0.01 s");
    par = base; par.sensor.period = 1e-10;    expect_rejected(&par, "sensor_period = 1e-10 s");
    par = base; par.sensor.period = NAN;      expect_rejected(&par, "sensor_period = nan must be finite");
    par = base; par.sensor.period = ROV_SENSOR_PERIOD_MIN;
    CHECK(rov_plant_check_params(&par, msg, sizeof msg) == 0, "period 1e-9 rejected: %s", msg);
    /* the sensor off: the period is not used, but must still be a number */
    par = base; par.sensor.sigma[0] = 0.0; par.sensor.period = -1.0;
    CHECK(rov_plant_check_params(&par, msg, sizeof msg) == 0, "unused period checked: %s", msg);
}

static void test_sensor_substeps(void)
{
    rov_plant_params par;
    rov_plant m, before;
    char msg[300];
    rov_plant_default_params(&par);
    par.sensor.sigma[2] = 1e-3;
    rov_plant_init(&m, &par, 0.0);
    /* 25 ms at 10 ms samples: segments of 10, 10 and 5 sub-steps */
    CHECK(rov_plant_substeps(&m, 0.025) == 25.0, "25 ms: %g", rov_plant_substeps(&m, 0.025));
    /* 10 ms at 3 ms samples: 3 + 3 + 3 + 1 */
    m.par.sensor.period = 0.003;
    CHECK(rov_plant_substeps(&m, 0.01) == 10.0, "3 ms samples: %g", rov_plant_substeps(&m, 0.01));
    /* the smallest period: a 10 ms step is 1e7 one-sample segments, the limit; 11 ms is over */
    m.par.sensor.period = ROV_SENSOR_PERIOD_MIN;
    CHECK(rov_plant_check_step(&m, 0.01, msg, sizeof msg) == 0, "1e7 segments refused: %s", msg);
    CHECK(rov_plant_check_step(&m, 0.011, msg, sizeof msg) == -1 && strstr(msg, "sub-steps") != NULL,
          "1.1e7 segments accepted: %s", msg);
    /* a garbage step is refused at once (no loop over 1e309 samples) */
    before = m;
    CHECK(rov_plant_check_step(&m, 1e300, msg, sizeof msg) == -1, "1e300 s accepted");
    CHECK(rov_plant_step(&m, 1e300) == -2 && same_state(&m, &before), "1e300 s step not refused");
    /* beyond 2^53 samples the index is no longer exact: refused by name */
    m.par.sensor.period = 1e-6;
    CHECK(rov_plant_check_step(&m, 1e10, msg, sizeof msg) == -1 && strstr(msg, "sample counter") != NULL,
          "index 1e16: %s", msg);
    /* the fault time and the sample instants split together */
    par.fault_thruster = 1;
    par.fault_type = ROV_FAULT_ABRUPT;
    par.fault_time = 0.0155;
    rov_plant_init(&m, &par, 0.0);
    CHECK(rov_plant_substeps(&m, 0.025) == 10.0 + 6.0 + 5.0 + 5.0, "fault + samples: %g",
          rov_plant_substeps(&m, 0.025));
}

static void test_sensor_model_exchange(void)
{
    rov_plant_params par;
    rov_plant m;
    double t_next = -1.0, meas[ROV_SENSOR_NCH];
    rov_plant_default_params(&par);
    par.sensor.sigma[0] = 0.02;
    rov_plant_init(&m, &par, 0.0);
    CHECK(rov_plant_sensor_event(&m, 0.0, &t_next) == 1 && t_next == 0.01 && m.sensor_k == 0.0,
          "initial event: next %g", t_next);
    m.z[0] = 1.25; /* the solver's state at the event */
    CHECK(rov_plant_sensor_event(&m, 0.01, &t_next) == 1 && m.sensor_k == 1.0 && t_next == 0.02,
          "event at t_1: k %g, next %g", m.sensor_k, t_next);
    rov_plant_measured(&m, meas);
    CHECK(meas[0] == 1.25 + 0.02 * rov_sensor_normal(1u, 1u, 0), "ME sample 1");
    /* an event iteration repeated at the same time takes no new sample */
    m.z[0] = 9.0;
    CHECK(rov_plant_sensor_event(&m, 0.01, &t_next) == 1 && m.sensor_k == 1.0 && t_next == 0.02, "repeat");
    rov_plant_measured(&m, meas);
    CHECK(meas[0] == 1.25 + 0.02 * rov_sensor_normal(1u, 1u, 0), "held through the repeat");
    /* a solver landing one ulp short of t_2 is at t_2 (the CS rule) */
    CHECK(rov_plant_sensor_event(&m, 0.019999999999999997, &t_next) == 1 && m.sensor_k == 2.0
              && fabs(t_next - 0.03) < 1e-15,
          "one ulp short: k %g next %.17g", m.sensor_k, t_next);
    m.par.sensor.sigma[0] = 0.0;
    CHECK(rov_plant_sensor_event(&m, 0.03, &t_next) == 0, "no events with the sensor off");
}

/* eq. (1)-(2) as written, with libm's cos(phi), sin(phi), sin((phi - phi_c) / 2) and |Vc|, phi_c
 * formed here, in the order the plant evaluates them: the plant, with its constants hoisted and
 * its current cached, must give these doubles bit for bit.  *scale is the sum of the magnitudes
 * of each equation's terms (for the RK4 comparison below). */
static void reference_derivatives(const rov_plant_params *par, const double z[ROV_PLANT_NZ],
                                  const double T[ROV_PLANT_NT], double dz[ROV_PLANT_NZ],
                                  double scale[ROV_PLANT_NZ])
{
    const double ca = cos(M_PI / 4.0), sa = sin(M_PI / 4.0);
    const double cphi = cos(z[2]), sphi = sin(z[2]);
    const double S = T[0] + T[1] + T[2] + T[3], B = -T[0] - T[1] + T[2] + T[3];
    const double C = -T[0] + T[1] - T[2] + T[3];
    const double Vc = hypot(par->Vcx, par->Vcy), phi_c = atan2(par->Vcy, par->Vcx);
    const double Vx = z[3] - par->Vcx, Vy = z[4] - par->Vcy, V = sqrt(Vx * Vx + Vy * Vy);
    const double ac = fabs(cphi), as = fabs(sphi);
    const double dx = (par->p2 * ac + par->p3 * as) * Vx * V, dy = (par->p2 * as + par->p3 * ac) * Vy * V;
    const double m8 = par->p8 * Vc * Vc * sin(0.5 * (z[2] - phi_c));
    const double f5x = par->p5 * par->Vcx * Vc, f5y = par->p5 * par->Vcy * Vc;
    int i;
    for (i = 0; i < 3; ++i) {
        dz[i] = z[i + 3];
        scale[i] = fabs(z[i + 3]);
    }
    dz[3] = (cphi * S * ca - sphi * B * sa - dx - par->p4 * z[0] + f5x) / par->p1;
    dz[4] = (sphi * S * ca + cphi * B * sa - dy - par->p4 * z[1] + f5y) / par->p1;
    dz[5] = (C * par->d_a - par->p7 * z[5] * fabs(z[5]) - m8 - par->p9) / par->p6;
    scale[3] = (fabs(S) + fabs(B) + fabs(dx) + fabs(par->p4 * z[0]) + fabs(par->p5 * par->Vcx * Vc)) / par->p1;
    scale[4] = (fabs(S) + fabs(B) + fabs(dy) + fabs(par->p4 * z[1]) + fabs(par->p5 * par->Vcy * Vc)) / par->p1;
    scale[5] = (fabs(C * par->d_a) + fabs(par->p7 * z[5] * z[5]) + par->p8 * Vc * Vc + par->p9) / par->p6;
}

/* The plant hoists its constants (|Vc| and phi_c cached per current, the current's force and
 * moment factors, the thrust sums): still the formula's doubles bit for bit, for phi around the
 * circle and large, for currents from every direction (also -0.0, whose phi_c is pi), and the
 * same with the model's cache as without. */
static void test_hoisted_constants_keep_the_formula(void)
{
    static const double phis[] = {0.0, -0.0, 1e-300, 0.03125, 0.03125 - 1e-17, 0.0625, -0.0625 + 1e-16,
                                  0.5235987755982988, 1.5707963267948966, -1.5707963267948966, 3.141592653589793,
                                  -2.9, 6.2831853071795862, 40.03124, -123.456, 1e5 + 0.3, 1e9 - 0.7, 3e9, -7e12};
    static const double currents[][2] = {{0.1, 0.1}, {0.0, 0.0}, {-0.0, 0.0}, {-0.3, 0.0}, {-0.3, -0.0},
                                         {0.0, -0.25}, {0.2, -0.05}};
    const double T[ROV_PLANT_NT] = {1200.0, -800.0, 2500.0, -3000.0};
    size_t i, j;
    int k, bad = 0;
    double worst = 0.0;
    for (j = 0; j < sizeof currents / sizeof currents[0]; ++j) {
        rov_plant_params par;
        rov_plant m;
        rov_plant_default_params(&par);
        par.Vcx = currents[j][0];
        par.Vcy = currents[j][1];
        rov_plant_init(&m, &par, 0.0);
        for (i = 0; i < sizeof phis / sizeof phis[0]; ++i) {
            const double z[ROV_PLANT_NZ] = {0.7, -1.3, phis[i], 0.4, -0.2, 0.9};
            double dz[ROV_PLANT_NZ], dm[ROV_PLANT_NZ], ref[ROV_PLANT_NZ], scale[ROV_PLANT_NZ];
            rov_plant_derivatives(&par, z, T, dz);
            rov_plant_model_derivatives(&m, z, T, dm);
            reference_derivatives(&par, z, T, ref, scale);
            for (k = 0; k < ROV_PLANT_NZ; ++k) {
                const double e = fabs(dz[k] - ref[k]) / scale[k];
                if (e > worst)
                    worst = e;
                if (memcmp(&dz[k], &ref[k], sizeof dz[k]) != 0 || memcmp(&dz[k], &dm[k], sizeof dz[k]) != 0) {
                    ++bad;
                    printf("  phi %.17g, Vc (%g, %g), dz[%d] = %.17g, model %.17g, reference %.17g\n", phis[i],
                           currents[j][0], currents[j][1], k, dz[k], dm[k], ref[k]);
                }
            }
        }
    }
    CHECK(bad == 0, "%d derivatives not bit for bit the formula's (or cached and uncached current differ); "
                    "worst %.3g of their scale", bad, worst);
}

/* The current's constants are cached in the model block: a change of par.Vcx, par.Vcy (the
 * tunable current, or a caller writing it) is seen by the next step and by the derivatives even
 * before rov_plant_update_current, and check_current refuses a cache that lies about its key. */
static void test_current_cache(void)
{
    rov_plant_params par;
    rov_plant a, b, z;
    const double T[ROV_PLANT_NT] = {500.0, 500.0, -200.0, 100.0};
    double da[ROV_PLANT_NZ], db[ROV_PLANT_NZ];
    int i;
    rov_plant_default_params(&par);
    rov_plant_init(&a, &par, 0.0);
    CHECK(rov_plant_check_current(&a) == 0, "a fresh cache is consistent");
    a.par.Vcx = -0.2; /* no update call: the cache is stale, not used */
    par.Vcx = -0.2;
    rov_plant_init(&b, &par, 0.0);
    for (i = 0; i < ROV_PLANT_NT; ++i)
        a.T_cmd[i] = b.T_cmd[i] = T[i];
    rov_plant_model_derivatives(&a, a.z, T, da);
    rov_plant_model_derivatives(&b, b.z, T, db);
    CHECK(memcmp(da, db, sizeof da) == 0, "a stale cache is not used by the derivatives");
    CHECK(rov_plant_check_current(&a) == 0, "a stale cache is not an inconsistent one");
    CHECK(rov_plant_step(&a, 0.01) == 0 && rov_plant_step(&b, 0.01) == 0 && memcmp(a.z, b.z, sizeof a.z) == 0,
          "the step brings the cache up to date: same state as a plant started with that current");
    CHECK(memcmp(&a.cur, &b.cur, sizeof a.cur) == 0, "updated cache = the cache of that current");
    a.cur.phi_c = -a.cur.phi_c;
    CHECK(rov_plant_check_current(&a) == -1, "a cache that disagrees with its key is refused");
    memset(&z, 0, sizeof z);
    CHECK(rov_plant_check_current(&z) == 0, "a zeroed block's cache is stale (ok = 0), not refused");
}

/* A step against classic RK4 written out here with the formula: 100 sub-steps of a fast turn
 * (phi_dot 6 rad/s over 0.1 s) in both directions, bit for bit. */
static void test_step_matches_reference_rk4(void)
{
    static const double spins[] = {6.0, -6.0, 0.05};
    size_t j;
    for (j = 0; j < sizeof spins / sizeof spins[0]; ++j) {
        rov_plant_params par;
        rov_plant m;
        const double T[ROV_PLANT_NT] = {1500.0, -700.0, 2200.0, -2900.0};
        const double h = 0.1;
        double z[ROV_PLANT_NZ] = {0.3, -0.4, 1.2, 0.5, -0.3, 0.0};
        double k1[ROV_PLANT_NZ], k2[ROV_PLANT_NZ], k3[ROV_PLANT_NZ], k4[ROV_PLANT_NZ], zt[ROV_PLANT_NZ];
        double sc[ROV_PLANT_NZ], worst = 0.0;
        int n, i;
        z[5] = spins[j];
        rov_plant_default_params(&par);
        par.Vcx = -0.15;
        par.Vcy = 0.22;
        for (i = 0; i < ROV_PLANT_NZ; ++i)
            par.z0[i] = z[i];
        rov_plant_init(&m, &par, 0.0);
        for (i = 0; i < ROV_PLANT_NT; ++i)
            m.T_cmd[i] = T[i];
        CHECK(rov_plant_step(&m, h) == 0, "step");
        for (n = 0; n < 100; ++n) { /* h / h_max = 100 sub-steps of 1 ms */
            const double dt = h / 100.0;
            reference_derivatives(&par, z, T, k1, sc);
            for (i = 0; i < ROV_PLANT_NZ; ++i)
                zt[i] = z[i] + 0.5 * dt * k1[i];
            reference_derivatives(&par, zt, T, k2, sc);
            for (i = 0; i < ROV_PLANT_NZ; ++i)
                zt[i] = z[i] + 0.5 * dt * k2[i];
            reference_derivatives(&par, zt, T, k3, sc);
            for (i = 0; i < ROV_PLANT_NZ; ++i)
                zt[i] = z[i] + dt * k3[i];
            reference_derivatives(&par, zt, T, k4, sc);
            for (i = 0; i < ROV_PLANT_NZ; ++i)
                z[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        for (i = 0; i < ROV_PLANT_NZ; ++i) {
            const double e = fabs(m.z[i] - z[i]) / (fabs(z[i]) + fabs(z[i < 3 ? i + 3 : i]) * h + 1e-3);
            if (e > worst)
                worst = e;
        }
        CHECK(worst == 0.0, "phi_dot %g: the step is %.3g (relative) off RK4 with the formula", spins[j], worst);
        CHECK(fabs(m.z[2] - par.z0[2]) > 0.5 * fabs(spins[j]) * h, "phi moved (%g rad)", m.z[2] - par.z0[2]);
    }
}

int main(void)
{
    test_defaults();
    test_check_params();
    test_init();
    test_equilibrium_and_current();
    test_drag_terms();
    test_thruster_map();
    test_hoisted_constants_keep_the_formula();
    test_current_cache();
    test_step_matches_reference_rk4();
    test_symmetry_in_motion();
    test_saturation();
    test_fault_values();
    test_fault_split();
    test_latch_at_step_boundary();
    test_model_exchange_contract();
    test_substep_count();
    test_rk4_order();
    test_non_finite();
    test_substep_cap();
    test_h_max_lower_bound();
    test_sensor_generator();
    test_sensor_index();
    test_sensor_off();
    test_sensor_sampling();
    test_sensor_channels_independent();
    test_sensor_checks();
    test_sensor_substeps();
    test_sensor_model_exchange();
    return check_summary();
}
