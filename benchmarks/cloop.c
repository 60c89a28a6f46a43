/*
 * The limit for benchmarks/bench.py: a C program that loads the same FMUs' shared libraries with
 * dlopen and runs the co-simulation loop with direct fmi2 calls, recording into a preallocated
 * buffer.  No interpreter, no marshalling: what is left is the FMUs' own cost plus the fmi2 calls.
 *
 * usage: cloop SPEC STEP N_STEPS REPEATS
 * SPEC is a text file written by bench.py, one item per line:
 *   fmu  SO_PATH MODEL_IDENTIFIER GUID RESOURCE_URI     (instantiated in this order, index 0, 1, ..)
 *   real FMU VR VALUE                                     (set before initialisation)
 *   conn SRC_FMU SRC_VR DST_FMU DST_VR                    (Real outputs to Real inputs)
 *   rec  FMU VR                                           (recorded Real output)
 *   order I J ...                                         (Gauss-Seidel stepping order)
 * Prints "us_per_step=<best of REPEATS> last=<the last recorded row, %.17g, comma-separated>".
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2Functions.h"

#define MAX_FMU 8
#define MAX_ITEMS 256

typedef struct {
    void *dl;
    char path[1024], id[256], guid[256], uri[1024];
    fmi2Component c;
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter_init;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2TerminateTYPE *terminate;
    fmi2DoStepTYPE *do_step;
    fmi2GetRealTYPE *get_real;
    fmi2SetRealTYPE *set_real;
    /* inputs of this FMU: input k := out value at conn_src[k] */
    size_t n_in;
    fmi2ValueReference in_vr[MAX_ITEMS];
    size_t in_src[MAX_ITEMS];
    /* outputs read after its step into val[out_off + k] */
    size_t n_out;
    fmi2ValueReference out_vr[MAX_ITEMS];
    size_t out_off;
} fmu_t;

typedef struct {
    size_t n_fmu;
    fmu_t fmu[MAX_FMU];
    size_t n_par;
    size_t par_fmu[MAX_ITEMS];
    fmi2ValueReference par_vr[MAX_ITEMS];
    double par_val[MAX_ITEMS];
    size_t n_conn;
    size_t conn[MAX_ITEMS][4];
    size_t n_rec;
    size_t rec[MAX_ITEMS][2];
    size_t order[MAX_FMU];
    size_t n_order;
} spec_t;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    (void)env;
    if (status == fmi2OK) return;
    va_list ap;
    va_start(ap, message);
    fprintf(stderr, "[%s %s] ", name ? name : "?", category ? category : "?");
    vfprintf(stderr, message, ap);
    fputc('\n', stderr);
    va_end(ap);
}

static void *sym(fmu_t *f, const char *name)
{
    void *p = dlsym(f->dl, name);
    if (!p) {
        fprintf(stderr, "cloop: %s lacks %s\n", f->path, name);
        exit(1);
    }
    return p;
}

static size_t out_slot(fmu_t *f, fmi2ValueReference vr)
{
    for (size_t k = 0; k < f->n_out; k++)
        if (f->out_vr[k] == vr) return k;
    if (f->n_out == MAX_ITEMS) { fprintf(stderr, "cloop: too many outputs\n"); exit(1); }
    f->out_vr[f->n_out] = vr;
    return f->n_out++;
}

static int read_spec(const char *file, spec_t *s)
{
    FILE *fp = fopen(file, "r");
    if (!fp) { perror(file); return -1; }
    char line[4096];
    while (fgets(line, sizeof line, fp)) {
        char kw[16];
        if (sscanf(line, "%15s", kw) != 1) continue;
        if (!strcmp(kw, "fmu") && s->n_fmu < MAX_FMU) {
            fmu_t *f = &s->fmu[s->n_fmu++];
            if (sscanf(line, "fmu %1023s %255s %255s %1023s", f->path, f->id, f->guid, f->uri) != 4)
                goto bad;
        } else if (!strcmp(kw, "real") && s->n_par < MAX_ITEMS) {
            size_t i = s->n_par++;
            if (sscanf(line, "real %zu %u %lf", &s->par_fmu[i], &s->par_vr[i], &s->par_val[i]) != 3)
                goto bad;
        } else if (!strcmp(kw, "conn") && s->n_conn < MAX_ITEMS) {
            size_t *c = s->conn[s->n_conn++];
            if (sscanf(line, "conn %zu %zu %zu %zu", &c[0], &c[1], &c[2], &c[3]) != 4) goto bad;
        } else if (!strcmp(kw, "rec") && s->n_rec < MAX_ITEMS) {
            size_t *r = s->rec[s->n_rec++];
            if (sscanf(line, "rec %zu %zu", &r[0], &r[1]) != 2) goto bad;
        } else if (!strcmp(kw, "order")) {
            char *p = line + 5, *end;
            for (;;) {
                unsigned long v = strtoul(p, &end, 10);
                if (end == p || s->n_order == MAX_FMU) break;
                s->order[s->n_order++] = (size_t)v;
                p = end;
            }
        } else {
            goto bad;
        }
    }
    fclose(fp);
    return 0;
bad:
    fprintf(stderr, "cloop: bad spec line: %s", line);
    fclose(fp);
    return -1;
}

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

#define CHECK(call) do { if ((call) > fmi2Warning) { fprintf(stderr, "cloop: %s failed\n", #call); exit(1); } } while (0)

