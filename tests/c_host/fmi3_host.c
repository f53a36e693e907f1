/*
 * A minimal FMI 3.0 co-simulation host in C, with no Python in its process.
 *
 *   fmi3_host LIBRARY TOKEN RESOURCES STEP NSTEPS TIME_VR [set:VR=VALUE[,VALUE...]...] VR[*N]...
 *
 * LIBRARY is the FMU's binary (binaries/x86_64-linux/<id>.so, opened with dlopen, or
 * binaries/x86_64-windows/<id>.dll with LoadLibrary: built with mingw-w64 the host runs
 * under wine), or "-" when the FMU's sources are compiled into the host (FMI3_LINKED:
 * the sanitizer build). TOKEN is its instantiationToken, RESOURCES the path of its
 * resources folder with a trailing separator, TIME_VR the value reference of `time`.
 * An array is VR*N (its N values) among the VRs to print, and set with its N values,
 * comma-separated.
 *
 * 1. A run: instantiate, fmi3SetFloat64 of each set:VR=VALUE, fmi3EnterInitializationMode (start 0, stop NSTEPS * STEP),
 *    fmi3ExitInitializationMode, NSTEPS steps of STEP seconds; after each, one CSV line
 *    of the time and the Float64 values of VR... (%.17g).
 * 2. Abuse: a fixed sequence of illegal and legal calls on further instances (wrong
 *    token, event mode, no resources, calls in a wrong state, NULL arrays, wrong nValues,
 *    unknown value references, wrong types, refused steps, unsupported functions, saved
 *    states freed twice or set after their free, a state left live at fmi3FreeInstance,
 *    no logger), each status checked; the messages of refusals must name the call.
 *    Prints "OK, N checks" last.
 *
 * Exit status: 0 OK, 1 usage or load error, 2 an unexpected status or message.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

/* Most values the host reads or sets in one call. */
#define MAX_VALUES 256

/* -- the platform: the functions, linked in or loaded ------------------------------ */

#define FUNCTIONS(X) \
    X(fmi3InstantiateCoSimulation) X(fmi3InstantiateModelExchange) X(fmi3FreeInstance) \
    X(fmi3EnterInitializationMode) X(fmi3ExitInitializationMode) X(fmi3Terminate) \
    X(fmi3Reset) X(fmi3GetFloat64) X(fmi3SetFloat64) X(fmi3GetInt32) X(fmi3GetClock) \
    X(fmi3DoStep) X(fmi3GetFMUState) X(fmi3SetFMUState) X(fmi3FreeFMUState) \
    X(fmi3SerializedFMUStateSize) X(fmi3SerializeFMUState) X(fmi3DeserializeFMUState) \
    X(fmi3EnterEventMode) X(fmi3UpdateDiscreteStates) X(fmi3SetDebugLogging) \
    X(fmi3GetVersion)

#include "fmi3_load.h"     /* Api and load(): linked in, LoadLibrary or dlopen */

/* -- the logger: the last message of each instance, and a count ------------------------ */

typedef struct {
    char last[2048];
    int n_errors;
} Log;

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                   fmi3String message) {
    Log *log = (Log *)env;
    (void)category;
    if (!log) return;
    if (status >= fmi3Error) log->n_errors++;
    snprintf(log->last, sizeof log->last, "%s", message ? message : "");
}

/* -- the checks ------------------------------------------------------------------------ */

static int n_checks, n_failed;

static void expect(const char *what, int got, int want, const Log *log, const char *words) {
    n_checks++;
    if (got != want || (words && log && !strstr(log->last, words))) {
        n_failed++;
        printf("FAIL %s: status %d, expected %d; last message: %s\n", what, got, want,
               log ? log->last : "(none)");
    }
}

static fmi3Instance instantiate(const Api *f, const char *token, const char *resources,
                                Log *log, fmi3Boolean event_mode) {
    return f->fmi3InstantiateCoSimulation("host", token, resources, fmi3False, fmi3True,
                                          event_mode, fmi3False, NULL, 0, log,
                                          log ? logger : NULL, NULL);
}

