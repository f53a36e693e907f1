/*
 * The co-simulation master's closed loop (cosim/host/loop.py) over FMI 3.0 co-simulation
 * FMUs, in C, with no Python in its process: the paper's scenario cases from a text file.
 *
 *   fmi3_loop_host CASES LIBRARY TOKEN RESOURCES [LIBRARY TOKEN RESOURCES ...]
 *
 * Each LIBRARY TOKEN RESOURCES names an FMU, numbered from 0 in the order given: its
 * binary (dlopen, or LoadLibrary: built with mingw-w64 the host runs under wine), its
 * instantiationToken and the path of its resources folder with a trailing separator.
 * CASES is a file of words separated by white space (tests/test_fmi3_windows.py writes
 * it from the scenarios of cosim/paper/scenarios.py); a Float64 is written as the 16 hex
 * digits of its IEEE 754 bits, so that no decimal conversion of either C library enters:
 *
 *   case NAME START STOP T_PLANT T_Y NTICKS RATIO    a new case (the schedule's values)
 *   plant FMU | controller FMU                        the instance the next words are of
 *   set TYPE VR N VALUE...                            set before initialization (TYPE
 *                                                     Float64, Int32, Int64 or Boolean;
 *                                                     an array with its N values)
 *   outputs N (TYPE VR INDEX SIZE)...                 values recorded: the plant's
 *                                                     outputs, the controller's diagnostics
 *                                                     (INDEX of an array of SIZE values)
 *   input VR                                          the plant's input u
 *   measure N (POSITION VR)...                        the controller's inputs, each the
 *                                                     plant output at POSITION of outputs
 *   commands VR N                                     the controller's array U[1..N]
 *   open VALUE...                                     no controller: u over each tick
 *   run                                               run the case
 *
 * A run does what cosim.host.fmi3.run_cosim3 does, call for call: instantiate the plant
 * (eventModeUsed false), set, initialize over [START, STOP], then the controller (the
 * same); per tick k (t = START + k T_PLANT): at k mod RATIO = 0 set the measurements,
 * step the controller from t by T_Y and read U and its diagnostics; set u =
 * U[(k mod RATIO) N / RATIO] (or the open-loop value), step the plant from t by T_PLANT,
 * read its outputs; any status worse than fmi3Warning fails (a get or set: not fmi3OK).
 * It prints "case NAME", then NTICKS + 1 lines of the hex bits of the time, u (NaN at the
 * last), the plant outputs, U and the diagnostics (the columns of cosim/host/loop.py).
 * Prints "OK, N cases" last.
 *
 * Exit status: 0 OK, 1 usage, load or case file error, 2 an FMU call failed.
 */
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

#define FUNCTIONS(X) \
    X(fmi3InstantiateCoSimulation) X(fmi3FreeInstance) X(fmi3EnterInitializationMode) \
    X(fmi3ExitInitializationMode) X(fmi3Terminate) X(fmi3DoStep) \
    X(fmi3GetFloat64) X(fmi3SetFloat64) X(fmi3GetInt32) X(fmi3SetInt32) \
    X(fmi3GetInt64) X(fmi3SetInt64) X(fmi3GetBoolean) X(fmi3SetBoolean)

#include "fmi3_load.h"     /* Api and load(): LoadLibrary or dlopen */

#define MAX_FMUS 8
#define MAX_SETS 64
#define MAX_VALUES 64
#define MAX_OUTPUTS 32
#define WORD 256

typedef enum { T_FLOAT64, T_INT32, T_INT64, T_BOOLEAN } Type;

typedef struct {
    Type type;
    fmi3ValueReference vr;
    size_t n;
    double values[MAX_VALUES];      /* an integer or Boolean as a double: exact below 2^53 */
} Set;

typedef struct {
    Type type;
    fmi3ValueReference vr;
    size_t index, size;
} Output;

typedef struct {
    const char *token, *resources;
    Api api;
} Fmu;

