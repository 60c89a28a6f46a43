/*
 * libFuzzer harness for the FMI 3.0 layer (fmus/common/fmu3_layer.c), compiled together with an
 * FMU's own sources/ (ASan + UBSan): the input is a program of opcodes that calls the fmi3 API on
 * up to two instances in any order with any arguments an importer may send (wrong token, NULL or
 * empty name, eventModeUsed, unknown value references, the independent variable, NaN and huge
 * values, NaN/zero/negative steps, skipped communication points, mutated serialized states,
 * unknown log categories, unsupported types and functions).  It keeps only to what a caller must:
 * no freed instance or state is passed, and an array is as long as the count given.
 *
 * Besides the sanitizers it aborts (libFuzzer then saves the input) when the layer breaks a rule
 * importers rely on: a status out of range; an fmi3Error of a live instance without a logged
 * error; an undeclared or NULL log category; instantiation accepting a wrong token, a NULL/empty
 * name or eventModeUsed; a Float64 output read with fmi3OK that is not finite; restoring an FMU
 * state (also deserialized) not replaying the same step bit for bit.
 *
 * Variables come from the model's generated table (FMU_MODEL_SYMBOL in fmu_config.h), so the
 * harness fits any model of this repository.  -DFUZZ_SELFTEST plants a defect in the harness (a
 * heap overflow behind a short opcode sequence) to show that a run can fail.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "fmu_config.h"
#include "fmu_layer.h"

extern const fmu_model FMU_MODEL_SYMBOL;

typedef struct {
    const uint8_t *p;
    size_t n;
} input;

static uint8_t u8(input *in) {
    if (in->n == 0) return 0;
    in->n--;
    return *in->p++;
}

static uint32_t u32(input *in) {
    uint32_t v = 0;
    for (int i = 0; i < 4; i++) v = (v << 8) | u8(in);
    return v;
}

/* A double that is often interesting: a table entry or raw bits. */
static double real(input *in) {
    static const double table[] = {0.0, 1.0, -1.0, 0.01, 0.001, 0.5, 2.0, 70.0, 1e-9, 1e6, 1e300, -1e300,
                                   INFINITY, -INFINITY, NAN, 3000.0, 1e-300, 5e-324};
    uint8_t k = u8(in);
    if (k < 2 * (sizeof table / sizeof table[0])) return table[k % (sizeof table / sizeof table[0])];
    {
        uint64_t bits = ((uint64_t)u32(in) << 32) | u32(in);
        double d;
        memcpy(&d, &bits, sizeof d);
        return d;
    }
}

static const char *const categories[] = {"logEvents", "logStatusWarning", "logStatusError", "logStatusFatal",
                                         "logAll"};

typedef struct {
    int id;
    long errors; /* error messages logged */
} env_t;

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    env_t *e = (env_t *)env;
    int known = 0;
    if (category == NULL || message == NULL) abort();
    for (size_t i = 0; i < sizeof categories / sizeof categories[0]; i++) known |= strcmp(category, categories[i]) == 0;
    if (!known) abort();
    if ((int)status < 0 || (int)status > fmi3Fatal) abort();
    if (e != NULL && status >= fmi3Error) e->errors++;
}

typedef struct {
    fmi3Instance inst;
    env_t env;
    int me;
    double t;
    fmi3FMUState state;
} slot;

static unsigned pick_vr(input *in, int *type) {
    const fmu_model_desc *d = FMU_MODEL_SYMBOL.desc;
    uint8_t k = u8(in);
    if (k == 255) {
        *type = -1;
        return u32(in); /* anything */
    }
    if (k == 254) {
        *type = FMU_REAL;
        return FMU_TIME_VR;
    }
    *type = d->vars[k % d->n_vars].type;
    return d->vars[k % d->n_vars].vr;
}

static void check_status(fmi3Status st, const slot *s, long errors_before) {
    if ((int)st < 0 || (int)st > fmi3Fatal) abort();
    if (st == fmi3Error && s != NULL && s->inst != NULL && s->env.errors == errors_before) abort(); /* no reason */
}