static fmi3Status step(const Api *f, fmi3Instance c, double t, double h) {
    fmi3Boolean event, terminate, early;
    double last;
    return f->fmi3DoStep(c, t, h, fmi3True, &event, &terminate, &early, &last);
}

static int run(const Api *f, const char *token, const char *resources, double h, int n,
               const fmi3ValueReference *vrs, size_t nvr, size_t nvalues,
               const fmi3ValueReference *set_vrs, size_t nset, const double *set_values,
               size_t nset_values) {
    Log log = {{0}, 0};
    double values[MAX_VALUES];
    fmi3Instance c = instantiate(f, token, resources, &log, fmi3False);
    if (!c) {
        printf("FAIL instantiate: %s\n", log.last);
        return 2;
    }
    if (nset && f->fmi3SetFloat64(c, set_vrs, nset, set_values, nset_values) != fmi3OK) {
        printf("FAIL set: %s\n", log.last);
        f->fmi3FreeInstance(c);
        return 2;
    }
    if (f->fmi3EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3True, n * h) != fmi3OK
        || f->fmi3ExitInitializationMode(c) != fmi3OK) {
        printf("FAIL initialization: %s\n", log.last);
        f->fmi3FreeInstance(c);
        return 2;
    }
    for (int k = 0; k < n; k++) {
        fmi3Status s = step(f, c, k * h, h);
        if (s > fmi3Warning || f->fmi3GetFloat64(c, vrs, nvr, values, nvalues) != fmi3OK) {
            printf("FAIL step %d: %s\n", k, log.last);
            f->fmi3FreeInstance(c);
            return 2;
        }
        for (size_t i = 0; i < nvalues; i++) printf(i ? ",%.17g" : "%.17g", values[i]);
        printf("\n");
    }
    f->fmi3Terminate(c);
    f->fmi3FreeInstance(c);
    return 0;
}

