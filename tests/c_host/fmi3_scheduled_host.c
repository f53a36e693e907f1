/*
 * A minimal FMI 3.0 Scheduled Execution host in C, with no Python in its process.
 *
 *   fmi3_scheduled_host LIBRARY TOKEN RESOURCES MODE INTERVAL NTICKS CLOCK_VR MEAS_VR U_VR NU
 *
 * LIBRARY is the controller FMU's binary (dlopen, or LoadLibrary under wine), or "-" when
 * its sources are compiled into the host (FMI3_LINKED: the sanitizer build). MODE "se"
 * instantiates it by fmi3InstantiateScheduledExecution and activates the clock CLOCK_VR
 * at each tick k INTERVAL (k = 0 .. NTICKS-1); MODE "cs" instantiates it by
 * fmi3InstantiateCoSimulation and steps it by INTERVAL instead (the reference). Before
 * each tick the four measurements MEAS_VR .. MEAS_VR+3 are set (a fixed sequence that
 * makes the controller act); after it one CSV line of the NU values of the array U_VR
 * (%.17g; NU at most 64). Then, in MODE "se", a fixed sequence of illegal calls, each status and
 * message checked (before initialization, off the grid, out of order, not a clock,
 * fmi3DoStep on the Scheduled Execution instance and activation on a co-simulation
 * one, fmi3GetClock of the clock, a saved state round trip). Prints "OK, N checks" last.
 *
 * Exit status: 0 OK, 1 usage or load error, 2 an unexpected status or message.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

#define FUNCTIONS(X) \
    X(fmi3InstantiateCoSimulation) X(fmi3InstantiateScheduledExecution) X(fmi3FreeInstance) \
    X(fmi3EnterInitializationMode) X(fmi3ExitInitializationMode) X(fmi3Terminate) \
    X(fmi3GetFloat64) X(fmi3SetFloat64) X(fmi3GetClock) X(fmi3DoStep) \
    X(fmi3ActivateModelPartition) X(fmi3GetIntervalDecimal) X(fmi3GetFMUState) \
    X(fmi3SetFMUState) X(fmi3FreeFMUState)

#include "fmi3_load.h"

typedef struct {
    char last[2048];
} Log;

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                   fmi3String message) {
    Log *log = (Log *)env;
    (void)status;
    (void)category;
    if (log) snprintf(log->last, sizeof log->last, "%s", message ? message : "");
}

static int n_checks, n_failed;

static void expect(const char *what, int got, int want, const Log *log, const char *words) {
    n_checks++;
    if (got != want || (words && !strstr(log->last, words))) {
        n_failed++;
        printf("FAIL %s: status %d, expected %d; last message: %s\n", what, got, want,
               log->last);
    }
}

typedef struct {
    const Api *f;
    const char *token, *resources;
    double interval;
    fmi3ValueReference clock, meas, u;
    size_t nu;
} Setup;

static fmi3Instance make(const Setup *s, int scheduled, Log *log) {
    if (scheduled)
        return s->f->fmi3InstantiateScheduledExecution("host", s->token, s->resources,
                                                       fmi3False, fmi3True, log, logger, NULL,
                                                       NULL, NULL);
    return s->f->fmi3InstantiateCoSimulation("host", s->token, s->resources, fmi3False,
                                             fmi3True, fmi3False, fmi3False, NULL, 0, log,
                                             logger, NULL);
}

/* The measurements before tick k: a displaced table swinging back and forth. */
static void measure(const Setup *s, fmi3Instance c, int k) {
    fmi3ValueReference vr[4];
    double y[4] = {2e-4 * cos(0.3 * k), -1e-3 * sin(0.3 * k), 30.0 * cos(0.2 * k), 5.0};
    for (int i = 0; i < 4; i++) vr[i] = s->meas + (fmi3ValueReference)i;
    s->f->fmi3SetFloat64(c, vr, 4, y, 4);
}

