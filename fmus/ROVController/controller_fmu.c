/*
 * ROVController glue: binds the plain-C controller (controller_c/rov_controller.h) to the shared
 * FMI 2.0 layer.  The only place where FMU variables (ROVController_vars, generated from
 * variables.toml) meet the controller's own structs.  No fmi2 types here: the layer does all of FMI.
 */
#include <math.h>
#include <stdio.h>

#include "ROVController_vars.h"
#include "fmu_config.h"
#include "fmu_layer.h"
#include "rov_glue.h"
#include "rov_controller.h"

/* The model block: plain data only (FMU states are byte copies of it). */
typedef struct {
    rov_ctrl c;
    double zp[3]; /* inputs x, y, phi */
    double zd[3]; /* inputs x_ref, y_ref, phi_ref */
    double vp[3]; /* inputs xdot, ydot, phidot (used where sigma_vel > 0) */
} ctrl_model;

static void params_of(const ROVController_vars *v, rov_ctrl_params *par) {
    rov_ctrl_default_params(par);
    ROV_GLUE_COPY_MODEL_PARAMS(par, v);
    par->lambda[0] = v->lambda1;
    par->lambda[1] = v->lambda2;
    par->lambda[2] = v->lambda3;
    par->rho[0] = v->rho1;
    par->rho[1] = v->rho2;
    par->rho[2] = v->rho3;
    par->width[0] = v->width1;
    par->width[1] = v->width2;
    par->width[2] = v->width3;
    par->force_noise[0] = v->force_noise_xy;
    par->force_noise[1] = v->force_noise_yaw;
    par->rho_obs[0] = v->rho_obs1;
    par->rho_obs[1] = v->rho_obs2;
    par->rho_obs[2] = v->rho_obs3;
    par->rho_alarm = v->rho_alarm;
    par->q_dist[0] = v->q_dist1;
    par->q_dist[1] = v->q_dist2;
    par->q_dist[2] = v->q_dist3;
    par->sigma_design[0] = v->sigma_design1;
    par->sigma_design[1] = v->sigma_design2;
    par->sigma_design[2] = v->sigma_design3;
    par->sigma_floor[0] = v->sigma_floor1;
    par->sigma_floor[1] = v->sigma_floor2;
    par->sigma_floor[2] = v->sigma_floor3;
    par->sigma_vel[0] = v->sigma_vel1;
    par->sigma_vel[1] = v->sigma_vel2;
    par->sigma_vel[2] = v->sigma_vel3;
    par->noise_memory = v->noise_memory;
    par->h_obs_max = v->h_obs_max;
    par->h_comm_max = v->h_comm_max;
    par->ref_v_max = v->ref_v_max;
    par->ref_a_max = v->ref_a_max;
    par->ref_r_max = v->ref_r_max;
    par->ref_alpha_max = v->ref_alpha_max;
    par->fdi_enabled = v->fdi_enabled != 0;
    par->reconfig_enabled = v->reconfig_enabled != 0;
    par->t_arm = v->t_arm;
    par->detect_kappa = v->detect_kappa;
    par->detect_kappa_sigma = v->detect_kappa_sigma;
    par->detect_h = v->detect_h;
    par->base_tau = v->base_tau;
    par->t_rearm = v->t_rearm;
    par->iso_window_min = v->iso_window_min;
    par->iso_window_max = v->iso_window_max;
    par->iso_memory = v->iso_memory;
    par->iso_z = v->iso_z;
    par->iso_confidence_min = v->iso_confidence_min;
    par->iso_explained_min = v->iso_explained_min;
    par->redundant_thruster = v->redundant_thruster;
    par->T_redundant = v->T_redundant;
}

static int ctrl_check(const void *vars, char *msg, size_t msg_len) {
    rov_ctrl_params par;
    params_of((const ROVController_vars *)vars, &par);
    return rov_ctrl_check_params(&par, msg, msg_len);
}

static void read_inputs(ctrl_model *m, const ROVController_vars *v) {
    m->zp[0] = v->x;
    m->zp[1] = v->y;
    m->zp[2] = v->phi;
    m->zd[0] = v->x_ref;
    m->zd[1] = v->y_ref;
    m->zd[2] = v->phi_ref;
    m->vp[0] = v->xdot;
    m->vp[1] = v->ydot;
    m->vp[2] = v->phidot;
}