/* out_vr: an output of out_n values (an array's N, a scalar's 1). */
static void abuse(const Api *f, const char *token, const char *resources, double h,
                  fmi3ValueReference time_vr, fmi3ValueReference out_vr, size_t out_n) {
    Log log = {{0}, 0}, quiet = {{0}, 0};
    fmi3Instance c, d;
    fmi3FMUState s = NULL, t = NULL, freed;
    fmi3ValueReference vr[2] = {out_vr, time_vr}, unknown = 1000000u;
    double x[MAX_VALUES + 1] = {0.0};
    fmi3Int32 i32[MAX_VALUES];
    fmi3Clock clock[1];
    size_t size = 0;
    unsigned char *bytes;
    const char *bad_category[1] = {"logNothing"};
    fmi3Boolean b[5];
    double last;

    expect("version", strcmp(f->fmi3GetVersion(), "3.0") == 0, 1, NULL, NULL);
    expect("wrong token", instantiate(f, "{no}", resources, &quiet, fmi3False) == NULL, 1,
           &quiet, "instantiationToken mismatch");
    expect("event mode", instantiate(f, token, resources, &quiet, fmi3True) == NULL, 1,
           &quiet, "eventModeUsed");
    expect("no resources", instantiate(f, token, NULL, &quiet, fmi3False) == NULL, 1,
           &quiet, "resourcePath is NULL");
    expect("model exchange", f->fmi3InstantiateModelExchange("me", token, resources, fmi3False,
           fmi3True, &quiet, logger) == NULL, 1, &quiet, "co-simulation FMU only");

    c = instantiate(f, token, resources, &log, fmi3False);
    expect("instantiate", c != NULL, 1, &log, NULL);
    if (!c) return;
    expect("step before init", step(f, c, 0.0, h), fmi3Error, &log, "fmi3DoStep");
    expect("get before init", f->fmi3GetFloat64(c, vr, 1, x, 1), fmi3Error, &log,
           "fmi3GetFloat64");
    expect("exit before enter", f->fmi3ExitInitializationMode(c), fmi3Error, &log,
           "fmi3ExitInitializationMode");
    expect("stop before start", f->fmi3EnterInitializationMode(c, fmi3False, 0.0, 1.0,
           fmi3True, 0.5), fmi3Error, &log, "stopTime");
    expect("enter", f->fmi3EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3True, 1.0),
           fmi3OK, &log, NULL);
    expect("NULL vrs", f->fmi3GetFloat64(c, NULL, 1, x, 1), fmi3Error, &log, "valueReferences");
    expect("NULL values", f->fmi3GetFloat64(c, vr, 1, NULL, 1), fmi3Error, &log, "values");
    expect("nValues too large", f->fmi3GetFloat64(c, vr, 1, x, out_n + 1), fmi3Error, &log,
           "nValues");
    expect("nValues too small", f->fmi3GetFloat64(c, vr, 2, x, out_n), fmi3Error, &log,
           "nValues");
    expect("unknown vr", f->fmi3GetFloat64(c, &unknown, 1, x, 1), fmi3Error, &log, "1000000");
    expect("wrong type", f->fmi3GetInt32(c, vr, 1, i32, out_n), fmi3Error, &log, "not Int32");
    expect("clock", f->fmi3GetClock(c, vr, 1, clock), fmi3Error, &log, "not Clock");
    expect("set time", f->fmi3SetFloat64(c, &time_vr, 1, x, 1), fmi3Error, &log, "time");
    expect("get output and time", f->fmi3GetFloat64(c, vr, 2, x, out_n + 1), fmi3OK, &log,
           NULL);
    expect("time is start", x[out_n] == 0.0, 1, NULL, NULL);
    expect("exit", f->fmi3ExitInitializationMode(c), fmi3OK, &log, NULL);
    expect("wrong point", step(f, c, 1.0, h), fmi3Error, &log, "currentCommunicationPoint");
    expect("negative step", step(f, c, 0.0, -h), fmi3Error, &log, "communicationStepSize");
    expect("past stop", step(f, c, 0.0, 2.0), fmi3Error, &log, "stopTime");
    expect("NULL flags", f->fmi3DoStep(c, 0.0, h, fmi3True, NULL, &b[0], &b[1], &last),
           fmi3Error, &log, "eventHandlingNeeded");
    expect("step", step(f, c, 0.0, h), fmi3OK, &log, NULL);
    expect("event mode call", f->fmi3EnterEventMode(c), fmi3Error, &log, "not supported");
    expect("update discrete states", f->fmi3UpdateDiscreteStates(c, NULL, NULL, NULL, NULL,
           NULL, NULL), fmi3Error, &log, "not supported");
    expect("NULL categories", f->fmi3SetDebugLogging(c, fmi3True, 1, NULL), fmi3Error, &log,
           "categories");
    expect("unknown category", f->fmi3SetDebugLogging(c, fmi3True, 1, bad_category), fmi3Error,
           &log, "logNothing");

    /* saved states */
    expect("get state", f->fmi3GetFMUState(c, &s), fmi3OK, &log, NULL);
    expect("state size", f->fmi3SerializedFMUStateSize(c, s, &size), fmi3OK, &log, NULL);
    bytes = (unsigned char *)malloc(size);
    expect("serialize too small", f->fmi3SerializeFMUState(c, s, bytes, size - 1), fmi3Error,
           &log, "too small");
    expect("serialize", f->fmi3SerializeFMUState(c, s, bytes, size), fmi3OK, &log, NULL);
    freed = s;
    expect("free state", f->fmi3FreeFMUState(c, &s), fmi3OK, &log, NULL);
    expect("free state twice", f->fmi3FreeFMUState(c, &freed), fmi3Error, &log,
           "already freed (fmi3FreeFMUState)");
    expect("set a freed state", f->fmi3SetFMUState(c, freed), fmi3Error, &log,
           "fmi3SetFMUState");
    expect("deserialize short", f->fmi3DeserializeFMUState(c, bytes, size - 1, &t), fmi3Error,
           &log, "size");
    expect("deserialize", f->fmi3DeserializeFMUState(c, bytes, size, &t), fmi3OK, &log, NULL);
    expect("step on", step(f, c, h, h), fmi3OK, &log, NULL);
    expect("set state", f->fmi3SetFMUState(c, t), fmi3OK, &log, NULL);
    expect("step again", step(f, c, h, h), fmi3OK, &log, NULL);
    free(bytes);
    /* t stays live: fmi3FreeInstance frees it (valgrind: no leak) */
    expect("terminate", f->fmi3Terminate(c), fmi3OK, &log, NULL);
    expect("step terminated", step(f, c, 2 * h, h), fmi3Error, &log, "terminated");
    expect("reset", f->fmi3Reset(c), fmi3OK, &log, NULL);
    expect("enter again", f->fmi3EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False,
           0.0), fmi3OK, &log, NULL);
    expect("exit again", f->fmi3ExitInitializationMode(c), fmi3OK, &log, NULL);
    expect("step after reset", step(f, c, 0.0, h), fmi3OK, &log, NULL);
    expect("errors were delivered", log.n_errors > 20, 1, NULL, NULL);
    f->fmi3FreeInstance(c);

    /* no logger: refusals return fmi3Error, nothing is called */
    d = instantiate(f, token, resources, NULL, fmi3False);
    expect("no logger", d != NULL, 1, NULL, NULL);
    if (d) {
        expect("no logger, bad call", f->fmi3GetFloat64(d, &unknown, 1, x, 1), fmi3Error, NULL,
               NULL);
        f->fmi3FreeInstance(d);
    }
    f->fmi3FreeInstance(NULL);
}

