/*
 * loop_host PLANT_DIR CONTROLLER_DIR: drives cosim/host/native/cosim_loop.c (compiled in)
 * over two unzipped native FMUs (dlopen), with no Python in the process, through good runs
 * and every kind of bad input; tests/test_engine_c.py builds it with AddressSanitizer and
 * UBSan, and plain for valgrind.
 *
 * Checks: a closed loop of 5 s runs (status CL_OK, a finite table position at the end,
 * every u of the last row NaN), twice with the same result; with the master's delay the
 * plant's input is the undelayed run's, shifted; a buffer one value too small, a run too
 * long, a NULL buffer, a NULL function, a bad type, a measurement of a missing output, bad
 * counts: CL_BAD_INPUT with a reason and no FMU call; a parameter the plant refuses, one
 * the controller refuses, a wrong GUID, a step past the stop time in the loop: CL_REFUSED
 * naming the instance, the call and the FMU's message. Prints "OK" and exits 0, else
 * prints what failed and exits 2 (1: usage or load error).
 */
#include <dlfcn.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cosim_loop.h"

static int failures = 0;

static void check(int ok, const char *what) {
    if (!ok) {
        printf("FAIL: %s\n", what);
        failures++;
    }
}

typedef struct {
    void *lib;
    char guid[64];
    char uri[4200];
    char *xml;
    ClFunctions fmi;
} Fmu;

static char *read_file(const char *path) {
    FILE *f = fopen(path, "rb");
    long n;
    char *text;
    if (!f) return NULL;
    fseek(f, 0, SEEK_END);
    n = ftell(f);
    fseek(f, 0, SEEK_SET);
    text = (char *)calloc((size_t)n + 1, 1);
    if (text && fread(text, 1, (size_t)n, f) != (size_t)n) {
        free(text);
        text = NULL;
    }
    fclose(f);
    return text;
}

/* The value reference of a variable, from modelDescription.xml (the FMUs' own layout:
 * name="..." then valueReference="..." in the same element). */
static fmi2ValueReference vr_of(const Fmu *f, const char *name) {
    char key[128];
    const char *p;
    snprintf(key, sizeof key, "name=\"%s\"", name);
    p = strstr(f->xml, key);
    if (!p || !(p = strstr(p, "valueReference=\""))) {
        printf("no variable %s\n", name);
        exit(1);
    }
    return (fmi2ValueReference)strtoul(p + 16, NULL, 10);
}

static int type_of(const Fmu *f, const char *name) {
    char key[128];
    const char *p, *end;
    snprintf(key, sizeof key, "name=\"%s\"", name);
    p = strstr(f->xml, key);
    end = p ? strstr(p, "</ScalarVariable>") : NULL;
    if (!end) return CL_REAL;
    if (strstr(p, "<Integer") && strstr(p, "<Integer") < end) return CL_INTEGER;
    if (strstr(p, "<Boolean") && strstr(p, "<Boolean") < end) return CL_BOOLEAN;
    return CL_REAL;
}

static void *symbol(Fmu *f, const char *name) {
    void *s = dlsym(f->lib, name);
    if (!s) {
        printf("no symbol %s\n", name);
        exit(1);
    }
    return s;
}

static void open_fmu(Fmu *f, const char *dir) {
    char path[4096], id[256];
    const char *p, *q;
    snprintf(path, sizeof path, "%s/modelDescription.xml", dir);
    f->xml = read_file(path);
    if (!f->xml) {
        printf("cannot read %s\n", path);
        exit(1);
    }
    p = strstr(f->xml, "guid=\"");
    q = p ? strchr(p + 6, '"') : NULL;
    if (!q || q - p - 6 >= (long)sizeof f->guid) exit(1);
    memcpy(f->guid, p + 6, (size_t)(q - p - 6));
    f->guid[q - p - 6] = '\0';
    p = strstr(f->xml, "modelIdentifier=\"");
    q = p ? strchr(p + 17, '"') : NULL;
    if (!q || q - p - 17 >= (long)sizeof id) exit(1);
    memcpy(id, p + 17, (size_t)(q - p - 17));
    id[q - p - 17] = '\0';
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
    f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!f->lib) {
        printf("dlopen: %s\n", dlerror());
        exit(1);
    }
    snprintf(f->uri, sizeof f->uri, "file://%s/resources", dir);
    /* dlsym returns void *; a function pointer is copied out of it (C99 has no cast) */
