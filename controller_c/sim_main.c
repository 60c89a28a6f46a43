/*
 * Closed-loop harness: plant_c/rov_plant.c + controller_c/rov_controller.c stepped together in
 * the co-simulation exchange schemes an FMI master uses (Gauss-Seidel: controller first on the
 * fresh measurement; Jacobi: both on the outputs of the previous communication point).  For
 * design, tuning and fault campaigns: thousands of 150 s runs a minute, no FMI involved.
 *
 *   cc -O2 -std=c99 -Iplant_c -Icontroller_c controller_c/sim_main.c controller_c/rov_controller.c \
 *      plant_c/rov_plant.c -lm -o /tmp/rov_sim
 *   /tmp/rov_sim h=0.01 scheme=jacobi pert=1 ft=2 ftype=1 fval=2000 [csv=trace.csv] [name=value..]
 *
 * pert=+-1: p1..p9 off by 10 % with alternating signs (uniform=1: all the same sign); seed=N:
 * random parameters within +-10 % and a current up to 0.2 m/s from any direction; vc=, vcdir=
 * [deg] override the current.
 *
 * Prints one line of name=value figures (see print_summary).
 */
#include "rov_controller.h"
#include "rov_plant.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

typedef struct {
    double h, t_end, ft_time, fval, ftau;
    int jacobi, pert, seed, ft, ftype, uniform;
    double vc_mag, vc_dir; /* < 0: from seed / default */
    const char *csv;
} options;

/* xorshift64*: reproducible random parameter sets from a seed, no libc rand() state */
static double urand(uint64_t *s)
{
    *s ^= *s >> 12;
    *s ^= *s << 25;
    *s ^= *s >> 27;
    return (double)((*s * 2685821657736338717ULL) >> 11) / 9007199254740992.0;
}

static int set_ctrl(rov_ctrl_params *cp, const char *name, double v)
{
    struct {
        const char *n;
        double *p;
    } tab[] = {
        {"lambda1", &cp->lambda[0]}, {"lambda2", &cp->lambda[1]}, {"lambda3", &cp->lambda[2]},
        {"rho1", &cp->rho[0]}, {"rho2", &cp->rho[1]}, {"rho3", &cp->rho[2]},
        {"width1", &cp->width[0]}, {"width2", &cp->width[1]}, {"width3", &cp->width[2]},
        {"rho_obs1", &cp->rho_obs[0]}, {"rho_obs2", &cp->rho_obs[1]},
        {"rho_obs3", &cp->rho_obs[2]}, {"obs_omega", &cp->obs_omega},
        {"s_threshold1", &cp->s_threshold[0]}, {"s_threshold2", &cp->s_threshold[1]},
        {"s_threshold3", &cp->s_threshold[2]}, {"t_arm", &cp->t_arm},
        {"iso_window_min", &cp->iso_window_min}, {"iso_window_max", &cp->iso_window_max},
        {"iso_confidence_min", &cp->iso_confidence_min}, {"T_redundant", &cp->T_redundant},
        {"h_obs_max", &cp->h_obs_max}, {"h_comm_max", &cp->h_comm_max}};
    size_t i;
    for (i = 0; i < sizeof tab / sizeof tab[0]; ++i)
        if (strcmp(tab[i].n, name) == 0) {
            *tab[i].p = v;
            return 0;
        }
    if (strcmp(name, "fdi") == 0) {
        cp->fdi_enabled = (int)v;
        return 0;
    }
    if (strcmp(name, "reconfig") == 0) {
        cp->reconfig_enabled = (int)v;
        return 0;
    }
    if (strcmp(name, "redundant") == 0) {
        cp->redundant_thruster = (int)v;
        return 0;
    }
    return -1;
}

