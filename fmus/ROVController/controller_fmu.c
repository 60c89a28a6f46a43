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
    par->obs_omega = v->obs_omega;
    par->rho_obs[0] = v->rho_obs1;
    par->rho_obs[1] = v->rho_obs2;
    par->rho_obs[2] = v->rho_obs3;
    par->h_obs_max = v->h_obs_max;
    par->h_comm_max = v->h_comm_max;
    par->fdi_enabled = v->fdi_enabled != 0;
    par->reconfig_enabled = v->reconfig_enabled != 0;
    par->s_threshold[0] = v->s_threshold1;
    par->s_threshold[1] = v->s_threshold2;
    par->s_threshold[2] = v->s_threshold3;
    par->t_arm = v->t_arm;
    par->iso_window_min = v->iso_window_min;
    par->iso_window_max = v->iso_window_max;
    par->iso_confidence_min = v->iso_confidence_min;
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
}

static int inputs_finite(const ctrl_model *m, char *msg, size_t msg_len) {
    static const char *const names[6] = {"x", "y", "phi", "x_ref", "y_ref", "phi_ref"};
    for (int i = 0; i < 6; i++) {
        const double v = i < 3 ? m->zp[i] : m->zd[i - 3];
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
    fmu_log_event(ctx, "controller initialised at t = %g s: observer gains L1 = %g 1/s, L2 = %g 1/s^2, "
                  "redundant thruster T%d at %g N, FDI %s, reconfiguration %s",
                  t0, m->c.L1, m->c.L2, par.redundant_thruster, par.T_redundant,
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
}

static int ctrl_do_step(fmu_ctx *ctx, void *model, double t, double h, char *msg, size_t msg_len) {
    ctrl_model *m = (ctrl_model *)model;
    const int was_detected = m->c.fault_detected, was_isolated = m->c.fault_thruster;
    if (inputs_finite(m, msg, msg_len) != 0) return -1;
    if (!m->c.started && !rov_ctrl_finite(&m->c)) {
        /* inputs set after initialisation made the initial command non-finite: say which */
        rov_ctrl probe;
        const rov_ctrl_params par = m->c.par;
        if (rov_ctrl_init_checked(&probe, &par, m->c.t, m->zp, m->zd, msg, msg_len) != 0) return -1;
    }
    const int rc = rov_ctrl_step(&m->c, t, h, m->zp, m->zd);
    if (rc == -2) {
        snprintf(msg, msg_len, "communicationStepSize %g s exceeds h_comm_max = %g s: the observer "
                 "(obs_omega = %g 1/s) and the boundary layer are tuned for sampled operation up to "
                 "h_comm_max (raise it at your own risk)", h, m->c.par.h_comm_max, m->c.par.obs_omega);
        return -1;
    }
    if (rc != 0) {
        snprintf(msg, msg_len, "the controller state became non-finite at t = %.17g s (inputs x = %g, "
                 "y = %g, phi = %g, x_ref = %g, y_ref = %g, phi_ref = %g); state left as it was", t, m->zp[0],
                 m->zp[1], m->zp[2], m->zd[0], m->zd[1], m->zd[2]);
        return -1;
    }
    if (!was_detected && m->c.fault_detected)
        fmu_log_event(ctx, "fault detected at t = %.17g s (s = [%g, %g, %g])", m->c.t_detect, m->c.s[0],
                      m->c.s[1], m->c.s[2]);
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