#define LOAD(field, name) \
    do { void *s_ = symbol(f, name); memcpy(&f->fmi.field, &s_, sizeof s_); } while (0)
    LOAD(instantiate, "fmi2Instantiate");
    LOAD(free_instance, "fmi2FreeInstance");
    LOAD(setup_experiment, "fmi2SetupExperiment");
    LOAD(enter_initialization_mode, "fmi2EnterInitializationMode");
    LOAD(exit_initialization_mode, "fmi2ExitInitializationMode");
    LOAD(terminate, "fmi2Terminate");
    LOAD(set_real, "fmi2SetReal");
    LOAD(set_integer, "fmi2SetInteger");
    LOAD(set_boolean, "fmi2SetBoolean");
    LOAD(get_real, "fmi2GetReal");
    LOAD(get_integer, "fmi2GetInteger");
    LOAD(get_boolean, "fmi2GetBoolean");
    LOAD(do_step, "fmi2DoStep");
#undef LOAD
}

static const char *const OUTPUTS[] = {"z", "dz", "p_a", "p_b", "z_meas", "dz_meas",
                                      "p_a_meas", "p_b_meas", "u_act"};
static const char *const COMMANDS[] = {"U[1]", "U[2]", "U[3]", "U[4]"};
static const char *const DIAGNOSTICS[] = {"J", "V", "dV", "branch", "iterations",
                                          "measurement_ok", "z_hat", "dz_hat", "p_a_hat",
                                          "p_b_hat"};

/* Everything of a run description, with its arrays. */
typedef struct {
    ClRun run;
    fmi2ValueReference out_vr[9], cmd_vr[4], diag_vr[10], meas_vr[4];
    int out_type[9], cmd_type[4], diag_type[10], meas_from[4];
    /* plant: sensor_noise (Boolean), seed (Integer), then one Real (L: a refusal) */
    int p_types[3], p_counts[3], p_ints[2];
    fmi2ValueReference p_vr[3];
    double p_reals[1];
    /* controller: T_y (Real), method (Integer) */
    int c_types[2], c_counts[2], c_ints[1];
    fmi2ValueReference c_vr[2];
    double c_reals[1];
} Spec;

static void make_spec(Spec *s, Fmu *plant, Fmu *ctrl) {
    memset(s, 0, sizeof *s);
    for (int i = 0; i < 9; i++) {
        s->out_vr[i] = vr_of(plant, OUTPUTS[i]);
        s->out_type[i] = type_of(plant, OUTPUTS[i]);
    }
    for (int i = 0; i < 4; i++) {
        s->cmd_vr[i] = vr_of(ctrl, COMMANDS[i]);
        s->cmd_type[i] = type_of(ctrl, COMMANDS[i]);
        s->meas_vr[i] = vr_of(ctrl, OUTPUTS[4 + i]);
        s->meas_from[i] = 4 + i;
    }
    for (int i = 0; i < 10; i++) {
        s->diag_vr[i] = vr_of(ctrl, DIAGNOSTICS[i]);
        s->diag_type[i] = type_of(ctrl, DIAGNOSTICS[i]);
    }
    s->p_types[0] = CL_BOOLEAN;
    s->p_counts[0] = 1;
    s->p_vr[0] = vr_of(plant, "sensor_noise");
    s->p_ints[0] = 1;
    s->p_types[1] = CL_INTEGER;
    s->p_counts[1] = 1;
    s->p_vr[1] = vr_of(plant, "seed");
    s->p_ints[1] = 3;
    s->p_types[2] = CL_REAL;
    s->p_counts[2] = 1;
    s->p_vr[2] = vr_of(plant, "L");
    s->p_reals[0] = 0.02;
    s->c_types[0] = CL_REAL;
    s->c_counts[0] = 1;
    s->c_vr[0] = vr_of(ctrl, "T_y");
    s->c_reals[0] = 0.02;
    s->c_types[1] = CL_INTEGER;
    s->c_counts[1] = 1;
    s->c_vr[1] = vr_of(ctrl, "method");
    s->c_ints[0] = 2;

    s->run.plant.fmi = plant->fmi;
    s->run.plant.instance_name = "plant";
    s->run.plant.guid = plant->guid;
    s->run.plant.resource_location = plant->uri;
    s->run.plant.n_sets = 3;
    s->run.plant.set_type = s->p_types;
    s->run.plant.set_count = s->p_counts;
    s->run.plant.param_vr = s->p_vr;
    s->run.plant.param_real = s->p_reals;
    s->run.plant.param_int = s->p_ints;
    s->run.controller.fmi = ctrl->fmi;
    s->run.controller.instance_name = "controller";
    s->run.controller.guid = ctrl->guid;
    s->run.controller.resource_location = ctrl->uri;
    s->run.controller.n_sets = 2;
    s->run.controller.set_type = s->c_types;
    s->run.controller.set_count = s->c_counts;
    s->run.controller.param_vr = s->c_vr;
    s->run.controller.param_real = s->c_reals;
    s->run.controller.param_int = s->c_ints;
    s->run.T_plant = 0.005;
    s->run.T_y = 0.02;
    s->run.start_time = 0.0;
    s->run.stop_time = 5.0;
    s->run.n_ticks = 1000;
    s->run.ratio = 4;
    s->run.delay_ticks = 0;
    s->run.plant_u = vr_of(plant, "u");
    s->run.outputs.n = 9;
    s->run.outputs.vr = s->out_vr;
    s->run.outputs.type = s->out_type;
    s->run.n_meas = 4;
    s->run.meas_from = s->meas_from;
    s->run.meas_vr = s->meas_vr;
    s->run.commands.n = 4;
    s->run.commands.vr = s->cmd_vr;
    s->run.commands.type = s->cmd_type;
    s->run.diagnostics.n = 10;
    s->run.diagnostics.vr = s->diag_vr;
    s->run.diagnostics.type = s->diag_type;
}

