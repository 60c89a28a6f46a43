/*
 * A small fixed-step Co-Simulation master in C, the same source for every target (x86_64 and
 * aarch64 Linux, x86_64 Windows): it loads FMU binaries with dlopen / LoadLibrary, so a binary can
 * be run on its own platform (under wine or qemu-user) and its trajectory compared with the native
 * run.  Everything model-specific comes from a plain-text plan that tests/test_cross_platform.py
 * writes from the FMUs' modelDescription.xml and the scenario, so the driver knows no variable:
 *
 *   fmi 2|3                          FMI generation of every FMU in the plan
 *   step <h>  stop <t_end>
 *   fmu <name> <binary> <guid|token> <resource-uri|resource-path|->
 *   set <name> R|I|B <vr> <value>    before initialization (parameters, start values)
 *   link <src> <vr> <dst> <vr>       Real output -> Real input
 *   order <name> <name> ...          Gauss-Seidel stepping order (a source that already stepped in
 *                                    this macro step gives its new value)
 *   rec <name> R|I|B <vr>            a column of the output
 *
 *   cosim_driver <plan> <out.csv>    writes "t,<col>..." rows, %.17g, one per communication point
 *
 * Exit status 0 on success; 2 with the reason on stderr (and the FMU's error messages) otherwise.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifdef _WIN32
#include <windows.h>
typedef HMODULE lib_t;
static lib_t lib_open(const char *p) { return LoadLibraryA(p); }
static void *lib_sym(lib_t l, const char *s) { return (void *)GetProcAddress(l, s); }
#else
#include <dlfcn.h>
typedef void *lib_t;
static lib_t lib_open(const char *p) { return dlopen(p, RTLD_NOW | RTLD_LOCAL); }
static void *lib_sym(lib_t l, const char *s) { return dlsym(l, s); }
#endif

#include "fmi2FunctionTypes.h"
#include "fmi3FunctionTypes.h"

#define MAX_FMUS 4
#define MAX_ITEMS 512
#define LINE 4096

typedef struct {
    char name[64];
    lib_t lib;
    void *inst;
    /* FMI 2.0 */
    fmi2CallbackFunctions cb2;
    fmi2FreeInstanceTYPE *f2Free;
    fmi2SetRealTYPE *f2SetReal;
    fmi2GetRealTYPE *f2GetReal;
    fmi2SetIntegerTYPE *f2SetInteger;
    fmi2GetIntegerTYPE *f2GetInteger;
    fmi2SetBooleanTYPE *f2SetBoolean;
    fmi2GetBooleanTYPE *f2GetBoolean;
    fmi2DoStepTYPE *f2DoStep;
    fmi2TerminateTYPE *f2Terminate;
    /* FMI 3.0 */
    fmi3FreeInstanceTYPE *f3Free;
    fmi3SetFloat64TYPE *f3SetFloat64;
    fmi3GetFloat64TYPE *f3GetFloat64;
    fmi3SetInt32TYPE *f3SetInt32;
    fmi3GetInt32TYPE *f3GetInt32;
    fmi3SetBooleanTYPE *f3SetBoolean;
    fmi3GetBooleanTYPE *f3GetBoolean;
    fmi3DoStepTYPE *f3DoStep;
    fmi3TerminateTYPE *f3Terminate;
} fmu;

typedef struct {
    int fmu;
    char type; /* R I B */
    unsigned vr;
    double value;
} item;

typedef struct {
    int src, dst;
    unsigned src_vr, dst_vr;
} link_t;

static int fmi = 2;
static fmu fmus[MAX_FMUS];

static void die(const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "cosim_driver: ");
    vfprintf(stderr, fmt, ap);
    fprintf(stderr, "\n");
    va_end(ap);
    exit(2);
}

static void logger2(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                    fmi2String message, ...) {
    (void)env, (void)category;
    if (status >= fmi2Warning) fprintf(stderr, "[%s] %s\n", name, message); /* '%%' stays doubled */
}

static void logger3(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    (void)category;
    if (status >= fmi3Warning) fprintf(stderr, "[%s] %s\n", (const char *)env, message);
}

static void *need(fmu *f, const char *sym) {
    void *p = lib_sym(f->lib, sym);
    if (p == NULL) die("%s: the binary does not export %s", f->name, sym);
    return p;
}

static int find_fmu(int n, const char *name) {
    for (int i = 0; i < n; i++)
        if (strcmp(fmus[i].name, name) == 0) return i;
    die("unknown FMU name '%s' in the plan", name);
    return -1;
}

