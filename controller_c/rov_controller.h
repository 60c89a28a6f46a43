/*
 * Fault-tolerant ROV controller of Corradini, Monteriu, Orlando, Pettinari, "An Actuator Failure
 * Tolerant Robust Control Approach for an Underwater ROV", made to hold under the conditions a real
 * vehicle meets (DESIGN.md section 7): noisy position and heading measurements, waypoint moves,
 * current changes, faults at any time.
 *
 *   - reference model: a quintic trajectory z_d(t) from the reference state to each new set point,
 *     timed so that its speed and acceleration stay within what the thrusters can give with a
 *     fault to compensate; z_d, zd_dot, zd_ddot enter eq. (6)-(7);
 *   - estimation: per axis a Kalman filter on [position, velocity, lumped disturbance] around the
 *     nominal nonlinear model (4), whose measurement noise is estimated online from the measured
 *     sequence, so its gains follow the sensor the controller is connected to (no noise: the
 *     filter tends to the deadbeat observer; 2 cm: it filters);
 *   - sliding-mode control (6)-(7) with Lambda, a boundary layer no thinner than the noise allows,
 *     thrust allocation with a redundant thruster;
 *   - detection: a CUSUM test on the yaw-moment residual of the disturbance estimate (every
 *     single-thruster fault moves the yaw moment by d_a |dT|), armed t_arm after start;
 *   - isolation: a least-squares fit of the residual to the four thruster signatures, which may
 *     answer "not a single-thruster fault": the alarm is then cleared and detection re-armed;
 *   - reconfiguration (16).
 * Plain C99, no FMI types, no globals, no allocation: the FMI layer in fmus/ROVController binds
 * it.  controller_c/README.md derives every gain and threshold.
 *
 * Sampled-data semantics: rov_ctrl_step(c, t, h, zp, zd) receives the positions measured at t,
 * corrects the filter with them (if they are a new sample), computes the command from the
 * corrected estimates (available in c->T at once, to be held by the plant over [t, t+h]), then
 * predicts the filter to t+h under that held command.  rov_ctrl_step_v also takes the velocity
 * measured at t, which corrects the axes whose sigma_vel is > 0.
 */
#ifndef ROV_CONTROLLER_H
#define ROV_CONTROLLER_H

#include <stddef.h>

#define ROV_CTRL_NT 4 /* thrusters */

typedef struct {
    /* nominal model of eq. (1)-(2): the hatted parameters of eq. (4) */
    double p1, p2, p3, p4, p5, p6, p7, p8, p9;
    double Vcx, Vcy; /* nominal current [m/s] */
    double d_a;      /* yaw lever arm of eq. (2) [m] */
    double T_max;    /* thrust bound [N]: no command ever exceeds it */

    double lambda[3];  /* Lambda of eq. (6) [1/s] */
    double rho[3];     /* robust gain of eq. (7) [m/s^2, m/s^2, rad/s^2] */
    double width[3];   /* thinnest boundary layer of sat(s/width) [m/s, m/s, rad/s]; 0 = sign() */
    double force_noise[2]; /* largest noise-induced std of the robust term's force [N] and moment
                              [N m]: widens the boundary layer with the measured noise */
    double rho_obs[3]; /* bound of the disturbance estimate used by the control [m/s^2, m/s^2, rad/s^2] */
    double rho_alarm;  /* bound of the translational compensation during isolation [m/s^2] */
    double q_dist[3];  /* Kalman filter: spectral density of the disturbance random walk
                          [m^2/s^5, m^2/s^5, rad^2/s^5] */
    double sigma_design[3]; /* measurement noise std assumed until the samples tell (the design
                               point) [m, m, rad] */
    double sigma_floor[3]; /* least measurement noise std the filter assumes [m, m, rad] */
    double sigma_vel[3];   /* noise std of the measured velocity [m/s, m/s, rad/s] (a DVL-aided
                            * INS, a gyro); 0: the axis has no velocity measurement (the default) */
    double noise_memory;   /* time the noise estimate averages over [s] */
    double h_obs_max;  /* largest prediction sub-step inside a communication step [s] */
    double h_comm_max; /* largest communication step accepted [s] */

    double ref_v_max;     /* reference model: largest speed [m/s] */
    double ref_a_max;     /* largest acceleration [m/s^2] */
    double ref_r_max;     /* largest yaw rate [rad/s] */
    double ref_alpha_max; /* largest yaw acceleration [rad/s^2] */

    double t_arm;          /* detection armed this long after start [s] */
    double detect_kappa;   /* CUSUM allowance on the yaw-moment residual [N of thrust] ... */
    double detect_kappa_sigma; /* ... or this many std of its noise, if more [-] */
    double detect_h;       /* CUSUM threshold [N s] */
    double base_tau;       /* time constant of the residual's fault-free baseline [s] */
    double t_rearm;        /* detection re-armed this long after an unexplained alarm [s] */
    double iso_window_min; /* isolation collects at least this long after the alarm [s] */
    double iso_window_max; /* and decides at the latest after this long [s] */
    double iso_memory;     /* the isolation fit forgets over this time constant [s] */
    double iso_z;          /* each component of the fitted signature this many noise std [-] */
    double iso_confidence_min; /* a thruster is declared only at this confidence [-] */
    double iso_explained_min;  /* ... and when its signature explains this share of the residual */

    double T_redundant;     /* [N] */
    int redundant_thruster; /* 1..4: held at T_redundant until a fault is isolated */
    int fdi_enabled;        /* detection + isolation on/off */
    int reconfig_enabled;   /* reconfiguration (16) after isolation on/off */
    int reserved;           /* 0; makes the struct padding-free, so instance bytes are all defined */
} rov_ctrl_params;

