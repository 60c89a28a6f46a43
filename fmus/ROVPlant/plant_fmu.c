/*
 * ROVPlant glue: binds the plain-C plant (plant_c/rov_plant.h) to the shared FMI 2.0 layer.
 * The only place where FMU variables (ROVPlant_vars, generated from variables.toml) meet the
 * plant's own structs.  No fmi2 types here either: the layer does all of FMI.
 */
#include <math.h>
#include <stdio.h>

#include "ROVPlant_vars.h"
#include "fmu_config.h"
#include "fmu_layer.h"
#include "rov_glue.h"
#include "rov_plant.h"

static void params_of(const ROVPlant_vars *v, rov_plant_params *par) {
    rov_plant_default_params(par); /* fields the FMU does not expose keep the plant's defaults */
    ROV_GLUE_COPY_MODEL_PARAMS(par, v);
    par->z0[0] = v->x0;
    par->z0[1] = v->y0;
    par->z0[2] = v->phi0;
    par->z0[3] = v->x_dot0;
    par->z0[4] = v->y_dot0;
    par->z0[5] = v->phi_dot0;
    par->fault_thruster = v->fault_thruster;
    par->fault_type = v->fault_type;
    par->fault_time = v->fault_time;
    par->fault_value = v->fault_value;
    par->fault_tau = v->fault_tau;
    par->h_max = v->h_max;
    par->sensor.sigma[0] = v->sensor_sigma_x;
    par->sensor.sigma[1] = v->sensor_sigma_y;
    par->sensor.sigma[2] = v->sensor_sigma_phi;
    par->sensor.bias[0] = v->sensor_bias_x;
    par->sensor.bias[1] = v->sensor_bias_y;
    par->sensor.bias[2] = v->sensor_bias_phi;
    par->sensor.sigma[3] = v->sensor_sigma_xdot;
    par->sensor.sigma[4] = v->sensor_sigma_ydot;
    par->sensor.sigma[5] = v->sensor_sigma_phidot;
    par->sensor.bias[3] = v->sensor_bias_xdot;
    par->sensor.bias[4] = v->sensor_bias_ydot;
    par->sensor.bias[5] = v->sensor_bias_phidot;
    par->sensor.seed = v->sensor_seed;
    par->sensor.period = v->sensor_period;
}

static int plant_check(const void *vars, char *msg, size_t msg_len) {
    rov_plant_params par;
    params_of((const ROVPlant_vars *)vars, &par);
    return rov_plant_check_params(&par, msg, msg_len);
}

static int plant_init(fmu_ctx *ctx, void *model, const void *vars, double t0, char *msg, size_t msg_len) {
    rov_plant_params par;
    const ROVPlant_vars *v = (const ROVPlant_vars *)vars;
    (void)msg, (void)msg_len;
    params_of(v, &par);
    rov_plant_init((rov_plant *)model, &par, t0);
    /* the RK4 step is h_max, not the tolerance: results must not depend on the importer */
    if (v->fault_type != ROV_FAULT_NONE && v->fault_thruster != 0)
        fmu_log_event(ctx, "fault injection: thruster %d, type %d, at t = %g s, value %g N", v->fault_thruster,
                      v->fault_type, v->fault_time, v->fault_value);
    if (rov_sensor_on(&par.sensor))
        fmu_log_event(ctx,
                      "sensor: sigma %g m, %g m, %g rad, %g m/s, %g m/s, %g rad/s, bias %g m, %g m, %g rad, %g m/s, "
                      "%g m/s, %g rad/s, seed %lld, sampled every %g s from t = %g s",
                      par.sensor.sigma[0], par.sensor.sigma[1], par.sensor.sigma[2], par.sensor.sigma[3],
                      par.sensor.sigma[4], par.sensor.sigma[5], par.sensor.bias[0], par.sensor.bias[1],
                      par.sensor.bias[2], par.sensor.bias[3], par.sensor.bias[4], par.sensor.bias[5],
                      (long long)par.sensor.seed, par.sensor.period, t0);
    return 0;
}

static void plant_inputs(void *model, const void *vars) {
    rov_plant *m = (rov_plant *)model;
    const ROVPlant_vars *v = (const ROVPlant_vars *)vars;
    m->T_cmd[0] = v->T1;
    m->T_cmd[1] = v->T2;
    m->T_cmd[2] = v->T3;
    m->T_cmd[3] = v->T4;
    m->par.Vcx = v->Vcx; /* tunable */
    m->par.Vcy = v->Vcy; /* |Vc| and phi_c follow at the next step (rov_plant_update_current) */
}

