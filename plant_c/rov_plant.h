/*
 * ROV plant: 3-DOF nonlinear dynamics of Corradini, Monteriu, Orlando, Pettinari,
 * "An Actuator Failure Tolerant Robust Control Approach for an Underwater ROV", eq. (1)-(2),
 * with thruster faults (11) abrupt/stuck and (12) incipient, command saturation at T_max and a
 * fixed-step RK4 integrator, and the sensor (measured x, y, phi and the world-frame velocities
 * x_dot, y_dot, phi_dot of a DVL-aided INS = true + bias + noise).
 * Plain C99, no FMI types: the FMI layer in fmus/ binds it.
 *
 * State z = [x, y, phi, x_dot, y_dot, phi_dot] (paper section II-B: z_p = z1..z3, z_v = z4..z6).
 */
#ifndef ROV_PLANT_H
#define ROV_PLANT_H

#include <stddef.h>
#include <stdint.h>

#define ROV_PLANT_NZ 6 /* continuous states */
#define ROV_PLANT_NT 4 /* thrusters */
/* measured channels: 0 = x, 1 = y, 2 = phi, 3 = x_dot, 4 = y_dot, 5 = phi_dot (z1..z6; channel c
 * measures z[c]) */
#define ROV_SENSOR_NCH 6

enum rov_fault_type {
    ROV_FAULT_NONE = 0,
    ROV_FAULT_ABRUPT = 1,   /* eq. (11): stuck at fault_value from fault_time on (0 = dead) */
    ROV_FAULT_INCIPIENT = 2 /* eq. (12): from T_j(t_j^-) towards fault_value, time constant fault_tau */
};

/* Sensor: measured z_c = z_c + bias_c + sigma_c n(seed, k, c) for channel c = 0..5 (positions and
 * the world-frame velocities a DVL-aided INS gives).  With every sigma 0 the sensor is off:
 * measured = true + bias, continuously (no sampling).  Otherwise sample k of every channel is taken
 * at t_k = t_start + k period and held until t_{k+1}: one sensor, one period, white noise (the
 * simplification: a real INS velocity has its own rate and coloured error). */
typedef struct {
    /* standard deviations: x, y [m], phi [rad], x_dot, y_dot [m/s], phi_dot [rad/s]; >= 0 */
    double sigma[ROV_SENSOR_NCH];
    double bias[ROV_SENSOR_NCH];  /* constant offsets, same units */
    double period;                /* sample period [s]; > 0 when the sensor is on */
    /* >= 0: selects the noise sequence.  64 bits so that the struct has no padding: the plant
     * copies its parameters by struct assignment into the model block, which an FMU state
     * checksums byte by byte, so uninitialised padding would make the checksum undefined. */
    int64_t seed;
} rov_sensor_params;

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
    rov_sensor_params sensor;
} rov_plant_params;

typedef struct {
    double key[2];          /* Vcx, Vcy these constants belong to */
    double ok;              /* 1.0 once computed (a zeroed block is not a valid cache) */
    double Vc_abs;          /* |Vc| = hypot(Vcx, Vcy) */
    double phi_c;           /* atan2(Vcy, Vcx) */
} rov_current;

typedef struct {
    rov_plant_params par;
    double t;
    double z[ROV_PLANT_NZ];
    double T_cmd[ROV_PLANT_NT]; /* commanded thrust, held over a step */
    double T_pre;               /* T_j(t_j^-) of eq. (12), latched when the fault time is crossed */
    /* The current's constants of eq. (1) (|Vc|, phi_c) for the current cur.key, computed once
     * when the current changes instead of twice every step (hypot and atan2 cost a third of a
     * 1 ms step).  Used only while cur.ok = 1 and cur.key holds
     * par.Vcx, par.Vcy bit for bit (rov_plant_update_current); a zeroed block is simply stale. */
    rov_current cur;
    /* sensor (used only when rov_sensor_on(&par.sensor)) */
    double t_start;                /* time of sample 0: the start time of rov_plant_init */
    double sensor_k;               /* index of the held sample (an integer >= 0, <= ROV_SENSOR_MAX_INDEX) */
    double meas[ROV_SENSOR_NCH];   /* the held sample: z(t_k) + bias + sigma n(seed, k, c) */
    int fault_latched;          /* T_pre has been latched (last: no padding between the doubles) */
} rov_plant;

/* Nominal parameters of shared/DESIGN.md section 3 ("derived, not from the paper"). */
void rov_plant_default_params(rov_plant_params *par);

/* 0 if usable; otherwise -1 and a one-line reason naming the parameter in msg. */
int rov_plant_check_params(const rov_plant_params *par, char *msg, size_t msg_len);

/* State := z0, time := t0, commands := 0; the sensor's sample 0 is taken at t0 (t_start := t0).
 * par must have passed rov_plant_check_params. */
void rov_plant_init(rov_plant *m, const rov_plant_params *par, double t0);

/* Actual thrusts at time t for the held commands (saturation, then fault (11)/(12)).  The fault
 * acts once latched (rov_plant_step / rov_plant_update_fault) or for t > fault_time; exactly at
 * fault_time and not latched it gives the left limit, as an ME solver needs up to the event. */
void rov_plant_actual_thrust(const rov_plant *m, double t, double T_act[ROV_PLANT_NT]);

/* dz/dt of eq. (1)-(2) for the given actual thrusts. */
void rov_plant_derivatives(const rov_plant_params *par, const double z[ROV_PLANT_NZ],
                           const double T_act[ROV_PLANT_NT], double dz[ROV_PLANT_NZ]);