int main(int argc, char **argv)
{
    if (argc != 5) { fprintf(stderr, "usage: cloop SPEC STEP N_STEPS REPEATS\n"); return 2; }
    static spec_t s;
    if (read_spec(argv[1], &s)) return 2;
    const double h = atof(argv[2]);
    const long n_steps = atol(argv[3]);
    const int repeats = atoi(argv[4]);
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};

    for (size_t k = 0; k < s.n_fmu; k++) {
        fmu_t *f = &s.fmu[k];
        f->dl = dlopen(f->path, RTLD_NOW | RTLD_LOCAL);
        if (!f->dl) { fprintf(stderr, "cloop: %s\n", dlerror()); return 1; }
        f->instantiate = (fmi2InstantiateTYPE *)sym(f, "fmi2Instantiate");
        f->free_instance = (fmi2FreeInstanceTYPE *)sym(f, "fmi2FreeInstance");
        f->setup = (fmi2SetupExperimentTYPE *)sym(f, "fmi2SetupExperiment");
        f->enter_init = (fmi2EnterInitializationModeTYPE *)sym(f, "fmi2EnterInitializationMode");
        f->exit_init = (fmi2ExitInitializationModeTYPE *)sym(f, "fmi2ExitInitializationMode");
        f->terminate = (fmi2TerminateTYPE *)sym(f, "fmi2Terminate");
        f->do_step = (fmi2DoStepTYPE *)sym(f, "fmi2DoStep");
        f->get_real = (fmi2GetRealTYPE *)sym(f, "fmi2GetReal");
        f->set_real = (fmi2SetRealTYPE *)sym(f, "fmi2SetReal");
    }
    /* value vector layout: the outputs each FMU must provide (connection sources, recorded) */
    for (size_t i = 0; i < s.n_conn; i++) out_slot(&s.fmu[s.conn[i][0]], (fmi2ValueReference)s.conn[i][1]);
    for (size_t i = 0; i < s.n_rec; i++) out_slot(&s.fmu[s.rec[i][0]], (fmi2ValueReference)s.rec[i][1]);
    size_t n_val = 0;
    for (size_t k = 0; k < s.n_fmu; k++) { s.fmu[k].out_off = n_val; n_val += s.fmu[k].n_out; }
    for (size_t i = 0; i < s.n_conn; i++) {
        fmu_t *src = &s.fmu[s.conn[i][0]], *dst = &s.fmu[s.conn[i][2]];
        dst->in_vr[dst->n_in] = (fmi2ValueReference)s.conn[i][3];
        dst->in_src[dst->n_in++] = src->out_off + out_slot(src, (fmi2ValueReference)s.conn[i][1]);
    }
    size_t rec_src[MAX_ITEMS];
    for (size_t i = 0; i < s.n_rec; i++)
        rec_src[i] = s.fmu[s.rec[i][0]].out_off + out_slot(&s.fmu[s.rec[i][0]], (fmi2ValueReference)s.rec[i][1]);

    double *val = calloc(n_val + 1, sizeof *val);
    double *buf = malloc((size_t)n_steps * (s.n_rec + 1) * sizeof *buf);
    double in[MAX_ITEMS];
    if (!val || !buf) { fprintf(stderr, "cloop: out of memory\n"); return 1; }
    double best = 1e300;

    for (int rep = 0; rep < repeats; rep++) {
        for (size_t k = 0; k < s.n_fmu; k++) {
            fmu_t *f = &s.fmu[k];
            f->c = f->instantiate(f->id, fmi2CoSimulation, f->guid, f->uri, &cb, fmi2False, fmi2False);
            if (!f->c) { fprintf(stderr, "cloop: fmi2Instantiate of %s failed\n", f->id); return 1; }
            CHECK(f->setup(f->c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
        }
        for (size_t i = 0; i < s.n_par; i++)
            CHECK(s.fmu[s.par_fmu[i]].set_real(s.fmu[s.par_fmu[i]].c, &s.par_vr[i], 1, &s.par_val[i]));
        for (size_t k = 0; k < s.n_fmu; k++) CHECK(s.fmu[k].enter_init(s.fmu[k].c));
        for (size_t k = 0; k < s.n_fmu; k++) CHECK(s.fmu[k].exit_init(s.fmu[k].c));
        for (size_t k = 0; k < s.n_fmu; k++)
            if (s.fmu[k].n_out) CHECK(s.fmu[k].get_real(s.fmu[k].c, s.fmu[k].out_vr, s.fmu[k].n_out, val + s.fmu[k].out_off));

        const double t_start = now();
        double *row = buf;
        for (long n = 0; n < n_steps; n++) {
            const double t = (double)n * h;
            for (size_t o = 0; o < s.n_order; o++) {
                fmu_t *f = &s.fmu[s.order[o]];
                if (f->n_in) {
                    for (size_t i = 0; i < f->n_in; i++) in[i] = val[f->in_src[i]];
                    CHECK(f->set_real(f->c, f->in_vr, f->n_in, in));
                }
                CHECK(f->do_step(f->c, t, h, fmi2True));
                if (f->n_out) CHECK(f->get_real(f->c, f->out_vr, f->n_out, val + f->out_off));
            }
            for (size_t j = 0; j < s.n_rec; j++) row[j] = val[rec_src[j]];
            row += s.n_rec;
        }
        const double us = (now() - t_start) / (double)n_steps * 1e6;
        if (us < best) best = us;
        for (size_t k = 0; k < s.n_fmu; k++) {
            s.fmu[k].terminate(s.fmu[k].c);
            s.fmu[k].free_instance(s.fmu[k].c);
        }
    }
    printf("us_per_step=%.6f last=", best);
    for (size_t j = 0; j < s.n_rec; j++)
        printf("%s%.17g", j ? "," : "", buf[(size_t)(n_steps - 1) * s.n_rec + j]);
    printf("\n");
    free(val);
    free(buf);
    return 0;
}