static fmi3Status tick(const Setup *s, fmi3Instance c, int scheduled, int k) {
    double t = k * s->interval;
    if (scheduled) return s->f->fmi3ActivateModelPartition(c, s->clock, t);
    {
        fmi3Boolean event, terminate, early;
        double last;
        return s->f->fmi3DoStep(c, t, s->interval, fmi3True, &event, &terminate, &early,
                                &last);
    }
}

static int run(const Setup *s, int scheduled, int n) {
    Log log = {{0}};
    double U[64];
    fmi3Instance c = make(s, scheduled, &log);
    if (!c || s->nu > 64) {
        printf("FAIL instantiate: %s\n", log.last);
        return 2;
    }
    if (s->f->fmi3EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3True,
                                          n * s->interval) != fmi3OK
        || s->f->fmi3ExitInitializationMode(c) != fmi3OK) {
        printf("FAIL initialization: %s\n", log.last);
        s->f->fmi3FreeInstance(c);
        return 2;
    }
    for (int k = 0; k < n; k++) {
        measure(s, c, k);
        if (tick(s, c, scheduled, k) > fmi3Warning
            || s->f->fmi3GetFloat64(c, &s->u, 1, U, s->nu) != fmi3OK) {
            printf("FAIL tick %d: %s\n", k, log.last);
            s->f->fmi3FreeInstance(c);
            return 2;
        }
        for (size_t j = 0; j < s->nu; j++) printf(j ? ",%.17g" : "%.17g", U[j]);
        printf("\n");
    }
    s->f->fmi3Terminate(c);
    s->f->fmi3FreeInstance(c);
    return 0;
}