static int inputs_finite(const ctrl_model *m, char *msg, size_t msg_len) {
    static const char *const names[9] = {"x", "y", "phi", "x_ref", "y_ref", "phi_ref", "xdot", "ydot", "phidot"};
    for (int i = 0; i < 9; i++) {
        const double v = i < 3 ? m->zp[i] : i < 6 ? m->zd[i - 3] : m->vp[i - 6];
        if (!isfinite(v)) {
            snprintf(msg, msg_len, "input %s = %g is not finite", names[i], v);
            return -1;
        }
    }
    return 0;
}

static int ctrl_init(fmu_ctx *ctx, void *model, const void *vars, double t0, char *msg, size_t msg_len) {
    ctrl_model *m = (ctrl_model *)model;
    const ROVController_vars *v = (const ROVController_vars *)vars;
    rov_ctrl_params par;
    params_of(v, &par);
    read_inputs(m, v);
    if (inputs_finite(m, msg, msg_len) != 0) return -1;
    /* finite but huge inputs (DBL_MAX) overflow the command to NaN: refuse them by name (H3) */
    if (rov_ctrl_init_checked(&m->c, &par, t0, m->zp, m->zd, msg, msg_len) != 0) return -1;
    fmu_log_event(ctx, "controller initialised at t = %g s: measurement noise assumed %g m, %g m, %g rad "
                  "until estimated, velocity measured with noise %g m/s, %g m/s, %g rad/s (0: not used), "
                  "redundant thruster T%d at %g N, FDI %s, reconfiguration %s",
                  t0, par.sigma_design[0], par.sigma_design[1], par.sigma_design[2],
                  par.sigma_vel[0], par.sigma_vel[1], par.sigma_vel[2],
                  par.redundant_thruster, par.T_redundant,
                  par.fdi_enabled ? "on" : "off", par.reconfig_enabled ? "on" : "off");
    return 0;
}

static void ctrl_inputs(void *model, const void *vars) {
    ctrl_model *m = (ctrl_model *)model;
    read_inputs(m, (const ROVController_vars *)vars);
    /* Before the first step the outputs are the command for the current (start) inputs: inputs
     * set after initialisation replace the initial measurement instead of being a displacement. */
    if (!m->c.started) {
        int finite = 1;
        for (int i = 0; i < 3; i++) finite = finite && isfinite(m->zp[i]) && isfinite(m->zd[i]);
        if (finite) {
            /* a non-finite command stays visible: the layer refuses non-finite outputs, and
             * ctrl_do_step names the input; a stale finite command would be a silent lie */
            const rov_ctrl_params par = m->c.par;
            rov_ctrl_init(&m->c, &par, m->c.t, m->zp, m->zd);
        }
    }
}

/* A controller block from an FMU state (possibly a file): everything rov_ctrl_step relies on
 * (it indexes thruster arrays with the block's fault_thruster and history index). */
int ROVController_check_state(const void *model, char *msg, size_t msg_len) {
    const ctrl_model *m = (const ctrl_model *)model;
    if (inputs_finite(m, msg, msg_len) != 0) return -1;
    return rov_ctrl_check_state(&m->c, msg, msg_len);
}

