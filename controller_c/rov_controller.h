/*
 * Fault-tolerant ROV controller of Corradini, Monteriu, Orlando, Pettinari, "An Actuator Failure
 * Tolerant Robust Control Approach for an Underwater ROV": reduced-order velocity observer (5),
 * sliding surfaces (6) with Lambda, sliding-mode control (7) with a boundary layer, thrust
 * allocation with a redundant thruster, fault detection (Prop. 7), isolation (Prop. 9, made
 * well-posed) and reconfiguration (16).  Plain C99, no FMI types, no globals, no allocation:
 * the FMI layer in fmus/ROVController binds it.  controller_c/README.md gives the equations as
 * implemented and every departure from the printed paper.
 *
 * Sampled-data semantics (fixes the co-simulation exchange): rov_ctrl_step(c, t, h, zp, zd)
 * receives the positions measured at t, corrects the observer with them, computes the command
 * from z_p(t) and the corrected estimates (available in c->T at once, to be held by the plant
 * over [t, t+h]), then propagates the observer to t+h under that held command.
 */
#ifndef ROV_CONTROLLER_H
#define ROV_CONTROLLER_H

#include <stddef.h>

#define ROV_CTRL_NT 4 /* thrusters */
#define ROV_CTRL_HIST 8 /* snapshots of the disturbance estimate kept for the pre-fault baseline */

typedef struct {
    /* nominal model of eq. (1)-(2): the hatted parameters of eq. (4) */
    double p1, p2, p3, p4, p5, p6, p7, p8, p9;
    double Vcx, Vcy; /* nominal current [m/s] */
    double d_a;      /* yaw lever arm of eq. (2) [m] */
    double T_max;    /* thrust bound [N]: no command ever exceeds it */

    double lambda[3];  /* Lambda of eq. (6) [1/s] */
    double rho[3];     /* robust gain of eq. (7) [m/s^2, m/s^2, rad/s^2] */
    double width[3];   /* boundary layer of sat(s/width) [m/s, m/s, rad/s]; 0 = the paper's sign() */
    double obs_omega;  /* observer bandwidth [rad/s]: L1 = 2 omega, L2 = omega^2 (double pole) */
    double rho_obs[3]; /* bound of the observer's robust (disturbance) term used by the control
                          [m/s^2, m/s^2, rad/s^2]: the fault-free uncertainty bound rho_4..rho_6 */
    double h_obs_max;  /* largest observer sub-step inside a communication step [s] */
    double h_comm_max; /* largest communication step accepted [s]: the observer correction and the
                          boundary layer are tuned for sampled operation up to this step */

    double s_threshold[3]; /* detection thresholds on |s_i| [m/s, m/s, rad/s] (Prop. 7) */
    double t_arm;          /* |s_i| <= s_threshold_i / 2 for this long before detection is armed [s] */
    double iso_window_min; /* isolation collects at least this long after detection [s] */
    double iso_window_max; /* and decides at the latest after this long [s] */
    double iso_confidence_min; /* decide early once the confidence reaches this [-] */

    double T_redundant;     /* [N] */
    int redundant_thruster; /* 1..4: held at T_redundant until a fault is isolated */
    int fdi_enabled;        /* detection + isolation on/off */
    int reconfig_enabled;   /* reconfiguration (16) after isolation on/off */
    int reserved;           /* 0; makes the struct padding-free, so instance bytes are all defined */
} rov_ctrl_params;