int main(int argc, char **argv) {
    Api api;
    fmi3ValueReference vrs[64], set_vrs[16];
    double set_values[MAX_VALUES];
    size_t counts[64], nvr = 0, nvalues = 0, nset = 0, nset_values = 0;
    int status;
    if (argc < 8) {
        printf("usage: fmi3_host LIBRARY TOKEN RESOURCES STEP NSTEPS TIME_VR "
               "[set:VR=VALUE[,VALUE...]...] VR[*N]...\n");
        return 1;
    }
    if (load(&api, argv[1])) return 1;
    for (int i = 7; i < argc; i++) {
        unsigned long vr, n = 1;
        int used = 0;
        if (strncmp(argv[i], "set:", 4) == 0) {
            const char *p;
            if (nset == 16 || sscanf(argv[i] + 4, "%lu=%n", &vr, &used) != 1 || !used) {
                printf("bad argument %s\n", argv[i]);
                return 1;
            }
            set_vrs[nset++] = (fmi3ValueReference)vr;
            for (p = argv[i] + 4 + used;; p++) {
                char *end;
                if (nset_values == MAX_VALUES) {
                    printf("bad argument %s\n", argv[i]);
                    return 1;
                }
                set_values[nset_values++] = strtod(p, &end);
                if (end == p || (*end != ',' && *end != '\0')) {
                    printf("bad argument %s\n", argv[i]);
                    return 1;
                }
                p = end;
                if (*p == '\0') break;
            }
        } else if (nvr < 64) {
            if (sscanf(argv[i], "%lu*%lu", &vr, &n) < 1 || n == 0 || nvalues + n > MAX_VALUES) {
                printf("bad argument %s\n", argv[i]);
                return 1;
            }
            vrs[nvr] = (fmi3ValueReference)vr;
            counts[nvr++] = n;
            nvalues += n;
        }
    }
    if (nvr == 0) {
        printf("no VR to print\n");
        return 1;
    }
    status = run(&api, argv[2], argv[3], atof(argv[4]), atoi(argv[5]), vrs, nvr, nvalues,
                 set_vrs, nset, set_values, nset_values);
    if (status) return status;
    abuse(&api, argv[2], argv[3], atof(argv[4]), (fmi3ValueReference)atol(argv[6]), vrs[0],
          counts[0]);
    if (n_failed) {
        printf("%d of %d checks failed\n", n_failed, n_checks);
        return 2;
    }
    printf("OK, %d checks\n", n_checks);
    return 0;
}
