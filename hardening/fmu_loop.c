/*
 * fmu_loop: a small FMI 2.0 Co-Simulation master in C that dlopens FMU binaries and runs a
 * fixed-step loop, for the hardening checks that need no Python in the process:
 *   - closed loop of plant and controller for 10^6 steps with the resident set size measured,
 *   - several independent copies of the loop stepped from threads at once, compared bit for bit
 *     with the same copies run one after the other,
 *   - instantiate/free cycles, and all of it against ASan/UBSan/TSan builds of the FMUs.
 * Generic: which FMUs, which value references to connect and to set come from the command line
 * (hardening/loop.py computes them from the modelDescription files).
 *
 *   fmu_loop --fmu SO GUID RESOURCE_URI ...        FMU 0, 1, ... (stepped in this order: Gauss-Seidel)
 *            --connect A:VR:B:VR ...               Real output VR of FMU A -> Real input VR of FMU B
 *            --set COPY:FMU:TYPE:VR=VALUE ...      before initialisation; COPY a number or '*',
 *                                                  TYPE r, i or b
 *            --record FMU:VR ...                   Real values hashed after every step
 *            --steps N --dt H --copies K [--threads] [--cycles N] [--rss-every N]
 *
 * Output (stdout), one fact a line: "copy K hash H t T" per copy and mode, "rss_kb step N KB",
 * "threads identical" or "threads DIFFER", "cycles N ok".  Exit 1 on any FMU error.
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <errno.h>
#include <inttypes.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fmi2Functions.h"

#define MAX_FMU 4
#define MAX_CONN 32
#define MAX_SET 64
#define MAX_COPY 8
#define MAX_OUT 64

typedef struct {
    const char *so, *guid, *resources;
    void *dl;
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter_init;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2TerminateTYPE *terminate;
    fmi2GetRealTYPE *get_real;
    fmi2SetRealTYPE *set_real;
    fmi2SetIntegerTYPE *set_integer;
    fmi2SetBooleanTYPE *set_boolean;
    fmi2DoStepTYPE *do_step;
} fmu_lib;

typedef struct {
    int from, to;
    fmi2ValueReference vr_out, vr_in;
} connection;

typedef struct {
    int copy; /* -1: all */
    int fmu;
    char type;
    fmi2ValueReference vr;
    double value;
} setting;

typedef struct {
    int fmu;
    fmi2ValueReference vr;
} recorded;

typedef struct {
    int n_fmu, n_conn, n_set, n_rec;
    recorded rec[MAX_OUT];
    fmu_lib fmu[MAX_FMU];
    connection conn[MAX_CONN];
    setting set[MAX_SET];
    long steps, cycles, rss_every;
    double dt;
    int copies, threads;
} config;

typedef struct {
    const config *cfg;
    int copy;
    uint64_t hash;
    double t_end;
    double last[MAX_OUT]; /* recorded values at the end */
    int failed;
    char why[256];
} run_result;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    (void)env;
    if (status < fmi2Warning)
        return; /* only problems: keep the long runs quiet */
    char buf[1024];
    va_list ap;
    va_start(ap, message);
    vsnprintf(buf, sizeof buf, message ? message : "(null)", ap);
    va_end(ap);
    fprintf(stderr, "fmu_loop: [%s] %s (%s): %s\n", category ? category : "?", name ? name : "?",
            status == fmi2Warning ? "warning" : "error", buf);
}

static const fmi2CallbackFunctions k_callbacks = {logger, calloc, free, NULL, NULL};

static long rss_kb(void)
{
    FILE *f = fopen("/proc/self/statm", "r");
    long size = 0, resident = 0;
    if (f == NULL)
        return -1;
    if (fscanf(f, "%ld %ld", &size, &resident) != 2)
        resident = -1;
    fclose(f);
    return resident < 0 ? -1 : resident * (sysconf(_SC_PAGESIZE) / 1024);
}

static uint64_t fnv1a(uint64_t h, const void *p, size_t n)
{
    const unsigned char *b = p;
    for (size_t i = 0; i < n; i++) {
        h ^= b[i];
        h *= 1099511628211ull;
    }
    return h;
}

static void *sym(fmu_lib *f, const char *name)
{
    void *p = dlsym(f->dl, name);
    if (p == NULL) {
        fprintf(stderr, "fmu_loop: %s does not export %s\n", f->so, name);
        exit(2);
    }
    return p;
}