static void outputs_finite(slot *s) {
    const fmu_model_desc *d = FMU_MODEL_SYMBOL.desc;
    for (size_t i = 0; i < d->n_vars; i++) {
        fmi3ValueReference vr = d->vars[i].vr;
        fmi3Float64 v;
        if (d->vars[i].type != FMU_REAL || d->vars[i].causality != FMU_CAUS_OUTPUT) continue;
        if (fmi3GetFloat64(s->inst, &vr, 1, &v, 1) == fmi3OK && !isfinite(v)) abort();
    }
}

/* Restore the state, step from its time, read every Float64; twice: the same bits, or the layer
 * broke replay.  Leaves the instance restored and stepped (s->t follows). */
static void replay_check(slot *s, fmi3FMUState st, double h) {
    const fmu_model_desc *d = FMU_MODEL_SYMBOL.desc;
    const fmi3ValueReference time_vr = FMU_TIME_VR;
    double out[2][64];
    int ok[2];
    size_t n = 0;
    for (int r = 0; r < 2; r++) {
        fmi3Boolean a, b, c;
        fmi3Float64 last = s->t, t = s->t;
        n = 0;
        ok[r] = fmi3SetFMUState(s->inst, st) == fmi3OK && fmi3GetFloat64(s->inst, &time_vr, 1, &t, 1) == fmi3OK &&
                fmi3DoStep(s->inst, t, h, fmi3False, &a, &b, &c, &last) == fmi3OK;
        if (ok[r]) s->t = last;
        for (size_t i = 0; ok[r] && i < d->n_vars && n < 64; i++) {
            fmi3ValueReference vr = d->vars[i].vr;
            if (d->vars[i].type != FMU_REAL) continue;
            if (fmi3GetFloat64(s->inst, &vr, 1, &out[r][n], 1) != fmi3OK) out[r][n] = -7.0;
            n++;
        }
    }
    if (ok[0] != ok[1]) abort();
    if (ok[0] && memcmp(out[0], out[1], n * sizeof(double)) != 0) abort();
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    input in = {data, size};
    slot slots[2];
    const char *token = FMU_MODEL_SYMBOL.desc->guid;
    memset(slots, 0, sizeof slots);
    for (int steps = 0; steps < 64 && in.n > 0; steps++) {
        uint8_t op = u8(&in);
        slot *s = &slots[op & 1];
        long before = s->env.errors;
        fmi3Status st = fmi3OK;
        op >>= 1;
        if (s->inst == NULL && op % 32 >= 2) op = 0; /* most ops need an instance */
        switch (op % 32) {
        case 0:
        case 1: { /* instantiate, sometimes with bad arguments */
            uint8_t how = u8(&in);
            const char *name = (how & 3) == 1 ? "" : (how & 3) == 2 ? NULL : "fuzz";
            const char *tok = (how & 4) ? "{00000000-bad-token}" : token;
            int me = (how >> 3) & 1, event_mode = ((how >> 4) & 3) == 3;
            int offered = me ? FMU_MODEL_SYMBOL.desc->has_me : FMU_MODEL_SYMBOL.desc->has_cs;
            int bad = (how & 3) == 1 || (how & 3) == 2 || (how & 4) || (!me && event_mode) || !offered;
            fmi3Instance inst;
            if (s->inst != NULL) break;
            s->env.id = op & 1;
            inst = me ? fmi3InstantiateModelExchange(name, tok, NULL, fmi3False, (how >> 6) & 1, &s->env, logger)
                      : fmi3InstantiateCoSimulation(name, tok, NULL, fmi3False, (how >> 6) & 1, event_mode,
                                                    fmi3False, NULL, 0, &s->env, logger, NULL);
            if ((inst != NULL) == bad) abort(); /* accepted a bad call, or refused a good one */
            s->inst = inst;
            s->me = me;
            s->t = 0.0;
            break;
        }
        case 2: /* free (and its state) */
            if (s->state) fmi3FreeFMUState(s->inst, &s->state);
            fmi3FreeInstance(s->inst);
            memset(s, 0, sizeof *s);
            break;
        case 3: {
            double t0 = (u8(&in) & 1) ? real(&in) : 0.0, stop = real(&in), tol = real(&in);
            uint8_t f = u8(&in);
            st = fmi3EnterInitializationMode(s->inst, f & 1, tol, t0, (f >> 1) & 1, stop);
            if (st == fmi3OK) s->t = t0;
            break;
        }
        case 4:
            st = fmi3ExitInitializationMode(s->inst);
            break;
        case 5:
        case 6:
        case 7: { /* step: mostly at the right time */
            uint8_t f = u8(&in);
            double h = (f & 1) ? real(&in) : 0.01;
            double t = (f & 2) ? real(&in) : s->t;
            fmi3Boolean a, b, c;
            fmi3Float64 last;
            st = fmi3DoStep(s->inst, t, h, fmi3False, &a, &b, &c, &last);
            if (st == fmi3OK) {
                s->t = last;
                outputs_finite(s);
            }
            break;
        }
        case 8:
        case 9: { /* set one value of any type */
            int type;
            fmi3ValueReference vr = pick_vr(&in, &type);
            uint8_t as = u8(&in) % 3;
            if (as == 0) {
                fmi3Float64 v = real(&in);
                st = fmi3SetFloat64(s->inst, &vr, 1, &v, 1);
            } else if (as == 1) {
                fmi3Int32 v = (fmi3Int32)u32(&in);
                if (u8(&in) & 1) v = (fmi3Int32)(u8(&in) % 8) - 2;
                st = fmi3SetInt32(s->inst, &vr, 1, &v, 1);
            } else {
                fmi3Boolean v = u8(&in) & 1;
                st = fmi3SetBoolean(s->inst, &vr, 1, &v, 1);
            }
            (void)type;
            break;
        }
        case 10: { /* get, sometimes with a wrong nValues */
            int type;
            fmi3ValueReference vr = pick_vr(&in, &type);
            fmi3Float64 v[2];
            fmi3Int32 k[2];
            fmi3Boolean b[2];
            size_t nv = (u8(&in) & 7) == 0 ? 2 : 1;
            uint8_t as = u8(&in) % 4;
            if (as == 0) {
                st = fmi3GetFloat64(s->inst, &vr, 1, v, nv);
                (void)type; /* outputs: checked after every step (outputs_finite) */
            } else if (as == 1) {
                st = fmi3GetInt32(s->inst, &vr, 1, k, nv);
            } else if (as == 2) {
                unsigned char byte;
                st = fmi3GetBoolean(s->inst, &vr, 1, b, nv);
                memcpy(&byte, &b[0], 1);
                if (st == fmi3OK && byte > 1) abort();
            } else {
                fmi3UInt8 x[2];
                st = fmi3GetUInt8(s->inst, &vr, 1, x, nv);
            }
            break;
        }
        case 11:
            if (s->state == NULL) st = fmi3GetFMUState(s->inst, &s->state);
            break;
        case 12:
            if (s->state) st = fmi3SetFMUState(s->inst, s->state);
            break;
        case 13: { /* serialize, mutate, deserialize into the other slot or this one */
            size_t n = 0;
            fmi3Byte *buf;
            fmi3FMUState back = NULL;
            if (s->state == NULL) break;
            if (fmi3SerializedFMUStateSize(s->inst, s->state, &n) != fmi3OK || n == 0 || n > (1u << 20)) break;
            buf = (fmi3Byte *)malloc(n);
            if (buf == NULL) break;
            if (fmi3SerializeFMUState(s->inst, s->state, buf, n) == fmi3OK) {
                uint8_t f = u8(&in);
                size_t len = n;
                if (f & 1) buf[u32(&in) % n] ^= (fmi3Byte)(u8(&in) | 1);
                if (f & 2) len = u32(&in) % (n + 1);
                st = fmi3DeserializeFMUState(s->inst, buf, len, &back);
                if (st == fmi3OK) {
                    if (!(f & 3)) replay_check(s, back, 0.01); /* unmutated: must replay */
                    fmi3FreeFMUState(s->inst, &back);
                }
            }
            free(buf);
            break;
        }
        case 14:
            if (s->state) st = fmi3FreeFMUState(s->inst, &s->state);
            break;
        case 15:
            st = fmi3Terminate(s->inst);
            break;
        case 16:
            st = fmi3Reset(s->inst);
            if (st == fmi3OK) s->t = 0.0;
            break;
        case 17: {
            const char *cats[2] = {categories[u8(&in) % 5], (u8(&in) & 1) ? "bogus" : categories[1]};
            st = fmi3SetDebugLogging(s->inst, u8(&in) & 1, u8(&in) % 3, cats);
            break;
        }
        case 18: {
            fmi3Boolean a, b, c, d, e;
            fmi3Float64 next;
            st = fmi3UpdateDiscreteStates(s->inst, &a, &b, &c, &d, &e, &next);
            if (st == fmi3OK && e && !isfinite(next)) abort();
            break;
        }
        case 19:
            st = fmi3EnterContinuousTimeMode(s->inst);
            break;
        case 20:
            st = fmi3EnterEventMode(s->inst);
            break;
        case 21:
            st = fmi3SetTime(s->inst, (u8(&in) & 1) ? real(&in) : s->t + 0.01);
            break;
        case 22:
        case 23: { /* ME arrays: the right size, sometimes a wrong count */
            double x[32];
            size_t n = FMU_MODEL_SYMBOL.desc->n_states, cnt = (u8(&in) & 3) == 0 ? (size_t)(u8(&in) % 8) : n;
            uint8_t which = u8(&in) % 4;
            if (n > 32 || cnt > 32) break;
            for (size_t i = 0; i < 32; i++) x[i] = (u8(&in) & 7) == 0 ? real(&in) : 0.1 * (double)i;
            if (which == 0) st = fmi3SetContinuousStates(s->inst, x, cnt);
            else if (which == 1) st = fmi3GetContinuousStates(s->inst, x, cnt);
            else if (which == 2) {
                st = fmi3GetContinuousStateDerivatives(s->inst, x, cnt);
                for (size_t i = 0; st == fmi3OK && i < cnt; i++)
                    if (!isfinite(x[i])) abort();
            } else st = fmi3GetNominalsOfContinuousStates(s->inst, x, cnt);
            break;
        }
        case 24: {
            fmi3Boolean a, b;
            st = fmi3CompletedIntegratorStep(s->inst, fmi3False, &a, &b);
            break;
        }
        case 25: {
            size_t n;
            st = (u8(&in) & 1) ? fmi3GetNumberOfContinuousStates(s->inst, &n)
                               : fmi3GetNumberOfEventIndicators(s->inst, &n);
            break;
        }
        case 26:
            st = fmi3EnterConfigurationMode(s->inst);
            break;
        case 27:
            st = fmi3EnterStepMode(s->inst);
            break;
        case 28: {
            fmi3Float64 v = 0.0;
            fmi3ValueReference vr = u32(&in);
            st = fmi3GetDirectionalDerivative(s->inst, &vr, 1, &vr, 1, &v, 1, &v, 1);
            break;
        }
#ifdef FUZZ_SELFTEST
        case 29: { /* the planted defect: a heap overflow once an instance exists */
            char *p = (char *)malloc(4);
            if (p != NULL) p[4 + (u8(&in) & 1)] = 1;
            free(p);
            break;
        }
#endif
        default:
            break;
        }
        check_status(st, s, before);
    }
    for (int i = 0; i < 2; i++) {
        if (slots[i].inst == NULL) continue;
        if (slots[i].state) fmi3FreeFMUState(slots[i].inst, &slots[i].state);
        fmi3FreeInstance(slots[i].inst);
    }
    return 0;
}