/* One instance's part of a case. */
typedef struct {
    int fmu;                        /* -1: none */
    Set sets[MAX_SETS];
    size_t nsets;
    Output outputs[MAX_OUTPUTS];
    size_t noutputs;
} Part;

typedef struct {
    char name[WORD];
    double start, stop, T_plant, T_y;
    long nticks, ratio;
    Part plant, controller;
    fmi3ValueReference u_vr, U_vr;
    size_t nU, nmeasure, measure_at[MAX_OUTPUTS];
    fmi3ValueReference measure_vr[MAX_OUTPUTS];
    double *open;                   /* NTICKS values, or NULL */
} Case;

typedef struct {
    char last[2048];
} Log;

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                   fmi3String message) {
    (void)status;
    (void)category;
    snprintf(((Log *)env)->last, sizeof ((Log *)env)->last, "%s", message ? message : "");
}

/* -- the case file -------------------------------------------------------------------- */

static FILE *cases;

static int word(char *out) {
    return fscanf(cases, "%255s", out) == 1;
}

static int bad(const char *what, const char *got) {
    printf("case file: %s, got '%s'\n", what, got);
    return 1;
}

static int number(long *out, const char *what) {
    char w[WORD], *end;
    if (!word(w)) return bad(what, "(end of file)");
    *out = strtol(w, &end, 10);
    return *end ? bad(what, w) : 0;
}

static int bits(double *out, const char *what) {
    char w[WORD], *end;
    uint64_t u;
    if (!word(w)) return bad(what, "(end of file)");
    u = (uint64_t)strtoull(w, &end, 16);
    if (*end || strlen(w) != 16) return bad(what, w);
    memcpy(out, &u, sizeof *out);
    return 0;
}

static const char *type_names[] = {"Float64", "Int32", "Int64", "Boolean"};

static int type(Type *out) {
    char w[WORD];
    if (!word(w)) return bad("a type", "(end of file)");
    for (int i = 0; i < 4; i++)
        if (strcmp(w, type_names[i]) == 0) {
            *out = (Type)i;
            return 0;
        }
    return bad("a type (Float64, Int32, Int64, Boolean)", w);
}

static int count(size_t *out, size_t most, const char *what) {
    long n;
    if (number(&n, what)) return 1;
    if (n < 1 || (size_t)n > most) return bad(what, "a count out of range");
    *out = (size_t)n;
    return 0;
}

static int read_set(Part *p) {
    Set *s;
    long vr;
    if (p->nsets == MAX_SETS) return bad("at most 64 sets", "another");
    s = &p->sets[p->nsets++];
    if (type(&s->type) || number(&vr, "a value reference")
        || count(&s->n, MAX_VALUES, "a number of values")) return 1;
    s->vr = (fmi3ValueReference)vr;
    for (size_t i = 0; i < s->n; i++) {
        long v;
        if (s->type == T_FLOAT64 ? bits(&s->values[i], "a Float64's 16 hex digits")
                               : number(&v, "an integer")) return 1;
        if (s->type != T_FLOAT64) s->values[i] = (double)v;
    }
    return 0;
}

static int read_outputs(Part *p) {
    if (count(&p->noutputs, MAX_OUTPUTS, "a number of outputs")) return 1;
    for (size_t i = 0; i < p->noutputs; i++) {
        Output *o = &p->outputs[i];
        long vr, index, size;
        if (type(&o->type) || number(&vr, "a value reference") || number(&index, "an index")
            || number(&size, "a size")) return 1;
        if (index < 0 || size < 1 || index >= size || size > MAX_VALUES)
            return bad("an index below a size of at most 64", "out of range");
        o->vr = (fmi3ValueReference)vr;
        o->index = (size_t)index;
        o->size = (size_t)size;
    }
    return 0;
}

