/*
 * Glue shared by the two ROV models' FMUs (fmus/ROVPlant/plant_fmu.c, fmus/ROVController/
 * controller_fmu.c); the FMI layer itself (fmu_layer.*) does not use it.
 *
 * Both FMUs expose the model of eq. (1)-(2) under the same names (DESIGN.md section 4): p1 ... p9,
 * Vcx, Vcy, d_a, T_max, the plant as its true parameters, the controller as its nominal ones.  Both
 * cores name the fields of their parameter structs the same way, yet stay independent modules
 * (neither includes the other), so the one copy is a macro over any such pair of structs.
 */
#ifndef ROV_GLUE_H
#define ROV_GLUE_H

/* par->p1 = v->p1, ..., par->T_max = v->T_max: the parameters of eq. (1)-(2) from the generated
 * <Model>_vars v into a core's parameter struct par. */
#define ROV_GLUE_COPY_MODEL_PARAMS(par, v)                                                         \
    do {                                                                                           \
        (par)->p1 = (v)->p1;                                                                       \
        (par)->p2 = (v)->p2;                                                                       \
        (par)->p3 = (v)->p3;                                                                       \
        (par)->p4 = (v)->p4;                                                                       \
        (par)->p5 = (v)->p5;                                                                       \
        (par)->p6 = (v)->p6;                                                                       \
        (par)->p7 = (v)->p7;                                                                       \
        (par)->p8 = (v)->p8;                                                                       \
        (par)->p9 = (v)->p9;                                                                       \
        (par)->Vcx = (v)->Vcx;                                                                     \
        (par)->Vcy = (v)->Vcy;                                                                     \
        (par)->d_a = (v)->d_a;                                                                     \
        (par)->T_max = (v)->T_max;                                                                 \
    } while (0)

#endif