static void load(fmu *f, const char *binary, const char *guid, const char *res) {
    f->lib = lib_open(binary);
    if (f->lib == NULL) die("%s: cannot load %s", f->name, binary);
    if (fmi == 2) {
        fmi2InstantiateTYPE *inst = (fmi2InstantiateTYPE *)need(f, "fmi2Instantiate");
        f->f2Free = (fmi2FreeInstanceTYPE *)need(f, "fmi2FreeInstance");
        f->f2SetReal = (fmi2SetRealTYPE *)need(f, "fmi2SetReal");
        f->f2GetReal = (fmi2GetRealTYPE *)need(f, "fmi2GetReal");
        f->f2SetInteger = (fmi2SetIntegerTYPE *)need(f, "fmi2SetInteger");
        f->f2GetInteger = (fmi2GetIntegerTYPE *)need(f, "fmi2GetInteger");
        f->f2SetBoolean = (fmi2SetBooleanTYPE *)need(f, "fmi2SetBoolean");
        f->f2GetBoolean = (fmi2GetBooleanTYPE *)need(f, "fmi2GetBoolean");
        f->f2DoStep = (fmi2DoStepTYPE *)need(f, "fmi2DoStep");
        f->f2Terminate = (fmi2TerminateTYPE *)need(f, "fmi2Terminate");
        f->cb2.logger = (fmi2CallbackLogger)logger2;
        f->cb2.allocateMemory = calloc;
        f->cb2.freeMemory = free;
        f->inst = inst(f->name, fmi2CoSimulation, guid, strcmp(res, "-") == 0 ? NULL : res, &f->cb2, fmi2False,
                       fmi2False);
    } else {
        fmi3InstantiateCoSimulationTYPE *inst =
            (fmi3InstantiateCoSimulationTYPE *)need(f, "fmi3InstantiateCoSimulation");
        f->f3Free = (fmi3FreeInstanceTYPE *)need(f, "fmi3FreeInstance");
        f->f3SetFloat64 = (fmi3SetFloat64TYPE *)need(f, "fmi3SetFloat64");
        f->f3GetFloat64 = (fmi3GetFloat64TYPE *)need(f, "fmi3GetFloat64");
        f->f3SetInt32 = (fmi3SetInt32TYPE *)need(f, "fmi3SetInt32");
        f->f3GetInt32 = (fmi3GetInt32TYPE *)need(f, "fmi3GetInt32");
        f->f3SetBoolean = (fmi3SetBooleanTYPE *)need(f, "fmi3SetBoolean");
        f->f3GetBoolean = (fmi3GetBooleanTYPE *)need(f, "fmi3GetBoolean");
        f->f3DoStep = (fmi3DoStepTYPE *)need(f, "fmi3DoStep");
        f->f3Terminate = (fmi3TerminateTYPE *)need(f, "fmi3Terminate");
        f->inst = inst(f->name, guid, strcmp(res, "-") == 0 ? NULL : res, fmi3False, fmi3False, fmi3False,
                       fmi3False, NULL, 0, f->name, logger3, NULL);
    }
    if (f->inst == NULL) die("%s: instantiation failed", f->name);
}

static void ok(const fmu *f, int status, const char *what, double t) {
    if (status != 0) die("%s: %s returned status %d at t = %.17g", f->name, what, status, t);
}

static void set_item(const item *it, double t) {
    fmu *f = &fmus[it->fmu];
    if (fmi == 2) {
        fmi2ValueReference vr = it->vr;
        if (it->type == 'R') {
            fmi2Real v = it->value;
            ok(f, f->f2SetReal(f->inst, &vr, 1, &v), "fmi2SetReal", t);
        } else if (it->type == 'I') {
            fmi2Integer v = (fmi2Integer)it->value;
            ok(f, f->f2SetInteger(f->inst, &vr, 1, &v), "fmi2SetInteger", t);
        } else {
            fmi2Boolean v = it->value != 0.0;
            ok(f, f->f2SetBoolean(f->inst, &vr, 1, &v), "fmi2SetBoolean", t);
        }
    } else {
        fmi3ValueReference vr = it->vr;
        if (it->type == 'R') {
            fmi3Float64 v = it->value;
            ok(f, f->f3SetFloat64(f->inst, &vr, 1, &v, 1), "fmi3SetFloat64", t);
        } else if (it->type == 'I') {
            fmi3Int32 v = (fmi3Int32)it->value;
            ok(f, f->f3SetInt32(f->inst, &vr, 1, &v, 1), "fmi3SetInt32", t);
        } else {
            fmi3Boolean v = it->value != 0.0;
            ok(f, f->f3SetBoolean(f->inst, &vr, 1, &v, 1), "fmi3SetBoolean", t);
        }
    }
}