/* Reads one case up to its "run"; 0 with the case, -1 at the end of the file, 1 an error. */
static int read_case(Case *c, int nfmus) {
    char w[WORD];
    Part *part = NULL;
    long fmu;
    memset(c, 0, sizeof *c);
    c->plant.fmu = c->controller.fmu = -1;
    if (!word(w)) return -1;
    if (strcmp(w, "case") != 0) return bad("'case'", w);
    if (!word(c->name) || bits(&c->start, "START") || bits(&c->stop, "STOP")
        || bits(&c->T_plant, "T_PLANT") || bits(&c->T_y, "T_Y")
        || number(&c->nticks, "NTICKS") || number(&c->ratio, "RATIO")) return 1;
    if (c->nticks < 1 || c->ratio < 1) return bad("NTICKS and RATIO at least 1", c->name);
    while (word(w)) {
        if (strcmp(w, "run") == 0) {
            if (c->plant.fmu < 0 || (c->controller.fmu < 0) == (c->open == NULL))
                return bad("a plant and either a controller or an open-loop input", c->name);
            return 0;
        } else if (strcmp(w, "plant") == 0 || strcmp(w, "controller") == 0) {
            part = w[0] == 'p' ? &c->plant : &c->controller;
            if (number(&fmu, "an FMU number")) return 1;
            if (fmu < 0 || fmu >= nfmus) return bad("the number of an FMU given", w);
            part->fmu = (int)fmu;
        } else if (strcmp(w, "set") == 0 || strcmp(w, "outputs") == 0) {
            if (!part) return bad("plant or controller before set and outputs", w);
            if (w[0] == 's' ? read_set(part) : read_outputs(part)) return 1;
        } else if (strcmp(w, "input") == 0) {
            long vr;
            if (number(&vr, "a value reference")) return 1;
            c->u_vr = (fmi3ValueReference)vr;
        } else if (strcmp(w, "measure") == 0) {
            if (count(&c->nmeasure, MAX_OUTPUTS, "a number of measurements")) return 1;
            for (size_t i = 0; i < c->nmeasure; i++) {
                long at, vr;
                if (number(&at, "a position") || number(&vr, "a value reference")) return 1;
                if (at < 0 || at >= MAX_OUTPUTS) return bad("a position of an output", w);
                c->measure_at[i] = (size_t)at;
                c->measure_vr[i] = (fmi3ValueReference)vr;
            }
        } else if (strcmp(w, "commands") == 0) {
            long vr;
            if (number(&vr, "a value reference") || count(&c->nU, MAX_VALUES, "N")) return 1;
            c->U_vr = (fmi3ValueReference)vr;
        } else if (strcmp(w, "open") == 0) {
            c->open = (double *)malloc((size_t)c->nticks * sizeof *c->open);
            if (!c->open) return bad("memory", w);
            for (long k = 0; k < c->nticks; k++)
                if (bits(&c->open[k], "an open-loop input")) return 1;
        } else {
            return bad("case, plant, controller, set, outputs, input, measure, commands, "
                       "open or run", w);
        }
    }
    return bad("'run' at the end of a case", c->name);
}

/* -- the run -------------------------------------------------------------------------- */

typedef struct {
    const Api *f;
    fmi3Instance c;
    const char *name;
    Log log;
} Instance;

static int failed(const Instance *in, const char *call, double t) {
    printf("FAIL %s: %s at t = %.17g s: %s\n", in->name, call, t, in->log.last);
    return 2;
}

static int set(const Instance *in, const Set *s, double t) {
    fmi3Float64 x[MAX_VALUES];
    fmi3Int32 i32[MAX_VALUES];
    fmi3Int64 i64[MAX_VALUES];
    fmi3Boolean b[MAX_VALUES];
    fmi3Status status = fmi3Error;
    for (size_t i = 0; i < s->n; i++) {
        x[i] = s->values[i];
        i32[i] = (fmi3Int32)s->values[i];
        i64[i] = (fmi3Int64)s->values[i];
        b[i] = s->values[i] != 0.0;
    }
    switch (s->type) {
    case T_FLOAT64: status = in->f->fmi3SetFloat64(in->c, &s->vr, 1, x, s->n); break;
    case T_INT32: status = in->f->fmi3SetInt32(in->c, &s->vr, 1, i32, s->n); break;
    case T_INT64: status = in->f->fmi3SetInt64(in->c, &s->vr, 1, i64, s->n); break;
    case T_BOOLEAN: status = in->f->fmi3SetBoolean(in->c, &s->vr, 1, b, s->n); break;
    }
    if (status > fmi3Warning) {
        char call[32];
        snprintf(call, sizeof call, "fmi3Set%s", type_names[s->type]);
        return failed(in, call, t);
    }
    return 0;
}