static void plant_outputs(const void *model, void *vars, double t) {
    const rov_plant *m = (const rov_plant *)model;
    ROVPlant_vars *v = (ROVPlant_vars *)vars;
    double T[ROV_PLANT_NT], dz[ROV_PLANT_NZ], meas[ROV_SENSOR_NCH];
    rov_plant_actual_thrust(m, t, T);
    rov_plant_model_derivatives(m, m->z, T, dz);
    rov_plant_measured(m, meas);
    v->x_meas = meas[0];
    v->y_meas = meas[1];
    v->phi_meas = meas[2];
    v->xdot_meas = meas[3];
    v->ydot_meas = meas[4];
    v->phidot_meas = meas[5];
    v->x = m->z[0];
    v->y = m->z[1];
    v->phi = m->z[2];
    v->x_dot = m->z[3];
    v->y_dot = m->z[4];
    v->phi_dot = m->z[5];
    v->T1_actual = T[0];
    v->T2_actual = T[1];
    v->T3_actual = T[2];
    v->T4_actual = T[3];
    v->fault_active = m->par.fault_type != ROV_FAULT_NONE && m->par.fault_thruster != 0 &&
                      (m->fault_latched || t > m->par.fault_time);
    v->der_x = dz[0];
    v->der_y = dz[1];
    v->der_phi = dz[2];
    v->der_x_dot = dz[3];
    v->der_y_dot = dz[4];
    v->der_phi_dot = dz[5];
}

static const char *const state_names[ROV_PLANT_NZ] = {"x", "y", "phi", "x_dot", "y_dot", "phi_dot"};

static int plant_do_step(fmu_ctx *ctx, void *model, double t, double h, char *msg, size_t msg_len) {
    rov_plant *m = (rov_plant *)model;
    const int was_latched = m->fault_latched;
    m->t = t; /* the importer's communication point (checked by the layer) is the time base */
    /* a garbage step (h = 1e300) would run for ever: rov_plant_step refuses it with -2 before
     * anything changes (ROV_PLANT_MAX_SUBSTEPS, finding H1); its check, run again, says why */
    const int rc = rov_plant_step(m, h);
    if (rc == -2) {
        if (rov_plant_check_step(m, h, msg, msg_len) == 0) snprintf(msg, msg_len, "step h = %g s refused", h);
        return -1;
    }
    if (rc != 0) {
        /* rov_plant_step keeps the old state; name the culprit if eq. (1) already overflows there */
        double T[ROV_PLANT_NT], dz[ROV_PLANT_NZ];
        int i;
        rov_plant_actual_thrust(m, t, T);
        rov_plant_model_derivatives(m, m->z, T, dz);
        for (i = 0; i < ROV_PLANT_NZ && isfinite(dz[i]); i++) {}
        snprintf(msg, msg_len,
                 "the integration produced a non-finite state (%s%s%s); the state is kept at t = %.17g: "
                 "x = %g, y = %g, phi = %g, x_dot = %g, y_dot = %g, phi_dot = %g",
                 i < ROV_PLANT_NZ ? "der(" : "eq. (1) overflows within the step; check p1, p6, h_max",
                 i < ROV_PLANT_NZ ? state_names[i] : "", i < ROV_PLANT_NZ ? ") is not finite" : "", t, m->z[0],
                 m->z[1], m->z[2], m->z[3], m->z[4], m->z[5]);
        return -1;
    }
    if (!was_latched && m->fault_latched)
        fmu_log_event(ctx, "fault of thruster %d (type %d) in effect from t = %.17g s, T_pre = %g N",
                      m->par.fault_thruster, m->par.fault_type, m->par.fault_time, m->T_pre);
    return 0;
}