/* dz/dt of eq. (1)-(2) at m's state and parameters, with m's cached current constants when they
 * are those of m->par (else computed here): the same numbers as rov_plant_derivatives. */
void rov_plant_model_derivatives(const rov_plant *m, const double z[ROV_PLANT_NZ],
                                 const double T_act[ROV_PLANT_NT], double dz[ROV_PLANT_NZ]);

/* Bring m->cur up to date with m->par.Vcx, m->par.Vcy (a no-op when it is). */
void rov_plant_update_current(rov_plant *m);

/* 0 if m->cur is either stale (not used) or exactly the constants of its key; -1 otherwise (a
 * model block from an FMU state must not carry a cache that disagrees with its current). */
int rov_plant_check_current(const rov_plant *m);

/* Latch T_j(t_j^-) if t has reached fault_time (for Model Exchange time events). */
void rov_plant_update_fault(rov_plant *m, double t);

/* Integrate from m->t to m->t + h with m->T_cmd held; sub-steps of at most h_max, the fault time
 * falling inside the step splits it, and so does every sample instant of the sensor (when on), so
 * the sample holds the exact z(t_k); the held sample is then the last one at or before m->t + h.
 * 0 on success, -1 (state untouched) if the result is not finite. */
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

/* RK4 sub-steps rov_plant_step(m, h) would take from m->t (the fault time and the sensor's sample
 * instants split the step into segments); a double, as h / h_max may exceed any integer type.
 * h must be finite and > 0.  Past ROV_PLANT_MAX_SUBSTEPS sample instants it returns a count that
 * is already over the limit without adding up the rest. */
double rov_plant_substeps(const rov_plant *m, double h);

/* 0 if rov_plant_step(m, h) stays within ROV_PLANT_MAX_SUBSTEPS (and, with the sensor on, its
 * sample index within ROV_SENSOR_MAX_INDEX); otherwise -1 and a one-line reason naming h, h_max
 * and the sub-step count in msg.  rov_plant_step itself refuses such a step with -2 (state
 * untouched). */
int rov_plant_check_step(const rov_plant *m, double h, char *msg, size_t msg_len);

/* ---- sensor ----------------------------------------------------------------------------------- */

/* Smallest sensor_period accepted while the sensor is on [s]: as for h_max, a step of up to 10 ms
 * then stays within ROV_PLANT_MAX_SUBSTEPS (every sample instant inside a step splits it). */
#define ROV_SENSOR_PERIOD_MIN 1e-9

/* Largest sample index: 2^53, beyond which consecutive indices are no longer distinct doubles. */
#define ROV_SENSOR_MAX_INDEX 9007199254740992.0

/* 1 if any sigma is > 0 (the sensor samples), 0 if it is off (measured = true + bias). */
int rov_sensor_on(const rov_sensor_params *s);

/* Standard normal number for (seed, sample index k, channel c): a PURE function, the same on
 * every call, engine and communication step.  Counter-based: two 64-bit words
 *     w_j = mix64(key + mix64((8 k + 2 (c mod 4) + 2^63 floor(c / 4) + j + 1) G)),
 *     key = mix64((seed + 1) G),  j = 0, 1,
 * (arithmetic mod 2^64; mix64 = the SplitMix64 finaliser, G = 0x9e3779b97f4a7c15) give
 * u1 = ((w_0 >> 11) + 1) 2^-53 in (0, 1] and u2 = (w_1 >> 11) 2^-53 in [0, 1), and
 * n = sqrt(-2 ln u1) cos(2 pi u2) (Box-Muller).  |n| <= 8.58.  k < 2^53, c < 8.
 * A sample has 8 counters, room for 4 channels: channels 4..7 take the same counters plus 2^63
 * (above every 8 k + 8 < 2^57), so that channel 4 is not channel 0 of sample k + 1, and channels
 * 0..3 keep the numbers they had when the sensor had only those. */
double rov_sensor_normal(uint64_t seed, uint64_t k, unsigned channel);

/* THE sample-index rule, used by Co-Simulation and Model Exchange alike: index of the last sample
 * at or before t, i.e. floor((t - t_start) / period), where a t within a slack of a sample instant
 * counts as that instant (so t = 0.09999999999999999 is sample 10 at period 0.01, as 0.1 is).
 * The slack is 1e-9 relative to max(|t|, period) (the FMI layer's tolerance for a communication
 * point), at most 1e-3 of a period.  -1 before sample 0.  *on (may be NULL) := t is within the
 * slack of the instant returned.  period > 0 and finite; the result may exceed ROV_SENSOR_MAX_INDEX
 * (or be +inf) for a t far away: callers check. */
double rov_sensor_index(double t, double t_start, double period, int *on);

/* Time of sample k: t_start + k period. */
double rov_sensor_time(double t_start, double period, double k);

/* Measured x, y, phi, x_dot, y_dot, phi_dot of m now: the held sample when the sensor is on,
 * otherwise z + bias. */
void rov_plant_measured(const rov_plant *m, double meas[ROV_SENSOR_NCH]);

/* Model Exchange: at an event at time t (states = z(t)) take the sample of index
 * rov_sensor_index(t) if it is newer than the held one.  Returns 1 and the next sample instant in
 * *t_next when the sensor is on, else 0.  A solver that stops at t_next samples the exact z(t_k). */
int rov_plant_sensor_event(rov_plant *m, double t, double *t_next);

#endif