static void load(fmu_lib *f)
{
    /* RTLD_LOCAL: two FMUs exporting the same fmi2* names must not bind to each other */
    f->dl = dlopen(f->so, RTLD_NOW | RTLD_LOCAL);
    if (f->dl == NULL) {
        fprintf(stderr, "fmu_loop: cannot load %s: %s\n", f->so, dlerror());
        exit(2);
    }
    f->instantiate = (fmi2InstantiateTYPE *)sym(f, "fmi2Instantiate");
    f->free_instance = (fmi2FreeInstanceTYPE *)sym(f, "fmi2FreeInstance");
    f->setup = (fmi2SetupExperimentTYPE *)sym(f, "fmi2SetupExperiment");
    f->enter_init = (fmi2EnterInitializationModeTYPE *)sym(f, "fmi2EnterInitializationMode");
    f->exit_init = (fmi2ExitInitializationModeTYPE *)sym(f, "fmi2ExitInitializationMode");
    f->terminate = (fmi2TerminateTYPE *)sym(f, "fmi2Terminate");
    f->get_real = (fmi2GetRealTYPE *)sym(f, "fmi2GetReal");
    f->set_real = (fmi2SetRealTYPE *)sym(f, "fmi2SetReal");
    f->set_integer = (fmi2SetIntegerTYPE *)sym(f, "fmi2SetInteger");
    f->set_boolean = (fmi2SetBooleanTYPE *)sym(f, "fmi2SetBoolean");
    f->do_step = (fmi2DoStepTYPE *)sym(f, "fmi2DoStep");
}

#define CHECK(res, call, what, ...)                                                                \
    do {                                                                                           \
        fmi2Status st_ = (call);                                                                   \
        if (st_ > fmi2Warning) {                                                                   \
            snprintf((res)->why, sizeof (res)->why, what " returned status %d", __VA_ARGS__, (int)st_); \
            (res)->failed = 1;                                                                     \
            goto out;                                                                              \
        }                                                                                          \
    } while (0)

/* One copy of the loop: its own instance of every FMU. */
static void run_copy(run_result *res, long steps, int report_rss)
{
    const config *cfg = res->cfg;
    fmi2Component c[MAX_FMU] = {0};
    char name[32];
    uint64_t h = 1469598103934665603ull;
    long k = 0;
    for (int i = 0; i < cfg->n_fmu; i++) {
        const fmu_lib *f = &cfg->fmu[i];
        snprintf(name, sizeof name, "copy%d_fmu%d", res->copy, i);
        c[i] = f->instantiate(name, fmi2CoSimulation, f->guid, f->resources, &k_callbacks, fmi2False, fmi2False);
        if (c[i] == NULL) {
            snprintf(res->why, sizeof res->why, "fmi2Instantiate of FMU %d returned NULL", i);
            res->failed = 1;
            goto out;
        }
        CHECK(res, f->setup(c[i], fmi2False, 0.0, 0.0, fmi2False, 0.0), "fmi2SetupExperiment of FMU %d", i);
        CHECK(res, f->enter_init(c[i]), "fmi2EnterInitializationMode of FMU %d", i);
        for (int s = 0; s < cfg->n_set; s++) {
            const setting *st = &cfg->set[s];
            if (st->fmu != i || (st->copy >= 0 && st->copy != res->copy))
                continue;
            fmi2Integer iv = (fmi2Integer)st->value;
            if (st->type == 'r')
                CHECK(res, f->set_real(c[i], &st->vr, 1, &st->value), "fmi2SetReal vr %u", st->vr);
            else if (st->type == 'i')
                CHECK(res, f->set_integer(c[i], &st->vr, 1, &iv), "fmi2SetInteger vr %u", st->vr);
            else
                CHECK(res, f->set_boolean(c[i], &st->vr, 1, &iv), "fmi2SetBoolean vr %u", st->vr);
        }
    }
    for (int i = 0; i < cfg->n_fmu; i++)
        CHECK(res, cfg->fmu[i].exit_init(c[i]), "fmi2ExitInitializationMode of FMU %d", i);
    if (report_rss)
        printf("rss_kb step 0 %ld\n", rss_kb());
    for (k = 0; k < steps; k++) {
        double t = (double)k * cfg->dt; /* from the counter: no drift */
        for (int i = 0; i < cfg->n_fmu; i++) {
            /* Gauss-Seidel in the given order: inputs of FMU i from the latest outputs */
            for (int j = 0; j < cfg->n_conn; j++) {
                const connection *cn = &cfg->conn[j];
                if (cn->to != i)
                    continue;
                double v;
                CHECK(res, cfg->fmu[cn->from].get_real(c[cn->from], &cn->vr_out, 1, &v), "fmi2GetReal vr %u of FMU %d",
                      cn->vr_out, cn->from);
                h = fnv1a(h, &v, sizeof v);
                CHECK(res, cfg->fmu[i].set_real(c[i], &cn->vr_in, 1, &v), "fmi2SetReal vr %u of FMU %d at t=%g",
                      cn->vr_in, i, t);
            }
            CHECK(res, cfg->fmu[i].do_step(c[i], t, cfg->dt, fmi2True), "fmi2DoStep of FMU %d at t=%.17g", i, t);
        }
        for (int j = 0; j < cfg->n_rec; j++) {
            const recorded *rc = &cfg->rec[j];
            CHECK(res, cfg->fmu[rc->fmu].get_real(c[rc->fmu], &rc->vr, 1, &res->last[j]), "fmi2GetReal vr %u", rc->vr);
            h = fnv1a(h, &res->last[j], sizeof(double));
        }
        if (report_rss && cfg->rss_every > 0 && (k + 1) % cfg->rss_every == 0) {
            printf("rss_kb step %ld %ld\n", k + 1, rss_kb());
            fflush(stdout);
        }
    }
    for (int i = 0; i < cfg->n_fmu; i++)
        CHECK(res, cfg->fmu[i].terminate(c[i]), "fmi2Terminate of FMU %d", i);
out:
    res->hash = h;
    res->t_end = (double)k * cfg->dt;
    for (int i = 0; i < cfg->n_fmu; i++)
        if (c[i] != NULL)
            cfg->fmu[i].free_instance(c[i]);
}