/* FDI states (output fdi_state) */
enum { ROV_FDI_IDLE = 0, ROV_FDI_MONITORING = 1, ROV_FDI_ALARM = 2, ROV_FDI_ISOLATED = 3 };

typedef struct {
    rov_ctrl_params par;
    double t;      /* time of the next expected step */
    double t0;     /* start time */

    /* Kalman filter per axis (x, y, yaw): estimate [zh, xi, d_hat] after the last correction,
     * prediction to the next point, covariance P (a posteriori, then predicted) and the part X of
     * it that the measurement noise alone causes (sizes thresholds and boundary layers); 3x3
     * symmetric matrices stored as [00 01 02 11 12 22] */
    double zh[3], xi[3], d_hat[3];
    double d_ctrl[3]; /* d_hat as the control compensates it (through the Q-filter) */
    double zh_pred[3], xi_pred[3];
    double P[3][6], X[3][6];
    double R_hat[3];      /* estimated measurement noise variance [m^2, m^2, rad^2] */
    double z_last[3], z_prev[3]; /* the last two new samples (second differences) */
    double v_last[3];     /* the velocity of the last new sample (0 where none is measured) */
    double n_samples;     /* new samples seen */
    double t_sample;      /* time of the last one */

    /* reference model: quintic per axis from ref_t0 over ref_T towards zd_target */
    double ref_t0, ref_T;
    double ref_c[3][6];
    double zd_target[3]; /* end of the trajectory (yaw unwrapped next to the reference) */
    double zd_in[3];     /* the set point input it was planned for */
    double z_d[3], zd_dot[3], zd_ddot[3];

    /* outputs at the last communication point */
    double s[3];      /* sliding surfaces (6) */
    double width_eff[3];
    double T[ROV_CTRL_NT];       /* commanded thrusts [N] */
    double T_model[ROV_CTRL_NT]; /* thrusts the filter assumes act: commands, or the estimate */
    double u[3];                 /* commanded [Tx, Ty, Mz] after allocation and saturation */
    double sat_scale;            /* 1 = unsaturated; < 1: the demanded force was scaled down */

    /* detection / isolation / reconfiguration */
    double t_armed;     /* detection is (re)armed from this time */
    double t_detect, t_isolate; /* -1 until they happen */
    double fault_estimate;      /* estimated actual thrust of the isolated thruster [N] */
    double isolation_confidence; /* 1 - J_best / J_second_best [-] */
    double J[ROV_CTRL_NT];
    double E_iso;       /* residual energy collected in the isolation window */
    double d_base[3];   /* fault-free baseline of d_hat (slow low-pass, frozen during an alarm) */
    double r_sbc[3];    /* residual d_hat - d_base in thrust units [S, B, C] */
    double r_iso[3];    /* its mean over the isolation window (forgetting over iso_memory) */
    double r_iso_peak2; /* largest |r_iso|^2 so far, and when it last grew */
    double t_grow;
    double cusum[2];    /* two-sided CUSUM on the yaw-moment residual C [N] */
    double sigma_C;     /* noise std of the residual C [N] */
    /* ints together (an even number): no padding, so instance bytes are all defined */
    int started;      /* a step has been taken since init */
    int armed;        /* detection armed */
    int fault_detected; /* an alarm is being isolated, or a fault was isolated */
    int fault_thruster; /* 0 until isolated */
    int n_iso;
    int reconfigured;
    int n_alarms;       /* alarms raised */
    int n_unexplained;  /* alarms cleared as not a single-thruster fault */
} rov_ctrl;

