/*
 * ROV plant: 3-DOF nonlinear dynamics of Corradini, Monteriu, Orlando, Pettinari,
 * "An Actuator Failure Tolerant Robust Control Approach for an Underwater ROV", eq. (1)-(2),
 * with thruster faults (11) abrupt/stuck and (12) incipient, command saturation at T_max and a
 * fixed-step RK4 integrator.  Plain C99, no FMI types: the FMI layer in fmus/ binds it.
 *
 * State z = [x, y, phi, x_dot, y_dot, phi_dot] (paper section II-B: z_p = z1..z3, z_v = z4..z6).
 */
#ifndef ROV_PLANT_H
#define ROV_PLANT_H

#include <stddef.h>

#define ROV_PLANT_NZ 6 /* continuous states */
#define ROV_PLANT_NT 4 /* thrusters */

enum rov_fault_type {
    ROV_FAULT_NONE = 0,
    ROV_FAULT_ABRUPT = 1,   /* eq. (11): stuck at fault_value from fault_time on (0 = dead) */
    ROV_FAULT_INCIPIENT = 2 /* eq. (12): from T_j(t_j^-) towards fault_value, time constant fault_tau */
};

typedef struct {
    /* "true" plant parameters of eq. (1) */
    double p1, p2, p3, p4, p5, p6, p7, p8, p9;
    double Vcx, Vcy;  /* sea current [m/s] */
    double d_a;       /* yaw lever arm of eq. (2) [m] */
    double T_max;     /* thrust bound: commands are saturated to [-T_max, T_max] [N] */
    double z0[ROV_PLANT_NZ];
    int fault_thruster; /* 0 = none, 1..4 */
    int fault_type;     /* enum rov_fault_type */
    double fault_time;  /* t_j [s] */
    double fault_value; /* T-bar [N] */
    double fault_tau;   /* theta_j [s], type 2 only */
    double h_max;       /* largest internal RK4 step [s] */
} rov_plant_params;

typedef struct {
    rov_plant_params par;
    double t;
    double z[ROV_PLANT_NZ];
    double T_cmd[ROV_PLANT_NT]; /* commanded thrust, held over a step */
    double T_pre;               /* T_j(t_j^-) of eq. (12), latched when the fault time is crossed */
    int fault_latched;          /* T_pre has been latched */
} rov_plant;

/* Nominal parameters of shared/DESIGN.md section 3 ("derived, not from the paper"). */
void rov_plant_default_params(rov_plant_params *par);

/* 0 if usable; otherwise -1 and a one-line reason naming the parameter in msg. */
int rov_plant_check_params(const rov_plant_params *par, char *msg, size_t msg_len);

/* State := z0, time := t0, commands := 0. par must have passed rov_plant_check_params. */
void rov_plant_init(rov_plant *m, const rov_plant_params *par, double t0);

/* Actual thrusts at time t for the held commands (saturation, then fault (11)/(12)).  The fault
 * acts once latched (rov_plant_step / rov_plant_update_fault) or for t > fault_time; exactly at
 * fault_time and not latched it gives the left limit, as an ME solver needs up to the event. */
void rov_plant_actual_thrust(const rov_plant *m, double t, double T_act[ROV_PLANT_NT]);

/* dz/dt of eq. (1)-(2) for the given actual thrusts. */
void rov_plant_derivatives(const rov_plant_params *par, const double z[ROV_PLANT_NZ],
                           const double T_act[ROV_PLANT_NT], double dz[ROV_PLANT_NZ]);

/* Latch T_j(t_j^-) if t has reached fault_time (for Model Exchange time events). */
void rov_plant_update_fault(rov_plant *m, double t);

/* Integrate from m->t to m->t + h with m->T_cmd held; sub-steps of at most h_max, the fault time
 * falling inside the step splits it.  0 on success, -1 (state untouched) if the result is not finite. */
int rov_plant_step(rov_plant *m, double h);

/* Most RK4 sub-steps one rov_plant_step may take.  A communication step needing more is a garbage
 * step size (an uninitialised double, or stopTime - startTime with stopTime = DBL_MAX as some tools
 * pass when no stop time is set), not a simulation: integrating it would freeze the importer for
 * hours or forever.  1e7 sub-steps (4e7 evaluations of eq. (1)) are one to two seconds of CPU
 * (1.9 s at -O2 on the 2-core dev box), the longest an importer should wait for one call, while
 * any step a user means is still accepted: up to 1e4 s at the default h_max = 1e-3 s. */
#define ROV_PLANT_MAX_SUBSTEPS 1e7

/* Smallest h_max rov_plant_check_params accepts [s].  RK4's error at the default 1e-3 s is already
 * ~1e-12 of the state for these dynamics (time constants of seconds); below 1e-9 s the truncation
 * error is far under double rounding, so a smaller step only adds rounding, and with the
 * ROV_PLANT_MAX_SUBSTEPS cap no communication step longer than 10 ms could be taken anyway.  Also
 * the FMU's declared minimum of h_max. */
#define ROV_PLANT_H_MAX_MIN 1e-9

/* RK4 sub-steps rov_plant_step(m, h) would take from m->t (the fault time splits the step into two
 * segments); a double, as h / h_max may exceed any integer type.  h must be finite and > 0. */
double rov_plant_substeps(const rov_plant *m, double h);

/* 0 if rov_plant_step(m, h) stays within ROV_PLANT_MAX_SUBSTEPS; otherwise -1 and a one-line
 * reason naming h, h_max and the sub-step count in msg.  rov_plant_step itself refuses such a
 * step with -2 (state untouched). */
int rov_plant_check_step(const rov_plant *m, double h, char *msg, size_t msg_len);

#endif