static void ctrl_outputs(const void *model, void *vars, double t) {
    const ctrl_model *m = (const ctrl_model *)model;
    ROVController_vars *v = (ROVController_vars *)vars;
    (void)t;
    v->T1 = m->c.T[0];
    v->T2 = m->c.T[1];
    v->T3 = m->c.T[2];
    v->T4 = m->c.T[3];
    v->xi1 = m->c.xi[0];
    v->xi2 = m->c.xi[1];
    v->xi3 = m->c.xi[2];
    v->s1 = m->c.s[0];
    v->s2 = m->c.s[1];
    v->s3 = m->c.s[2];
    v->fault_detected = m->c.fault_detected != 0;
    v->fault_thruster = m->c.fault_thruster;
    v->t_detect = m->c.t_detect;
    v->t_isolate = m->c.t_isolate;
    v->fault_estimate = m->c.fault_estimate;
    v->isolation_confidence = m->c.isolation_confidence;
    v->fdi_armed = m->c.armed != 0;
    v->d_hat1 = m->c.d_hat[0];
    v->d_hat2 = m->c.d_hat[1];
    v->d_hat3 = m->c.d_hat[2];
    v->x_d = m->c.z_d[0];
    v->y_d = m->c.z_d[1];
    v->phi_d = m->c.z_d[2];
    v->ref_arrived = rov_ctrl_ref_arrived(&m->c);
    v->x_hat = m->c.zh[0];
    v->y_hat = m->c.zh[1];
    v->phi_hat = m->c.zh[2];
    v->sigma_x_hat = rov_ctrl_sigma(&m->c, 0);
    v->sigma_y_hat = rov_ctrl_sigma(&m->c, 1);
    v->sigma_phi_hat = rov_ctrl_sigma(&m->c, 2);
    v->residual_S = m->c.r_sbc[0];
    v->residual_B = m->c.r_sbc[1];
    v->residual_C = m->c.r_sbc[2];
    v->cusum = m->c.cusum[0] > m->c.cusum[1] ? m->c.cusum[0] : m->c.cusum[1];
    v->fdi_state = rov_ctrl_fdi_state(&m->c);
    v->n_alarms = m->c.n_alarms;
    v->n_unexplained = m->c.n_unexplained;
}

static int ctrl_do_step(fmu_ctx *ctx, void *model, double t, double h, char *msg, size_t msg_len) {
    ctrl_model *m = (ctrl_model *)model;
    const int was_alarms = m->c.n_alarms, was_unexplained = m->c.n_unexplained, was_isolated = m->c.fault_thruster;
    if (inputs_finite(m, msg, msg_len) != 0) return -1;
    if (!m->c.started && !rov_ctrl_finite(&m->c)) {
        /* inputs set after initialisation made the initial command non-finite: say which */
        rov_ctrl probe;
        const rov_ctrl_params par = m->c.par;
        if (rov_ctrl_init_checked(&probe, &par, m->c.t, m->zp, m->zd, msg, msg_len) != 0) return -1;
    }
    const int rc = rov_ctrl_step_v(&m->c, t, h, m->zp, m->vp, m->zd);
    if (rc == -2) {
        snprintf(msg, msg_len, "communicationStepSize %g s exceeds h_comm_max = %g s: the filter, the "
                 "detection and the boundary layer are verified for sampled operation up to h_comm_max "
                 "(raise it at your own risk)", h, m->c.par.h_comm_max);
        return -1;
    }
    if (rc != 0) {
        snprintf(msg, msg_len, "the controller state became non-finite at t = %.17g s (inputs x = %g, "
                 "y = %g, phi = %g, x_ref = %g, y_ref = %g, phi_ref = %g, xdot = %g, ydot = %g, phidot = %g); "
                 "state left as it was", t, m->zp[0], m->zp[1], m->zp[2], m->zd[0], m->zd[1], m->zd[2],
                 m->vp[0], m->vp[1], m->vp[2]);
        return -1;
    }
    if (m->c.n_alarms != was_alarms)
        fmu_log_event(ctx, "alarm at t = %.17g s (yaw-moment residual %g N, CUSUM threshold %g N s)",
                      m->c.t_detect, m->c.r_sbc[2], m->c.par.detect_h);
    if (m->c.n_unexplained != was_unexplained)
        fmu_log_event(ctx, "alarm of t = %.17g s cleared at t = %.17g s: not a single-thruster fault "
                      "(confidence %.3f); detection re-armed after %g s", m->c.t_detect, t + h,
                      m->c.isolation_confidence, m->c.par.t_rearm);
    if (!was_isolated && m->c.fault_thruster != 0)
        fmu_log_event(ctx, "thruster T%d isolated at t = %.17g s (confidence %.4f, estimated thrust %g N)%s",
                      m->c.fault_thruster, m->c.t_isolate, m->c.isolation_confidence, m->c.fault_estimate,
                      m->c.reconfigured ? "; reconfigured" : "");
    return 0;
}

const fmu_model FMU_MODEL_SYMBOL = {
    &ROVController_desc,
    sizeof(ctrl_model),
    ctrl_check,
    ctrl_init,
    ctrl_inputs,
    ctrl_outputs,
    ctrl_do_step,
    NULL, /* Co-Simulation only: no Model Exchange hooks */
    NULL,
    NULL,
    NULL,
    NULL,
};