/* Most prediction RK4 sub-steps one rov_ctrl_step may take, ceil(h_comm_max / h_obs_max), enforced
 * by rov_ctrl_check_params.  Without a bound a tiny h_obs_max (1e-300 is finite and > 0) makes a
 * step run for ever and the sub-step count overflow int. */
#define ROV_CTRL_MAX_SUBSTEPS 1e6

/* Defaults documented in controller_c/README.md and in the FMU's modelDescription. */
void rov_ctrl_default_params(rov_ctrl_params *par);

/* 0 if usable; otherwise -1 and a one-line reason naming the parameter in msg. */
int rov_ctrl_check_params(const rov_ctrl_params *par, char *msg, size_t msg_len);

/* 0 if c can be stepped: its parameters pass rov_ctrl_check_params, every number is finite, the
 * flags are 0 or 1, fault_thruster is 0..4 (and set whenever the controller is reconfigured),
 * covariances have non-negative diagonals.  Otherwise -1 and the reason in msg.  For a struct
 * that did not come from rov_ctrl_init/rov_ctrl_step (an FMU state read from a file). */
int rov_ctrl_check_state(const rov_ctrl *c, char *msg, size_t msg_len);

/* Filter at rest at zp0, reference at zp0 heading for zd, FDI idle, and the command for the start
 * inputs computed, so c->T is valid before the first step (Jacobi engines use it). */
void rov_ctrl_init(rov_ctrl *c, const rov_ctrl_params *par, double t0, const double zp0[3],
                   const double zd[3]);

/* 1 if every number of c (state, estimates, command, FDI bookkeeping) is finite, else 0. */
int rov_ctrl_finite(const rov_ctrl *c);

/* rov_ctrl_init, then 0 if the initial state and command are finite.  Otherwise -1 and a one-line
 * reason in msg naming the input(s) that make them non-finite. */
int rov_ctrl_init_checked(rov_ctrl *c, const rov_ctrl_params *par, double t0, const double zp0[3],
                          const double zd[3], char *msg, size_t msg_len);

/* One communication step at time t of length h > 0 (see the header comment). zp = measured
 * [x, y, phi] at t, zd = set point [x_ref, y_ref, phi_ref]. 0 on success, -1 if an input or the
 * result is not finite, -2 if h exceeds par.h_comm_max (the state is then left as it was). */
int rov_ctrl_step(rov_ctrl *c, double t, double h, const double zp[3], const double zd[3]);

/* rov_ctrl_step with the velocity measured at t, vp = [xdot, ydot, phidot] (world frame), used on
 * the axes whose sigma_vel is > 0; vp NULL is rov_ctrl_step.  Same returns; a non-finite vp is an
 * input error (-1) only on an axis that uses it. */
int rov_ctrl_step_v(rov_ctrl *c, double t, double h, const double zp[3], const double vp[3],
                    const double zd[3]);

/* The generalised force [Tx, Ty, Mz] of thrusts T at yaw phi: eq. (2). */
void rov_ctrl_thrust_map(double phi, const double T[ROV_CTRL_NT], double d_a, double F[3]);

/* FDI state (ROV_FDI_*), for the output fdi_state. */
int rov_ctrl_fdi_state(const rov_ctrl *c);

/* 1 once the reference has reached the set point (the end of its trajectory). */
int rov_ctrl_ref_arrived(const rov_ctrl *c);

/* Estimated measurement noise std of axis i (0 x, 1 y, 2 yaw), floored as the filter uses it. */
double rov_ctrl_sigma(const rov_ctrl *c, int i);

#endif