static double get_value(int k, char type, unsigned vr_u, double t) {
    fmu *f = &fmus[k];
    if (fmi == 2) {
        fmi2ValueReference vr = vr_u;
        if (type == 'R') {
            fmi2Real v;
            ok(f, f->f2GetReal(f->inst, &vr, 1, &v), "fmi2GetReal", t);
            return v;
        } else if (type == 'I') {
            fmi2Integer v;
            ok(f, f->f2GetInteger(f->inst, &vr, 1, &v), "fmi2GetInteger", t);
            return v;
        } else {
            fmi2Boolean v;
            ok(f, f->f2GetBoolean(f->inst, &vr, 1, &v), "fmi2GetBoolean", t);
            return v ? 1.0 : 0.0;
        }
    } else {
        fmi3ValueReference vr = vr_u;
        if (type == 'R') {
            fmi3Float64 v;
            ok(f, f->f3GetFloat64(f->inst, &vr, 1, &v, 1), "fmi3GetFloat64", t);
            return v;
        } else if (type == 'I') {
            fmi3Int32 v;
            ok(f, f->f3GetInt32(f->inst, &vr, 1, &v, 1), "fmi3GetInt32", t);
            return v;
        } else {
            fmi3Boolean v;
            ok(f, f->f3GetBoolean(f->inst, &vr, 1, &v, 1), "fmi3GetBoolean", t);
            return v ? 1.0 : 0.0;
        }
    }
}

/* Inputs of FMU k from its links' sources, as they are now. */
static void pull_inputs(int k, const link_t *links, int n_links, double t) {
    for (int i = 0; i < n_links; i++) {
        if (links[i].dst != k) continue;
        item it = {k, 'R', links[i].dst_vr, get_value(links[i].src, 'R', links[i].src_vr, t)};
        set_item(&it, t);
    }
}

static void init_fmu(fmu *f, double t0, double t_end) {
    if (fmi == 2) {
        fmi2SetupExperimentTYPE *setup = (fmi2SetupExperimentTYPE *)need(f, "fmi2SetupExperiment");
        fmi2EnterInitializationModeTYPE *enter =
            (fmi2EnterInitializationModeTYPE *)need(f, "fmi2EnterInitializationMode");
        ok(f, setup(f->inst, fmi2False, 0.0, t0, fmi2True, t_end), "fmi2SetupExperiment", t0);
        ok(f, enter(f->inst), "fmi2EnterInitializationMode", t0);
    } else {
        fmi3EnterInitializationModeTYPE *enter =
            (fmi3EnterInitializationModeTYPE *)need(f, "fmi3EnterInitializationMode");
        ok(f, enter(f->inst, fmi3False, 0.0, t0, fmi3True, t_end), "fmi3EnterInitializationMode", t0);
    }
}

static void exit_init(fmu *f, double t0) {
    if (fmi == 2)
        ok(f, ((fmi2ExitInitializationModeTYPE *)need(f, "fmi2ExitInitializationMode"))(f->inst),
           "fmi2ExitInitializationMode", t0);
    else
        ok(f, ((fmi3ExitInitializationModeTYPE *)need(f, "fmi3ExitInitializationMode"))(f->inst),
           "fmi3ExitInitializationMode", t0);
}

static void do_step(fmu *f, double t, double h) {
    if (fmi == 2) {
        ok(f, f->f2DoStep(f->inst, t, h, fmi2True), "fmi2DoStep", t);
    } else {
        fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;
        fmi3Float64 last = t;
        ok(f, f->f3DoStep(f->inst, t, h, fmi3True, &event, &terminate, &early, &last), "fmi3DoStep", t);
        if (terminate || early) die("%s: fmi3DoStep at t = %.17g asked to terminate or returned early", f->name, t);
    }
}