/* The part's outputs as doubles, into out; 0 or 2. */
static int get(const Instance *in, const Part *p, double *out, double t) {
    for (size_t i = 0; i < p->noutputs; i++) {
        const Output *o = &p->outputs[i];
        fmi3Float64 x[MAX_VALUES];
        fmi3Int32 i32[MAX_VALUES];
        fmi3Int64 i64[MAX_VALUES];
        fmi3Boolean b[MAX_VALUES];
        fmi3Status status = fmi3Error;
        switch (o->type) {
        case T_FLOAT64: status = in->f->fmi3GetFloat64(in->c, &o->vr, 1, x, o->size);
            out[i] = x[o->index]; break;
        case T_INT32: status = in->f->fmi3GetInt32(in->c, &o->vr, 1, i32, o->size);
            out[i] = (double)i32[o->index]; break;
        case T_INT64: status = in->f->fmi3GetInt64(in->c, &o->vr, 1, i64, o->size);
            out[i] = (double)i64[o->index]; break;
        case T_BOOLEAN: status = in->f->fmi3GetBoolean(in->c, &o->vr, 1, b, o->size);
            out[i] = b[o->index] ? 1.0 : 0.0; break;
        }
        if (status != fmi3OK) {
            char call[32];
            snprintf(call, sizeof call, "fmi3Get%s", type_names[o->type]);
            return failed(in, call, t);
        }
    }
    return 0;
}

static int start(Instance *in, const Fmu *fmu, const Part *p, const Case *c, const char *name) {
    in->f = &fmu->api;
    in->name = name;
    in->log.last[0] = '\0';
    in->c = in->f->fmi3InstantiateCoSimulation(name, fmu->token, fmu->resources, fmi3False,
                                                fmi3True, fmi3False, fmi3False, NULL, 0,
                                                &in->log, logger, NULL);
    if (!in->c) return failed(in, "fmi3InstantiateCoSimulation", c->start);
    for (size_t i = 0; i < p->nsets; i++)
        if (set(in, &p->sets[i], c->start)) return 2;
    if (in->f->fmi3EnterInitializationMode(in->c, fmi3False, 0.0, c->start, fmi3True, c->stop)
        > fmi3Warning) return failed(in, "fmi3EnterInitializationMode", c->start);
    if (in->f->fmi3ExitInitializationMode(in->c) > fmi3Warning)
        return failed(in, "fmi3ExitInitializationMode", c->start);
    return 0;
}

static void stop(Instance *in) {
    if (in->c) {
        in->f->fmi3Terminate(in->c);
        in->f->fmi3FreeInstance(in->c);
        in->c = NULL;
    }
}

static int step(Instance *in, double t, double h) {
    fmi3Boolean event, terminate, early;
    double last;
    fmi3Status s = in->f->fmi3DoStep(in->c, t, h, fmi3True, &event, &terminate, &early, &last);
    return s > fmi3Warning ? failed(in, "fmi3DoStep", t) : 0;
}

static void print_row(double t, double u, const double *y, size_t ny, const double *U,
                      size_t nU, const double *d, size_t nd) {
    const double *columns[3] = {y, U, d};
    size_t sizes[3] = {ny, nU, nd};
    uint64_t b;
    memcpy(&b, &t, sizeof b);
    printf("%016" PRIx64, b);
    memcpy(&b, &u, sizeof b);
    printf(",%016" PRIx64, b);
    for (int j = 0; j < 3; j++)
        for (size_t i = 0; i < sizes[j]; i++) {
            memcpy(&b, &columns[j][i], sizeof b);
            printf(",%016" PRIx64, b);
        }
    printf("\n");
}