static void abuse(const Setup *s) {
    const Api *f = s->f;
    Log log = {{0}}, cs_log = {{0}};
    double T = s->interval, interval = 0.0, U[64] = {0}, again[64] = {0};
    fmi3IntervalQualifier qualifier;
    fmi3Boolean flag[1], event, terminate, early;
    fmi3FMUState state = NULL;
    double last;
    fmi3Instance c = make(s, 1, &log), cs = make(s, 0, &cs_log);
    expect("instantiate", c != NULL && cs != NULL, 1, &log, NULL);
    if (!c || !cs) return;
    expect("before initialization", f->fmi3ActivateModelPartition(c, s->clock, 0.0),
           fmi3Error, &log, "not in Clock Activation Mode: the instance is in Instantiated");
    expect("enter", f->fmi3EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3True, 20 * T),
           fmi3OK, &log, NULL);
    expect("interval in init", f->fmi3GetIntervalDecimal(c, &s->clock, 1, &interval,
                                                         &qualifier), fmi3OK, &log, NULL);
    expect("interval value", interval == T && qualifier == fmi3IntervalChanged, 1, &log, NULL);
    expect("in initialization", f->fmi3ActivateModelPartition(c, s->clock, 0.0), fmi3Error,
           &log, "is in Initialization Mode");
    expect("exit", f->fmi3ExitInitializationMode(c), fmi3OK, &log, NULL);
    expect("first tick", f->fmi3ActivateModelPartition(c, s->clock, 0.0), fmi3OK, &log, NULL);
    expect("read", f->fmi3GetFloat64(c, &s->u, 1, U, s->nu), fmi3OK, &log, NULL);
    expect("off the grid", f->fmi3ActivateModelPartition(c, s->clock, 0.5 * T), fmi3Error,
           &log, "is not a tick of decide");
    expect("nan", f->fmi3ActivateModelPartition(c, s->clock, NAN), fmi3Error, &log,
           "activationTime = nan s is not a tick");
    expect("again", f->fmi3ActivateModelPartition(c, s->clock, 0.0), fmi3Error, &log,
           "each tick is activated once, in order");
    expect("skipped", f->fmi3ActivateModelPartition(c, s->clock, 2 * T), fmi3Error, &log,
           "each tick is activated once, in order");
    expect("unknown", f->fmi3ActivateModelPartition(c, 1000000u, T), fmi3Error, &log,
           "no clock with valueReference 1000000");
    expect("a variable", f->fmi3ActivateModelPartition(c, s->u, T), fmi3Error, &log,
           "not a Clock");
    expect("do step", f->fmi3DoStep(c, T, T, fmi3True, &event, &terminate, &early, &last),
           fmi3Error, &log, "made by fmi3InstantiateScheduledExecution");
    expect("get clock", f->fmi3GetClock(c, &s->clock, 1, flag), fmi3Error, &log,
           "is the input clock decide");
    expect("unchanged", f->fmi3GetFloat64(c, &s->u, 1, again, s->nu), fmi3OK, &log, NULL);
    expect("unchanged values", memcmp(U, again, sizeof U) == 0, 1, &log, NULL);
    expect("get state", f->fmi3GetFMUState(c, &state), fmi3OK, &log, NULL);
    measure(s, c, 1);
    expect("second tick", f->fmi3ActivateModelPartition(c, s->clock, T), fmi3OK, &log, NULL);
    expect("read 2", f->fmi3GetFloat64(c, &s->u, 1, U, s->nu), fmi3OK, &log, NULL);
    expect("set state", f->fmi3SetFMUState(c, state), fmi3OK, &log, NULL);
    measure(s, c, 1);                   /* the state holds the inputs of tick 0 */
    expect("second tick again", f->fmi3ActivateModelPartition(c, s->clock, T), fmi3OK, &log,
           NULL);
    expect("read 3", f->fmi3GetFloat64(c, &s->u, 1, again, s->nu), fmi3OK, &log, NULL);
    expect("restored", memcmp(U, again, sizeof U) == 0, 1, &log, NULL);
    expect("free state", f->fmi3FreeFMUState(c, &state), fmi3OK, &log, NULL);
    expect("terminate", f->fmi3Terminate(c), fmi3OK, &log, NULL);
    expect("terminated", f->fmi3ActivateModelPartition(c, s->clock, 2 * T), fmi3Error, &log,
           "is in Terminated");
    expect("cs enter", f->fmi3EnterInitializationMode(cs, fmi3False, 0.0, 0.0, fmi3False, 0.0),
           fmi3OK, &cs_log, NULL);
    expect("cs exit", f->fmi3ExitInitializationMode(cs), fmi3OK, &cs_log, NULL);
    expect("cs activate", f->fmi3ActivateModelPartition(cs, s->clock, 0.0), fmi3Error, &cs_log,
           "made by fmi3InstantiateCoSimulation");
    f->fmi3FreeInstance(c);
    f->fmi3FreeInstance(cs);
}

int main(int argc, char **argv) {
    Api api;
    Setup s;
    int scheduled, n, status;
    if (argc != 11) {
        printf("usage: %s LIBRARY TOKEN RESOURCES MODE INTERVAL NTICKS CLOCK_VR MEAS_VR U_VR "
               "NU\n", argv[0]);
        return 1;
    }
    if (load(&api, argv[1])) return 1;
    s.f = &api;
    s.token = argv[2];
    s.resources = argv[3];
    scheduled = strcmp(argv[4], "se") == 0;
    s.interval = atof(argv[5]);
    n = atoi(argv[6]);
    s.clock = (fmi3ValueReference)strtoul(argv[7], NULL, 10);
    s.meas = (fmi3ValueReference)strtoul(argv[8], NULL, 10);
    s.u = (fmi3ValueReference)strtoul(argv[9], NULL, 10);
    s.nu = (size_t)strtoul(argv[10], NULL, 10);
    if (s.nu == 0 || s.nu > 64) {
        fprintf(stderr, "NU = %s: give the number of elements of U, 1 to 64\n", argv[10]);
        return 1;
    }
    status = run(&s, scheduled, n);
    if (status) return status;
    if (scheduled) abuse(&s);
    if (n_failed) {
        printf("%d of %d checks failed\n", n_failed, n_checks);
        return 2;
    }
    printf("OK, %d checks\n", n_checks);
    return 0;
}