/* A plant block from an FMU state (possibly a file): everything rov_plant_step relies on. */
int ROVPlant_check_state(const void *model, char *msg, size_t msg_len) {
    const rov_plant *m = (const rov_plant *)model;
    int i;
    /* includes h_max >= ROV_PLANT_H_MAX_MIN, which bounds the sub-steps of a step */
    if (rov_plant_check_params(&m->par, msg, msg_len) != 0) return -1;
    for (i = 0; i < ROV_PLANT_NZ; i++) {
        if (!isfinite(m->z[i])) {
            snprintf(msg, msg_len, "state %s = %g is not finite", state_names[i], m->z[i]);
            return -1;
        }
    }
    for (i = 0; i < ROV_PLANT_NT; i++) {
        if (!isfinite(m->T_cmd[i])) {
            snprintf(msg, msg_len, "command T%d = %g is not finite", i + 1, m->T_cmd[i]);
            return -1;
        }
    }
    if (!isfinite(m->t) || !isfinite(m->T_pre) || (m->fault_latched != 0 && m->fault_latched != 1)) {
        snprintf(msg, msg_len, "time %g, T_pre %g or fault latch %d impossible", m->t, m->T_pre, m->fault_latched);
        return -1;
    }
    /* the sample index goes into the generator as a 64-bit integer: an integer in 0..2^53 */
    if (!isfinite(m->t_start) || !(m->sensor_k >= 0.0 && m->sensor_k <= ROV_SENSOR_MAX_INDEX) ||
        m->sensor_k != floor(m->sensor_k)) {
        snprintf(msg, msg_len, "sensor start time %g or sample index %g impossible", m->t_start, m->sensor_k);
        return -1;
    }
    for (i = 0; i < ROV_SENSOR_NCH; i++) {
        if (!isfinite(m->meas[i])) {
            snprintf(msg, msg_len, "held sensor sample %d = %g is not finite", i, m->meas[i]);
            return -1;
        }
    }
    if (rov_plant_check_current(m) != 0) {
        snprintf(msg, msg_len, "cached current constants do not belong to their current (%g, %g) m/s", m->cur.key[0],
                 m->cur.key[1]);
        return -1;
    }
    return 0;
}

/* ---- Model Exchange --------------------------------------------------------------------------- */

static void plant_get_states(const void *model, double *x) {
    const rov_plant *m = (const rov_plant *)model;
    for (int i = 0; i < ROV_PLANT_NZ; i++) x[i] = m->z[i];
}

static void plant_set_states(void *model, const double *x) {
    rov_plant *m = (rov_plant *)model;
    for (int i = 0; i < ROV_PLANT_NZ; i++) m->z[i] = x[i];
}

static int plant_derivatives(const void *model, double t, double *dx, char *msg, size_t msg_len) {
    const rov_plant *m = (const rov_plant *)model;
    double T[ROV_PLANT_NT];
    rov_plant_actual_thrust(m, t, T);
    rov_plant_model_derivatives(m, m->z, T, dx);
    for (int i = 0; i < ROV_PLANT_NZ; i++) {
        if (!isfinite(dx[i])) {
            snprintf(msg, msg_len, "der(%s) = %g is not finite", state_names[i], dx[i]);
            return -1;
        }
    }
    return 0;
}

/* Time events: the fault time (the importer stops there, we latch T_j(t_j^-) of eq. (12)) and,
 * with the sensor on, every sample instant t_k (the states there are z(t_k), sampled and held). */
static int plant_event_update(fmu_ctx *ctx, void *model, double t, double *t_next) {
    rov_plant *m = (rov_plant *)model;
    const int configured = m->par.fault_type != ROV_FAULT_NONE && m->par.fault_thruster != 0;
    const int was_latched = m->fault_latched;
    double t_sample = 0.0;
    const int has_sample = rov_plant_sensor_event(m, t, &t_sample);
    rov_plant_update_fault(m, t);
    if (!was_latched && m->fault_latched)
        fmu_log_event(ctx, "fault of thruster %d (type %d) in effect at t = %.17g s, T_pre = %g N",
                      m->par.fault_thruster, m->par.fault_type, t, m->T_pre);
    if (configured && !m->fault_latched) {
        *t_next = has_sample ? fmin(m->par.fault_time, t_sample) : m->par.fault_time;
        return 1;
    }
    if (has_sample) *t_next = t_sample;
    return has_sample;
}

const fmu_model FMU_MODEL_SYMBOL = {
    &ROVPlant_desc,
    sizeof(rov_plant),
    plant_check,
    plant_init,
    plant_inputs,
    plant_outputs,
    plant_do_step,
    plant_get_states,
    plant_set_states,
    NULL, /* nominals: 1 for every state (metres, radians and their rates are all O(1)) */
    plant_derivatives,
    plant_event_update,
};