static int run(const Case *c, const Fmu *fmus) {
    Instance plant = {0}, controller = {0};
    double y[MAX_OUTPUTS], U[MAX_VALUES] = {0.0}, d[MAX_OUTPUTS] = {0.0}, meas[MAX_OUTPUTS];
    uint64_t nan_bits = UINT64_C(0x7ff8000000000000);     /* numpy's NaN, the last u */
    double nan;
    int status, closed = c->controller.fmu >= 0;
    memcpy(&nan, &nan_bits, sizeof nan);
    printf("case %s\n", c->name);
    status = start(&plant, &fmus[c->plant.fmu], &c->plant, c, "plant");
    if (!status && closed)
        status = start(&controller, &fmus[c->controller.fmu], &c->controller, c, "controller");
    if (!status) status = get(&plant, &c->plant, y, c->start);
    for (long k = 0; !status && k < c->nticks; k++) {
        double t = c->start + (double)k * c->T_plant, u;
        long j = k % c->ratio;
        if (closed) {
            if (j == 0) {
                for (size_t i = 0; i < c->nmeasure; i++) meas[i] = y[c->measure_at[i]];
                if (controller.f->fmi3SetFloat64(controller.c, c->measure_vr, c->nmeasure,
                                                 meas, c->nmeasure) != fmi3OK) {
                    status = failed(&controller, "fmi3SetFloat64", t);
                    break;
                }
                if ((status = step(&controller, t, c->T_y))) break;
                if (controller.f->fmi3GetFloat64(controller.c, &c->U_vr, 1, U, c->nU)
                    != fmi3OK) {
                    status = failed(&controller, "fmi3GetFloat64", t);
                    break;
                }
                if ((status = get(&controller, &c->controller, d, t))) break;
            }
            u = U[(size_t)j * c->nU / (size_t)c->ratio];
        } else {
            u = c->open[k];
        }
        print_row(t, u, y, c->plant.noutputs, U, closed ? c->nU : 0, d,
                  closed ? c->controller.noutputs : 0);
        if (plant.f->fmi3SetFloat64(plant.c, &c->u_vr, 1, &u, 1) != fmi3OK) {
            status = failed(&plant, "fmi3SetFloat64", t);
            break;
        }
        if ((status = step(&plant, t, c->T_plant))) break;
        status = get(&plant, &c->plant, y, t + c->T_plant);
    }
    if (!status)
        print_row(c->start + (double)c->nticks * c->T_plant, nan, y, c->plant.noutputs, U,
                  closed ? c->nU : 0, d, closed ? c->controller.noutputs : 0);
    stop(&controller);
    stop(&plant);
    return status;
}

int main(int argc, char **argv) {
    Fmu fmus[MAX_FMUS];
    int nfmus = 0, ncases = 0, status = 0, got;
    Case c;
    if (argc < 5 || (argc - 2) % 3 != 0 || (argc - 2) / 3 > MAX_FMUS) {
        printf("usage: fmi3_loop_host CASES LIBRARY TOKEN RESOURCES [LIBRARY TOKEN "
               "RESOURCES ...] (at most %d FMUs)\n", MAX_FMUS);
        return 1;
    }
    for (int i = 2; i < argc; i += 3, nfmus++) {
        if (load(&fmus[nfmus].api, argv[i])) return 1;
        fmus[nfmus].token = argv[i + 1];
        fmus[nfmus].resources = argv[i + 2];
    }
    if (!(cases = fopen(argv[1], "r"))) {
        printf("cannot open the case file %s\n", argv[1]);
        return 1;
    }
    while (!status && (got = read_case(&c, nfmus)) <= 0) {
        if (got < 0) break;
        status = run(&c, fmus);
        free(c.open);
        ncases++;
    }
    if (!status && got > 0) {
        free(c.open);
        status = 1;
    }
    fclose(cases);
    if (!status) printf("OK, %d cases\n", ncases);
    return status;
}