static void *thread_main(void *arg)
{
    run_result *res = arg;
    run_copy(res, res->cfg->steps, 0);
    return NULL;
}

static int parse_args(int argc, char **argv, config *cfg)
{
    cfg->steps = 1000;
    cfg->dt = 0.01;
    cfg->copies = 1;
    for (int a = 1; a < argc; a++) {
        const char *o = argv[a];
        int more = argc - a - 1;
        if (strcmp(o, "--fmu") == 0 && more >= 3 && cfg->n_fmu < MAX_FMU) {
            fmu_lib *f = &cfg->fmu[cfg->n_fmu++];
            f->so = argv[++a];
            f->guid = argv[++a];
            f->resources = argv[++a];
        } else if (strcmp(o, "--connect") == 0 && more >= 1 && cfg->n_conn < MAX_CONN) {
            connection *cn = &cfg->conn[cfg->n_conn++];
            if (sscanf(argv[++a], "%d:%u:%d:%u", &cn->from, &cn->vr_out, &cn->to, &cn->vr_in) != 4)
                return -1;
        } else if (strcmp(o, "--set") == 0 && more >= 1 && cfg->n_set < MAX_SET) {
            setting *st = &cfg->set[cfg->n_set++];
            const char *s = argv[++a];
            if (s[0] == '*') {
                st->copy = -1;
                s++;
            } else {
                st->copy = (int)strtol(s, (char **)&s, 10);
            }
            if (sscanf(s, ":%d:%c:%u=%lf", &st->fmu, &st->type, &st->vr, &st->value) != 4 ||
                strchr("rib", st->type) == NULL)
                return -1;
        } else if (strcmp(o, "--record") == 0 && more >= 1 && cfg->n_rec < MAX_OUT) {
            recorded *rc = &cfg->rec[cfg->n_rec++];
            if (sscanf(argv[++a], "%d:%u", &rc->fmu, &rc->vr) != 2 || rc->fmu < 0 || rc->fmu >= MAX_FMU)
                return -1;
        } else if (strcmp(o, "--steps") == 0 && more >= 1) {
            cfg->steps = atol(argv[++a]);
        } else if (strcmp(o, "--dt") == 0 && more >= 1) {
            cfg->dt = atof(argv[++a]);
        } else if (strcmp(o, "--copies") == 0 && more >= 1) {
            cfg->copies = atoi(argv[++a]);
        } else if (strcmp(o, "--threads") == 0) {
            cfg->threads = 1;
        } else if (strcmp(o, "--cycles") == 0 && more >= 1) {
            cfg->cycles = atol(argv[++a]);
        } else if (strcmp(o, "--rss-every") == 0 && more >= 1) {
            cfg->rss_every = atol(argv[++a]);
        } else {
            fprintf(stderr, "fmu_loop: bad argument %s\n", o);
            return -1;
        }
    }
    if (cfg->n_fmu == 0 || cfg->copies < 1 || cfg->copies > MAX_COPY || !(cfg->dt > 0) || cfg->steps < 0)
        return -1;
    for (int j = 0; j < cfg->n_conn; j++)
        if (cfg->conn[j].from >= cfg->n_fmu || cfg->conn[j].to >= cfg->n_fmu || cfg->conn[j].from < 0 ||
            cfg->conn[j].to < 0)
            return -1;
    for (int j = 0; j < cfg->n_rec; j++)
        if (cfg->rec[j].fmu >= cfg->n_fmu)
            return -1;
    for (int s = 0; s < cfg->n_set; s++)
        if (cfg->set[s].fmu < 0 || cfg->set[s].fmu >= cfg->n_fmu)
            return -1;
    return 0;
}

