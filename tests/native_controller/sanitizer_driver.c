/*
 * sanitizer_driver.c: a C host that drives the native controller (compiled with it,
 * under AddressSanitizer and UBSan, by tests/test_native_controller.py) through a
 * sequence of legal and illegal FMI calls. Usage: driver GUID RESOURCE_URI. Exit
 * status 0 if every call returned what the standard asks.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "config.h"
#include "fmi2Functions.h"

static int failures = 0;
static int warnings = 0;          /* fmi2Warning messages the logger received */
static int warned_steps = 0;      /* doStep calls that returned fmi2Warning */
static int settling_steps = 0;    /* doStep calls after which the settling mode acted */

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    (void)env;
    if (status == fmi2Warning) warnings++;
    printf("[%s %d %s] %s\n", name ? name : "?", (int)status, category ? category : "?",
           message ? message : "");
}

static void *alloc(size_t n, size_t size) { return calloc(n, size); }

static void expect(const char *what, fmi2Status got, fmi2Status want)
{
    if (got != want) {
        printf("FAIL %s: status %d, expected %d\n", what, (int)got, (int)want);
        failures++;
    } else if (want != fmi2OK) {
        printf("%s: refused as expected (%d)\n", what, (int)got);
    }
}

static const fmi2CallbackFunctions callbacks = {logger, alloc, free, NULL, NULL};

static void run(fmi2Component c, double t0, int steps, double h)
{
    fmi2ValueReference in[4] = {VR_z_meas, VR_dz_meas, VR_p_a_meas, VR_p_b_meas};
    fmi2ValueReference out[6] = {VR_U_1_, VR_u, VR_J, VR_V, VR_dV, VR_z_hat};
    double y[4], o[6];
    for (int k = 0; k < steps; k++) {
        double t = t0 + k * h;
        y[0] = 1e-4 * sin(9 * t); y[1] = 1e-3 * cos(9 * t); y[2] = 200 * sin(4 * t);
        y[3] = 100 * cos(3 * t);
        if (k % 17 == 5) y[k % 4] = NAN;
        if (k % 23 == 7) y[2] = INFINITY;
        expect("set measurements", fmi2SetReal(c, in, 4, y), fmi2OK);
        int before = warnings;
        fmi2Status status = fmi2DoStep(c, t, h, fmi2True);
        /* A step that logged a warning (a bad measurement: valves closed) says so. */
        expect("doStep", status, warnings > before ? fmi2Warning : fmi2OK);
        warned_steps += status == fmi2Warning;
        expect("get outputs", fmi2GetReal(c, out, 6, o), fmi2OK);
    }
}

/* A table at rest 300 um off zero (air content and pressures to match, a little noise):
 * the law is quiet and the settling mode plans; the measurements do not follow its
 * pulses, so the law then answers what the feedforward predicts (the shield's paths). */
static void run_at_rest(fmi2Component c, double t0, int steps, double h)
{
    fmi2ValueReference in[4] = {VR_z_meas, VR_dz_meas, VR_p_a_meas, VR_p_b_meas};
    fmi2ValueReference out[2] = {VR_U_1_, VR_z_rest}, flag = VR_settling;
    double y[4], o[2];
    fmi2Boolean acting;
    for (int k = 0; k < steps; k++) {
        double t = t0 + k * h, wobble = sin(37.0 * k);
        y[0] = 3e-4 + 5e-6 * wobble; y[1] = 1e-4 * wobble;
        y[2] = y[3] = 3e-4 * 4.0287e6 + 50.0 * wobble;
        if (k % 31 == 9) y[1] = NAN;
        expect("set measurements at rest", fmi2SetReal(c, in, 4, y), fmi2OK);
        fmi2Status status = fmi2DoStep(c, t, h, fmi2True);
        if (status != fmi2OK && status != fmi2Warning) expect("doStep at rest", status, fmi2OK);
        warned_steps += status == fmi2Warning;
        expect("get outputs at rest", fmi2GetReal(c, out, 2, o), fmi2OK);
        expect("get settling", fmi2GetBoolean(c, &flag, 1, &acting), fmi2OK);
        settling_steps += acting != fmi2False;
    }
}