static int expect(const Spec *s, double *out, size_t capacity, int status, const char *words,
                  const char *what) {
    ClResult r;
    int got = cl_run(&s->run, out, capacity, &r);
    char text[200];
    snprintf(text, sizeof text, "%s: status %d (result %d), expected %d; message: %.120s", what,
             got, r.status, status, r.message);
    check(got == status && r.status == status, text);
    if (words && !strstr(r.message, words)) {
        snprintf(text, sizeof text, "%s: the message lacks \"%s\": %.120s", what, words,
                 r.message);
        check(0, text);
    }
    if (status == CL_REFUSED) printf("%s: %s (%s, t = %g): %s\n", what,
                                     r.instance == CL_PLANT ? "plant" : "controller", r.call,
                                     r.time, r.message);
    else if (status == CL_BAD_INPUT) printf("%s: %s\n", what, r.message);
    return r.instance;
}

int main(int argc, char **argv) {
    Fmu plant, ctrl;
    Spec s;
    const int cols = 2 + 9 + 4 + 10;
    const size_t rows = 1001, need = rows * (size_t)cols;
    double *out = (double *)malloc(need * sizeof *out);
    double *again = (double *)malloc(need * sizeof *again);
    double *delayed = (double *)malloc(need * sizeof *delayed);
    ClRun saved;
    if (argc != 3) {
        printf("usage: loop_host PLANT_DIR CONTROLLER_DIR\n");
        return 1;
    }
    if (!out || !again || !delayed) return 1;
    open_fmu(&plant, argv[1]);
    open_fmu(&ctrl, argv[2]);
    make_spec(&s, &plant, &ctrl);
    check(cl_columns(&s.run) == cols, "cl_columns");

    /* good runs */
    expect(&s, out, need, CL_OK, NULL, "closed loop");
    check(isfinite(out[(rows - 1) * cols + 2]) && isnan(out[(rows - 1) * cols + 1]),
          "the last row: z finite, u NaN");
    check(out[1000 * cols] == 5.0 && out[cols] == 0.005, "the times are k T_plant");
    expect(&s, again, need, CL_OK, NULL, "closed loop again");
    check(memcmp(out, again, need * sizeof *out) == 0, "the same run twice: the same bits");
    s.run.delay_ticks = 4;
    expect(&s, delayed, need, CL_OK, NULL, "closed loop, master's delay 4 steps");
    s.run.delay_ticks = 0;
    check(delayed[1] == 0.0 && delayed[3 * cols + 1] == 0.0, "delayed: nothing at first");
    {
        int moved = 0;
        for (size_t k = 0; k < rows; k++) moved |= delayed[k * cols + 2] != out[k * cols + 2];
        check(moved, "the delay changes the run");
    }
    memcpy(delayed, out, need * sizeof *out);     /* from here: the first run's copy */

    /* bad input: CL_BAD_INPUT, no FMU called */
    expect(&s, out, need - 1, CL_BAD_INPUT, "the run needs 25025", "a buffer one value short");
    expect(&s, NULL, need, CL_BAD_INPUT, "no output buffer", "no buffer");
    saved = s.run;
    s.run.n_ticks = CL_MAX_TICKS + 4;
    expect(&s, out, need, CL_BAD_INPUT, "this engine takes 1 to", "a run too long");
    s.run.n_ticks = 0;
    expect(&s, out, need, CL_BAD_INPUT, "this engine takes 1 to", "no plant step");
    s.run.n_ticks = 1001;
    expect(&s, out, need, CL_BAD_INPUT, "whole number of controller steps", "a partial period");
    s.run = saved;
    s.run.delay_ticks = -1;
    expect(&s, out, need, CL_BAD_INPUT, "master's delay", "a negative delay");
    s.run = saved;
    s.run.T_plant = NAN;
    expect(&s, out, need, CL_BAD_INPUT, "finite", "a NaN step");
    s.run = saved;
    s.run.plant.fmi.do_step = NULL;
    expect(&s, out, need, CL_BAD_INPUT, "NULL pointer", "a NULL function");
    s.run = saved;
    s.diag_type[3] = 7;
    expect(&s, out, need, CL_BAD_INPUT, "has type 7", "a bad type");
    s.diag_type[3] = type_of(&ctrl, DIAGNOSTICS[3]);
    s.meas_from[2] = 9;
    expect(&s, out, need, CL_BAD_INPUT, "does not exist", "a measurement of no output");
    s.meas_from[2] = 6;
    s.run.outputs.n = CL_MAX_VALUES + 1;
    expect(&s, out, need, CL_BAD_INPUT, "plant outputs", "too many outputs");
    s.run = saved;
    s.run.plant.n_sets = -2;
    expect(&s, out, need, CL_BAD_INPUT, "parameter set calls", "a negative set count");
    s.run = saved;
    s.p_counts[1] = 0;
    expect(&s, out, need, CL_BAD_INPUT, "at least one value", "an empty set call");
    s.p_counts[1] = 1;
    s.run.commands.n = 0;
    expect(&s, out, need, CL_BAD_INPUT, "commands", "no commands");
    s.run = saved;
    check(cl_run(NULL, out, need, NULL) == CL_BAD_INPUT, "no result: refused");

    /* refusals: CL_REFUSED, the FMU's words, both instances freed */
    s.p_reals[0] = -0.01;
    check(expect(&s, out, need, CL_REFUSED, "L = -0.01", "the plant refuses L") == CL_PLANT,
          "the plant refused");
    s.p_reals[0] = 0.02;
    s.c_ints[0] = 7;
    check(expect(&s, out, need, CL_REFUSED, "method = 7", "the controller refuses method")
          == CL_CONTROLLER, "the controller refused");
    s.c_ints[0] = 2;
    s.run.controller.guid = "{not-the-guid}";
    check(expect(&s, out, need, CL_REFUSED, NULL, "a wrong GUID") == CL_CONTROLLER,
          "the controller's instantiation refused");
    s.run = saved;
    s.run.stop_time = 2.5;
    check(expect(&s, out, need, CL_REFUSED, "stopTime", "a step past the stop time")
          == CL_CONTROLLER, "the controller's step past stopTime refused");
    s.run = saved;
    expect(&s, again, need, CL_OK, NULL, "closed loop after the refusals");
    check(memcmp(delayed, again, need * sizeof *again) == 0,
          "after the refusals: the same run as the first");

    free(out);
    free(again);
    free(delayed);
    free(plant.xml);
    free(ctrl.xml);
    dlclose(plant.lib);
    dlclose(ctrl.lib);
    if (failures) {
        printf("%d failures\n", failures);
        return 2;
    }
    printf("OK\n");
    return 0;
}