int main(int argc, char **argv)
{
    static config cfg; /* read-only once parsed; shared by the threads */
    if (parse_args(argc, argv, &cfg) != 0) {
        fprintf(stderr, "usage: see the comment at the top of hardening/fmu_loop.c\n");
        return 2;
    }
    for (int i = 0; i < cfg.n_fmu; i++)
        load(&cfg.fmu[i]);

    /* instantiate/free cycles (for leak checkers): every FMU, set up and initialised */
    for (long n = 0; n < cfg.cycles; n++) {
        run_result r;
        memset(&r, 0, sizeof r);
        r.cfg = &cfg;
        run_copy(&r, 0, 0);
        if (r.failed) {
            fprintf(stderr, "fmu_loop: cycle %ld: %s\n", n, r.why);
            return 1;
        }
    }
    if (cfg.cycles > 0)
        printf("cycles %ld ok\n", cfg.cycles);

    run_result solo[MAX_COPY], par[MAX_COPY];
    int failed = 0;
    for (int k = 0; k < cfg.copies; k++) {
        memset(&solo[k], 0, sizeof solo[k]);
        solo[k].cfg = &cfg;
        solo[k].copy = k;
        run_copy(&solo[k], cfg.steps, k == 0 && !cfg.threads);
        printf("copy %d solo hash %016" PRIx64 " t %.17g\n", k, solo[k].hash, solo[k].t_end);
        for (int j = 0; j < cfg.n_rec; j++)
            printf("copy %d final %d:%u %.17g\n", k, cfg.rec[j].fmu, cfg.rec[j].vr, solo[k].last[j]);
        if (solo[k].failed) {
            fprintf(stderr, "fmu_loop: copy %d: %s\n", k, solo[k].why);
            failed = 1;
        }
    }
    if (cfg.threads && !failed) {
        pthread_t th[MAX_COPY];
        for (int k = 0; k < cfg.copies; k++) {
            memset(&par[k], 0, sizeof par[k]);
            par[k].cfg = &cfg;
            par[k].copy = k;
            int e = pthread_create(&th[k], NULL, thread_main, &par[k]);
            if (e != 0) {
                fprintf(stderr, "fmu_loop: pthread_create: %s\n", strerror(e));
                return 2;
            }
        }
        int same = 1;
        for (int k = 0; k < cfg.copies; k++) {
            pthread_join(th[k], NULL);
            printf("copy %d threaded hash %016" PRIx64 " t %.17g\n", k, par[k].hash, par[k].t_end);
            if (par[k].failed) {
                fprintf(stderr, "fmu_loop: threaded copy %d: %s\n", k, par[k].why);
                failed = 1;
            }
            same = same && par[k].hash == solo[k].hash && par[k].t_end == solo[k].t_end;
        }
        printf("threads %s\n", same ? "identical" : "DIFFER");
        if (!same)
            failed = 1;
    }
    for (int i = 0; i < cfg.n_fmu; i++)
        dlclose(cfg.fmu[i].dl);
    return failed;
}