int main(int argc, char **argv) {
    static item sets[MAX_ITEMS], recs[MAX_ITEMS];
    static link_t links[MAX_ITEMS];
    int order[MAX_FMUS];
    int n_fmus = 0, n_sets = 0, n_recs = 0, n_links = 0, n_order = 0;
    double h = 0.0, t_end = 0.0, t0 = 0.0;
    char line[LINE];
    FILE *plan, *out;
    if (argc != 3) die("usage: cosim_driver <plan> <out.csv>");
    plan = fopen(argv[1], "r");
    if (plan == NULL) die("cannot open plan %s", argv[1]);
    while (fgets(line, sizeof line, plan) != NULL) {
        char kw[16], a[1024], b[1024], c[1024], d[1024], type;
        unsigned vr, vr2;
        double v;
        if (sscanf(line, "%15s", kw) != 1 || kw[0] == '#') continue;
        if (strcmp(kw, "fmi") == 0 && sscanf(line, "%*s %d", &fmi) == 1) {
            if (fmi != 2 && fmi != 3) die("fmi %d: only 2 and 3", fmi);
        } else if (strcmp(kw, "step") == 0 && sscanf(line, "%*s %lf", &h) == 1) {
        } else if (strcmp(kw, "stop") == 0 && sscanf(line, "%*s %lf", &t_end) == 1) {
        } else if (strcmp(kw, "fmu") == 0 && sscanf(line, "%*s %63s %1023s %1023s %1023s", a, b, c, d) == 4) {
            if (n_fmus == MAX_FMUS) die("too many FMUs");
            strcpy(fmus[n_fmus].name, a);
            load(&fmus[n_fmus], b, c, d);
            n_fmus++;
        } else if (strcmp(kw, "set") == 0 && sscanf(line, "%*s %1023s %c %u %lf", a, &type, &vr, &v) == 4) {
            if (n_sets == MAX_ITEMS) die("too many set lines");
            sets[n_sets++] = (item){find_fmu(n_fmus, a), type, vr, v};
        } else if (strcmp(kw, "rec") == 0 && sscanf(line, "%*s %1023s %c %u", a, &type, &vr) == 3) {
            if (n_recs == MAX_ITEMS) die("too many rec lines");
            recs[n_recs++] = (item){find_fmu(n_fmus, a), type, vr, 0.0};
        } else if (strcmp(kw, "link") == 0 && sscanf(line, "%*s %1023s %u %1023s %u", a, &vr, b, &vr2) == 4) {
            if (n_links == MAX_ITEMS) die("too many link lines");
            links[n_links++] = (link_t){find_fmu(n_fmus, a), find_fmu(n_fmus, b), vr, vr2};
        } else if (strcmp(kw, "order") == 0) {
            char *tok = strtok(line + 5, " \t\r\n");
            while (tok != NULL && n_order < MAX_FMUS) {
                order[n_order++] = find_fmu(n_fmus, tok);
                tok = strtok(NULL, " \t\r\n");
            }
        } else {
            die("cannot read plan line: %s", line);
        }
    }
    fclose(plan);
    if (!(h > 0.0) || !(t_end > 0.0) || n_order != n_fmus || n_fmus == 0) die("plan lacks step, stop or order");

    for (int i = 0; i < n_fmus; i++) init_fmu(&fmus[i], t0, t_end);
    for (int i = 0; i < n_sets; i++) set_item(&sets[i], t0);
    /* initial outputs reach the inputs before the first step, in stepping order */
    for (int i = 0; i < n_order; i++) pull_inputs(order[i], links, n_links, t0);
    for (int i = 0; i < n_order; i++) exit_init(&fmus[order[i]], t0);
    for (int i = 0; i < n_order; i++) pull_inputs(order[i], links, n_links, t0);

    out = fopen(argv[2], "w");
    if (out == NULL) die("cannot write %s", argv[2]);
    /* t = n*h from an integer counter: the same communication points on every platform */
    for (long n = 0;; n++) {
        const double t = t0 + (double)n * h;
        fprintf(out, "%.17g", t);
        for (int i = 0; i < n_recs; i++) fprintf(out, ",%.17g", get_value(recs[i].fmu, recs[i].type, recs[i].vr, t));
        fprintf(out, "\n");
        if (t + 0.5 * h > t_end) break;
        for (int i = 0; i < n_order; i++) {
            pull_inputs(order[i], links, n_links, t);
            do_step(&fmus[order[i]], t, h);
        }
    }
    fclose(out);
    for (int i = 0; i < n_fmus; i++) {
        fmu *f = &fmus[i];
        if (fmi == 2) {
            ok(f, f->f2Terminate(f->inst), "fmi2Terminate", t_end);
            f->f2Free(f->inst);
        } else {
            ok(f, f->f3Terminate(f->inst), "fmi3Terminate", t_end);
            f->f3Free(f->inst);
        }
    }
    return 0;
}