int main(int argc, char **argv)
{
    options o = {0.01, 150.0, 70.0, 2000.0, 5.0, 0, 1, -1, 0, 1, 0, -1.0, 0.0, NULL};
    rov_ctrl_params cp;
    rov_plant_params pp;
    rov_plant *plant = malloc(sizeof *plant);
    rov_ctrl *ctrl = malloc(sizeof *ctrl);
    double *p_true[9];
    char msg[256];
    FILE *csv = NULL;
    int i, k;
    long n, nsteps;
    const double zd[3] = {1.0, 1.0, 30.0 * M_PI / 180.0};
    /* figures */
    double pre_err[3] = {0, 0, 0}, post_err[3] = {0, 0, 0}, late_err[3] = {0, 0, 0};
    double e_max[3] = {0, 0, 0}, e_max_sliding[3] = {0, 0, 0}, s_env[3] = {0, 0, 0};
    double T_abs_max = 0.0, T_out[4];
    double t_armed = -1.0, post_int = 0.0;
    /* true lumped uncertainty d = z_v_dot(true) - z_v_dot(nominal model, same state and thrust):
     * what the observer's disturbance term has to cover; its size and rate after arming back the
     * detection threshold (controller_c/README.md) */
    rov_plant_params pn;
    double d_prev[3] = {0, 0, 0}, d_max[3] = {0, 0, 0}, ddot_max[3] = {0, 0, 0};
    int have_d = 0;
    double dhat_max[3] = {0, 0, 0}; /* |d_hat| over the whole fault-free part, reaching included */

    if (!plant || !ctrl)
        return 2;
    rov_ctrl_default_params(&cp);
    rov_plant_default_params(&pp);
    for (i = 1; i < argc; ++i) {
        char name[64];
        const char *eq = strchr(argv[i], '=');
        double v;
        if (!eq || (size_t)(eq - argv[i]) >= sizeof name) {
            fprintf(stderr, "bad argument %s\n", argv[i]);
            return 2;
        }
        memcpy(name, argv[i], (size_t)(eq - argv[i]));
        name[eq - argv[i]] = '\0';
        if (strcmp(name, "csv") == 0) {
            o.csv = eq + 1;
            continue;
        }
        if (strcmp(name, "scheme") == 0) {
            o.jacobi = strcmp(eq + 1, "jacobi") == 0;
            continue;
        }
        v = atof(eq + 1);
        if (strcmp(name, "h") == 0) o.h = v;
        else if (strcmp(name, "tend") == 0) o.t_end = v;
        else if (strcmp(name, "pert") == 0) o.pert = (int)v;
        else if (strcmp(name, "seed") == 0) o.seed = (int)v;
        else if (strcmp(name, "uniform") == 0) o.uniform = (int)v;
        else if (strcmp(name, "ft") == 0) o.ft = (int)v;
        else if (strcmp(name, "ftype") == 0) o.ftype = (int)v;
        else if (strcmp(name, "fval") == 0) o.fval = v;
        else if (strcmp(name, "ftau") == 0) o.ftau = v;
        else if (strcmp(name, "ftime") == 0) o.ft_time = v;
        else if (strcmp(name, "vc") == 0) o.vc_mag = v;
        else if (strcmp(name, "vcdir") == 0) o.vc_dir = v * M_PI / 180.0;
        else if (set_ctrl(&cp, name, v) != 0) {
            fprintf(stderr, "unknown option %s\n", name);
            return 2;
        }
    }

    /* the "true" plant: nominal +-10 % (alternating signs, or random from a seed) */
    p_true[0] = &pp.p1; p_true[1] = &pp.p2; p_true[2] = &pp.p3; p_true[3] = &pp.p4;
    p_true[4] = &pp.p5; p_true[5] = &pp.p6; p_true[6] = &pp.p7; p_true[7] = &pp.p8;
    p_true[8] = &pp.p9;
    if (o.seed >= 0) {
        uint64_t s = 0x9E3779B97F4A7C15ULL ^ (uint64_t)(o.seed + 1) * 0xBF58476D1CE4E5B9ULL;
        double mag, dir;
        for (k = 0; k < 10; ++k)
            (void)urand(&s);
        for (k = 0; k < 9; ++k)
            *p_true[k] *= 1.0 + 0.2 * (urand(&s) - 0.5);
        mag = 0.2 * sqrt(urand(&s));
        dir = 2.0 * M_PI * urand(&s);
        pp.Vcx = mag * cos(dir);
        pp.Vcy = mag * sin(dir);
    } else if (o.pert != 0) {
        for (k = 0; k < 9; ++k)
            *p_true[k] *= 1.0 + 0.1 * o.pert * ((k % 2 == 0 || o.uniform) ? 1.0 : -1.0);
    }
    if (o.vc_mag >= 0.0) {
        pp.Vcx = o.vc_mag * cos(o.vc_dir);
        pp.Vcy = o.vc_mag * sin(o.vc_dir);
    }
    if (o.ft > 0) {
        pp.fault_thruster = o.ft;
        pp.fault_type = o.ftype;
        pp.fault_time = o.ft_time;
        pp.fault_value = o.fval;
        pp.fault_tau = o.ftau;
    }
    if (rov_plant_check_params(&pp, msg, sizeof msg) != 0) {
        fprintf(stderr, "plant: %s\n", msg);
        return 2;
    }
    if (rov_ctrl_check_params(&cp, msg, sizeof msg) != 0) {
        fprintf(stderr, "controller: %s\n", msg);
        return 2;
    }
    if (o.csv) {
        csv = fopen(o.csv, "w");
        if (!csv)
            return 2;
        fprintf(csv, "t,x,y,phi,x_dot,y_dot,phi_dot,xi1,xi2,xi3,s1,s2,s3,T1,T2,T3,T4,"
                     "T1_act,T2_act,T3_act,T4_act,d1,d2,d3,detected,thruster,estimate,conf\n");
    }

    rov_plant_default_params(&pn);
    pn.Vcx = cp.Vcx;
    pn.Vcy = cp.Vcy;
    rov_plant_init(plant, &pp, 0.0);
    rov_ctrl_init(ctrl, &cp, 0.0, plant->z, zd);
    for (i = 0; i < 4; ++i)
        T_out[i] = ctrl->T[i];
    nsteps = lround(o.t_end / o.h);
    for (n = 0; n < nsteps; ++n) {
        const double t = n * o.h;
        double zp[3], e[3];
        for (i = 0; i < 3; ++i)
            zp[i] = plant->z[i];
        if (rov_ctrl_step(ctrl, t, o.h, zp, zd) != 0) {
            fprintf(stderr, "controller step failed at t=%g\n", t);
            return 1;
        }
        /* Gauss-Seidel: the plant gets the command just computed; Jacobi: the previous one */
        for (i = 0; i < 4; ++i) {
            plant->T_cmd[i] = o.jacobi ? T_out[i] : ctrl->T[i];
            T_out[i] = ctrl->T[i];
            if (fabs(ctrl->T[i]) > T_abs_max)
                T_abs_max = fabs(ctrl->T[i]);
        }
        {
            const double err[3] = {fabs(zp[0] - zd[0]), fabs(zp[1] - zd[1]),
                                   fabs(zp[2] - zd[2]) * 180.0 / M_PI};
            for (i = 0; i < 3; ++i) {
                e[i] = fabs(plant->z[3 + i] - ctrl->xi[i]);
                if (e[i] > e_max[i]) e_max[i] = e[i];
                if (t >= 40.0 && t <= o.ft_time && err[i] > pre_err[i]) pre_err[i] = err[i];
                if (t >= o.ft_time && err[i] > post_err[i]) post_err[i] = err[i];
                if (t >= 100.0 && err[i] > late_err[i]) late_err[i] = err[i];
            }
            if (t >= o.ft_time)
                post_int += o.h * (hypot(err[0], err[1]) + err[2] * M_PI / 180.0);
            if (ctrl->armed && t_armed < 0.0) t_armed = t;
            if (o.ft == 0 || t < o.ft_time)
                for (i = 0; i < 3; ++i)
                    if (fabs(ctrl->d_hat[i]) > dhat_max[i]) dhat_max[i] = fabs(ctrl->d_hat[i]);
            if (o.ft == 0 || t < o.ft_time) {
                double Ta[4], dzt[6], dzn[6], d[3];
                rov_plant_actual_thrust(plant, t, Ta);
                rov_plant_derivatives(&pp, plant->z, Ta, dzt);
                rov_plant_derivatives(&pn, plant->z, Ta, dzn);
                for (i = 0; i < 3; ++i) {
                    d[i] = dzt[3 + i] - dzn[3 + i];
                    if (ctrl->armed) {
                        if (fabs(d[i]) > d_max[i]) d_max[i] = fabs(d[i]);
                        if (have_d && fabs(d[i] - d_prev[i]) / o.h > ddot_max[i])
                            ddot_max[i] = fabs(d[i] - d_prev[i]) / o.h;
                    }
                    d_prev[i] = d[i];
                }
                have_d = ctrl->armed;
            }
            if (ctrl->armed && (o.ft == 0 || t < o.ft_time))
                for (i = 0; i < 3; ++i) {
                    if (fabs(ctrl->s[i]) > s_env[i]) s_env[i] = fabs(ctrl->s[i]);
                    if (e[i] > e_max_sliding[i]) e_max_sliding[i] = e[i];
                }
        }
        if (csv && (n % (long)lround(0.01 / o.h > 1 ? 0.01 / o.h : 1) == 0)) {
            double Ta[4];
            rov_plant_actual_thrust(plant, t, Ta);
            fprintf(csv, "%.4f", t);
            for (i = 0; i < 6; ++i) fprintf(csv, ",%.6g", plant->z[i]);
            for (i = 0; i < 3; ++i) fprintf(csv, ",%.6g", ctrl->xi[i]);
            for (i = 0; i < 3; ++i) fprintf(csv, ",%.6g", ctrl->s[i]);
            for (i = 0; i < 4; ++i) fprintf(csv, ",%.6g", plant->T_cmd[i]);
            for (i = 0; i < 4; ++i) fprintf(csv, ",%.6g", Ta[i]);
            for (i = 0; i < 3; ++i) fprintf(csv, ",%.6g", ctrl->d_hat[i]);
            fprintf(csv, ",%d,%d,%.6g,%.4f\n", ctrl->fault_detected, ctrl->fault_thruster,
                    ctrl->fault_estimate, ctrl->isolation_confidence);
        }
        if (rov_plant_step(plant, o.h) != 0) {
            fprintf(stderr, "plant step failed at t=%g\n", t);
            return 1;
        }
    }
    if (csv)
        fclose(csv);
    printf("pre_dx=%.3e pre_dy=%.3e pre_dphi_deg=%.3e post_dx=%.3e post_dy=%.3e "
           "post_dphi_deg=%.3e late_dx=%.3e late_dy=%.3e late_dphi_deg=%.3e post_iae=%.4f "
           "t_detect=%.4f t_isolate=%.4f thruster=%d conf=%.4f estimate=%.1f "
           "Tmax_cmd=%.1f e1=%.3e e2=%.3e e3=%.3e es1=%.3e es2=%.3e es3=%.3e "
           "s_env1=%.3e s_env2=%.3e s_env3=%.3e t_armed=%.3f d1=%.3e d2=%.3e d3=%.3e "
           "ddot1=%.3e ddot2=%.3e ddot3=%.3e dhat1=%.3e dhat2=%.3e dhat3=%.3e\n",
           pre_err[0], pre_err[1], pre_err[2], post_err[0], post_err[1], post_err[2],
           late_err[0], late_err[1], late_err[2], post_int, ctrl->t_detect, ctrl->t_isolate,
           ctrl->fault_thruster, ctrl->isolation_confidence, ctrl->fault_estimate, T_abs_max,
           e_max[0], e_max[1], e_max[2], e_max_sliding[0], e_max_sliding[1], e_max_sliding[2],
           s_env[0], s_env[1], s_env[2], t_armed, d_max[0], d_max[1], d_max[2], ddot_max[0],
           ddot_max[1], ddot_max[2], dhat_max[0], dhat_max[1], dhat_max[2]);
    free(plant);
    free(ctrl);
    return 0;
}