int main(int argc, char **argv)
{
    if (argc < 3) return 2;
    const char *guid = argv[1], *resources = argv[2];
    /* refused at instantiation */
    if (fmi2Instantiate("bad", fmi2CoSimulation, "{wrong}", resources, &callbacks, fmi2False,
                        fmi2True) != NULL) { printf("FAIL wrong GUID accepted\n"); failures++; }
    if (fmi2Instantiate("bad", fmi2CoSimulation, guid, resources, NULL, fmi2False,
                        fmi2True) != NULL) { printf("FAIL NULL callbacks accepted\n"); failures++; }
    if (fmi2Instantiate("bad", fmi2CoSimulation, guid, "file:///tmp", &callbacks, fmi2False,
                        fmi2True) != NULL) { printf("FAIL wrong resources accepted\n"); failures++; }
    if (fmi2Instantiate("bad", fmi2CoSimulation, guid, NULL, &callbacks, fmi2False,
                        fmi2True) != NULL) { printf("FAIL NULL resources accepted\n"); failures++; }

    fmi2Component c = fmi2Instantiate("ctrl", fmi2CoSimulation, guid, resources, &callbacks,
                                      fmi2False, fmi2True);
    fmi2Component c2 = fmi2Instantiate("ctrl2", fmi2CoSimulation, guid, resources, &callbacks,
                                       fmi2False, fmi2True);
    if (!c || !c2) { printf("FAIL instantiate\n"); return 1; }
    fmi2ValueReference vr;
    double x;
    int i;
    expect("doStep before init", fmi2DoStep(c, 0.0, 0.02, fmi2True), fmi2Error);
    expect("setupExperiment", fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2True, 3.0), fmi2OK);
    vr = VR_T_y; x = NAN;
    expect("T_y = NaN", fmi2SetReal(c, &vr, 1, &x), fmi2Error);
    vr = VR_method; i = 7;
    expect("method = 7", fmi2SetInteger(c, &vr, 1, &i), fmi2Error);
    vr = VR_step4_range; i = 3;
    expect("step4_range = 3", fmi2SetInteger(c, &vr, 1, &i), fmi2Error);
    vr = 100000;
    expect("unknown vr", fmi2SetReal(c, &vr, 1, &x), fmi2Error);
    vr = VR_kalman; i = fmi2True;
    expect("kalman", fmi2SetBoolean(c, &vr, 1, &i), fmi2OK);
    vr = VR_T_step; x = 0.005;
    expect("T_step", fmi2SetReal(c, &vr, 1, &x), fmi2OK);
    expect("enter init", fmi2EnterInitializationMode(c), fmi2OK);
    expect("exit init", fmi2ExitInitializationMode(c), fmi2OK);
    vr = VR_T_y; x = 0.04;
    expect("fixed parameter in step mode", fmi2SetReal(c, &vr, 1, &x), fmi2Error);
    vr = VR_dV_threshold; x = -1.5e5;
    expect("tunable dV_threshold", fmi2SetReal(c, &vr, 1, &x), fmi2OK);
    run(c, 0.0, 200, 0.005);
    expect("wrong step size", fmi2DoStep(c, 1.0, 0.02, fmi2True), fmi2Discard);
    expect("wrong communication point", fmi2DoStep(c, 0.5, 0.005, fmi2True), fmi2Discard);
    fmi2FMUstate s = NULL, s2 = NULL;
    expect("get state", fmi2GetFMUstate(c, &s), fmi2OK);
    expect("get state again (reuse)", fmi2GetFMUstate(c, &s), fmi2OK);
    size_t size = 0;
    expect("serialized size", fmi2SerializedFMUstateSize(c, s, &size), fmi2OK);
    fmi2Byte *buf = malloc(size);
    expect("serialize", fmi2SerializeFMUstate(c, s, buf, size), fmi2OK);
    expect("serialize, short buffer", fmi2SerializeFMUstate(c, s, buf, size / 2), fmi2Error);
    run(c, 1.0, 50, 0.005);
    expect("set state", fmi2SetFMUstate(c, s), fmi2OK);
    expect("deserialize", fmi2DeSerializeFMUstate(c, buf, size, &s2), fmi2OK);
    buf[size / 2] ^= 0x5A;
    fmi2FMUstate s3 = NULL;
    expect("deserialize garbage", fmi2DeSerializeFMUstate(c, buf, size, &s3), fmi2Error);
    expect("deserialize short", fmi2DeSerializeFMUstate(c, buf, 7, &s3), fmi2Error);
    run(c, 1.0, 20, 0.005);
    {
        /* States that are not c's: freed before (AddressSanitizer reports any read of
         * them), c2's, and no state at all: refused, never read, c unchanged. */
        fmi2FMUstate freed = s, of_c2 = NULL, given, nothing;
        double none[32];
        size_t n = 7;
        expect("free state", fmi2FreeFMUstate(c, &s), fmi2OK);
        expect("state set to NULL", s == NULL ? fmi2OK : fmi2Error, fmi2OK);
        expect("free state twice", fmi2FreeFMUstate(c, &freed), fmi2Error);
        expect("set a freed state", fmi2SetFMUstate(c, freed), fmi2Error);
        expect("size of a freed state", fmi2SerializedFMUstateSize(c, freed, &n), fmi2Error);
        expect("serialize a freed state", fmi2SerializeFMUstate(c, freed, buf, size), fmi2Error);
        given = freed;
        expect("get into a freed state", fmi2GetFMUstate(c, &given), fmi2Error);
        expect("deserialize into a freed state", fmi2DeSerializeFMUstate(c, buf, size, &given),
               fmi2Error);
        expect("pointer left as given", given == freed && n == 7 ? fmi2OK : fmi2Error, fmi2OK);
        expect("get state c2", fmi2GetFMUstate(c2, &of_c2), fmi2OK);
        expect("set c2's state in c", fmi2SetFMUstate(c, of_c2), fmi2Error);
        expect("free c2's state in c", fmi2FreeFMUstate(c, &of_c2), fmi2Error);
        expect("serialize c2's state in c", fmi2SerializeFMUstate(c, of_c2, buf, size), fmi2Error);
        memset(none, 0xff, sizeof none);
        expect("set no state", fmi2SetFMUstate(c, (fmi2FMUstate)none), fmi2Error);
        nothing = none;
        expect("free no state", fmi2FreeFMUstate(c, &nothing), fmi2Error);
        expect("c2's state in c2", fmi2SetFMUstate(c2, of_c2), fmi2OK);
        expect("free c2's state", fmi2FreeFMUstate(c2, &of_c2), fmi2OK);
        run(c, 1.1, 10, 0.005);                     /* c steps on */
    }
    expect("free state 2", fmi2FreeFMUstate(c, &s2), fmi2OK);
    {
        /* Left live: fmi2FreeInstance frees it (LeakSanitizer reports it if not). */
        fmi2FMUstate left = NULL;
        expect("a state left live", fmi2GetFMUstate(c, &left), fmi2OK);
    }
    free(buf);
    expect("reset", fmi2Reset(c), fmi2OK);
    vr = VR_b_u; x = 0.0;
    expect("b_u = 0", fmi2SetReal(c, &vr, 1, &x), fmi2OK);
    expect("enter init", fmi2EnterInitializationMode(c), fmi2OK);
    expect("exit init, not stabilizable", fmi2ExitInitializationMode(c), fmi2Error);
    expect("reset", fmi2Reset(c), fmi2OK);
    {
        /* No weight on the states the integrator moves, then no process noise reaching it:
         * no stabilizing solution (the dual PBH tests, naming q and R_v). */
        fmi2ValueReference q[FMU_CONST_N_Q], rv[4];
        double zeros[FMU_CONST_N_Q] = {0};
        for (int j = 0; j < FMU_CONST_N_Q; j++) q[j] = VR_q_1_ + (fmi2ValueReference)j;
        for (int j = 0; j < 4; j++) rv[j] = VR_R_v_1_ + (fmi2ValueReference)j;
        expect("q = 0", fmi2SetReal(c, q, FMU_CONST_N_Q, zeros), fmi2OK);
        expect("enter init", fmi2EnterInitializationMode(c), fmi2OK);
        expect("exit init, Q weights nothing", fmi2ExitInitializationMode(c), fmi2Error);
        expect("reset", fmi2Reset(c), fmi2OK);
        vr = VR_kalman; i = fmi2True;
        expect("kalman", fmi2SetBoolean(c, &vr, 1, &i), fmi2OK);
        expect("R_v = 0", fmi2SetReal(c, rv, 4, zeros), fmi2OK);
        expect("enter init", fmi2EnterInitializationMode(c), fmi2OK);
        expect("exit init, no process noise", fmi2ExitInitializationMode(c), fmi2Error);
        expect("reset", fmi2Reset(c), fmi2OK);
    }
    vr = VR_method; i = 3;
    expect("method 3", fmi2SetInteger(c, &vr, 1, &i), fmi2OK);
    expect("enter init", fmi2EnterInitializationMode(c), fmi2OK);
    expect("exit init", fmi2ExitInitializationMode(c), fmi2OK);
    run(c, 0.0, 100, 0.02);
    expect("terminate", fmi2Terminate(c), fmi2OK);

    expect("enter init 2", fmi2EnterInitializationMode(c2), fmi2OK);
    expect("exit init 2", fmi2ExitInitializationMode(c2), fmi2OK);
    run(c2, 0.0, 100, 0.02);

    /* the settling mode on the conventional law: plans, the shield, a saved state */
    expect("reset 2", fmi2Reset(c2), fmi2OK);
    expect("setupExperiment 2", fmi2SetupExperiment(c2, fmi2False, 0.0, 0.0, fmi2True, 6.0),
           fmi2OK);
    vr = VR_method; i = 1;
    expect("method 1", fmi2SetInteger(c2, &vr, 1, &i), fmi2OK);
    vr = VR_T_u; x = 0.02;
    expect("T_u = T_y", fmi2SetReal(c2, &vr, 1, &x), fmi2OK);
    vr = VR_kalman; i = fmi2True;
    expect("kalman 2", fmi2SetBoolean(c2, &vr, 1, &i), fmi2OK);
    vr = VR_settle; i = fmi2True;
    expect("settle", fmi2SetBoolean(c2, &vr, 1, &i), fmi2OK);
    expect("enter init 3", fmi2EnterInitializationMode(c2), fmi2OK);
    expect("exit init 3", fmi2ExitInitializationMode(c2), fmi2OK);
    run_at_rest(c2, 0.0, 120, 0.02);
    fmi2FMUstate s4 = NULL;
    expect("get state (settling)", fmi2GetFMUstate(c2, &s4), fmi2OK);
    run_at_rest(c2, 2.4, 60, 0.02);
    expect("set state (settling)", fmi2SetFMUstate(c2, s4), fmi2OK);
    run_at_rest(c2, 2.4, 60, 0.02);
    expect("free state (settling)", fmi2FreeFMUstate(c2, &s4), fmi2OK);
    fmi2FreeInstance(c);
    fmi2FreeInstance(c2);
    if (warned_steps == 0) { printf("FAIL no step returned fmi2Warning\n"); failures++; }
    printf("settling mode acted in %d steps\n", settling_steps);
    printf("driver done, %d failures, %d steps warned\n", failures, warned_steps);
    return failures ? 1 : 0;
}