typedef struct {
    rov_ctrl_params par;
    double L1, L2; /* observer gains derived from obs_omega */
    double t;      /* time of the next expected step */

    /* observer: xi = w + L1 z_p, d_hat = w2 + L2 z_p; kept in predicted form between steps */
    double xi_pred[3], d_pred[3], zp_pred[3];
    double zd_prev[3];

    /* outputs at the last communication point */
    double xi[3];     /* velocity estimate [m/s, m/s, rad/s] */
    double d_hat[3];  /* disturbance (uncertainty + fault) estimate [m/s^2, m/s^2, rad/s^2] */
    double s[3];      /* sliding surfaces (6) */
    double T[ROV_CTRL_NT];       /* commanded thrusts [N] */
    double T_model[ROV_CTRL_NT]; /* thrusts the observer assumes act: commands, or the estimate */
    double u[3];                 /* commanded [Tx, Ty, Mz] after allocation and saturation */
    double sat_scale;            /* 1 = unsaturated; < 1: the demanded force was scaled down */

    /* detection / isolation / reconfiguration */
    double t_sliding_since; /* < 0: not sliding */
    double t_detect, t_isolate; /* -1 until they happen */
    double fault_estimate;      /* estimated actual thrust of the isolated thruster [N] */
    double isolation_confidence; /* 1 - J_best / J_second_best [-] */
    double J[ROV_CTRL_NT];
    double d_lp[3];                      /* low-passed d_hat, snapshots kept for the baseline */
    double hist[ROV_CTRL_HIST][3];
    double t_hist;
    double d_base[3]; /* pre-fault disturbance estimate (uncertainty baseline) */
    /* ints together (an even number): no padding, so instance bytes are all defined */
    int started;      /* a step has been taken since init */
    int armed;        /* detection armed: sliding established (Assumption 5) */
    int fault_detected;
    int fault_thruster; /* 0 until isolated */
    int n_iso;
    int hist_count, hist_next;
    int reconfigured;
} rov_ctrl;

/* Most observer RK4 sub-steps one rov_ctrl_step may take, ceil(h_comm_max / h_obs_max), enforced
 * by rov_ctrl_check_params.  Without a bound a tiny h_obs_max (1e-300 is finite and > 0) makes a
 * step run for ever and the sub-step count overflow int.  1e6 sub-steps (4e6 evaluations of the
 * nominal model) stay well under a second; the default needs 25, and any h_obs_max a user means
 * (down to 2.5e-8 s at the default h_comm_max) is still accepted. */
#define ROV_CTRL_MAX_SUBSTEPS 1e6

/* Defaults documented in controller_c/README.md and in the FMU's modelDescription. */
void rov_ctrl_default_params(rov_ctrl_params *par);

/* 0 if usable; otherwise -1 and a one-line reason naming the parameter in msg. */
int rov_ctrl_check_params(const rov_ctrl_params *par, char *msg, size_t msg_len);

/* 0 if c can be stepped: its parameters pass rov_ctrl_check_params, every number is finite
 * (rov_ctrl_finite), the flags are 0 or 1, fault_thruster is 0..4 (and set whenever the controller
 * is reconfigured), the history indices are in range.  Otherwise -1 and the reason in msg.  For a
 * struct that did not come from rov_ctrl_init/rov_ctrl_step (an FMU state read from a file): the
 * step indexes arrays with these fields. */
int rov_ctrl_check_state(const rov_ctrl *c, char *msg, size_t msg_len);

/* Observer at rest at zp0 (velocity and disturbance estimates 0), FDI idle, and the command for
 * the start inputs computed, so c->T is valid before the first step (Jacobi engines use it). */
void rov_ctrl_init(rov_ctrl *c, const rov_ctrl_params *par, double t0, const double zp0[3],
                   const double zd[3]);

/* 1 if every number of c (state, estimates, command, FDI bookkeeping) is finite, else 0.  Inputs
 * that are finite but huge (DBL_MAX) overflow eq. (5)-(7) to inf - inf = NaN; this is the check. */
int rov_ctrl_finite(const rov_ctrl *c);

/* rov_ctrl_init, then 0 if the initial state and command are finite.  Otherwise -1 and a one-line
 * reason in msg naming the input(s) that make them non-finite, e.g. "initial command not finite:
 * input x = 1.79769e+308 m" (an input is named if it alone, the others 0, already overflows; if
 * none does, every nonzero input is named).  c is initialised either way. */
int rov_ctrl_init_checked(rov_ctrl *c, const rov_ctrl_params *par, double t0, const double zp0[3],
                          const double zd[3], char *msg, size_t msg_len);

/* One communication step at time t of length h > 0 (see the header comment). zp = measured
 * [x, y, phi] at t, zd = set point [x_ref, y_ref, phi_ref]. 0 on success, -1 if an input or the
 * result is not finite, -2 if h exceeds par.h_comm_max (the state is then left as it was). */
int rov_ctrl_step(rov_ctrl *c, double t, double h, const double zp[3], const double zd[3]);

/* The generalised force [Tx, Ty, Mz] of thrusts T at yaw phi: eq. (2). */
void rov_ctrl_thrust_map(double phi, const double T[ROV_CTRL_NT], double d_a, double F[3]);

#endif
