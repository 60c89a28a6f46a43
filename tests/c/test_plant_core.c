/*
 * Unit tests of plant_c/rov_plant.c: eq. (1)-(2) against hand-derived values, the redundancy of
 * the thruster map, saturation, faults (11)/(12) and their latching, the exact fault-time split of
 * rov_plant_step, the sub-step count, parameter checks and non-finite detection.
 * Built and run by tests/test_plant_core.py; prints one line per failed check, exits 1 on failure.
 */
#include "rov_plant.h"

#include <float.h>
#include <math.h>
#include <stdio.h>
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
           && a->fault_latched == b->fault_latched;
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

int main(void)
{
    test_defaults();
    test_check_params();
    test_init();
    test_equilibrium_and_current();
    test_drag_terms();
    test_thruster_map();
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
    return check_summary();
}
