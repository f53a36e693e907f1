/*
 * cosim_loop.c: the closed loop of cosim/host/loop.py over two native FMUs' FMI 2.0
 * functions, a whole scenario per call (see cosim_loop.h for what it does and why).
 *
 * Mirrors, call for call, cosim/host/fmus.py run_cosim with cosim/host/fmi.py's
 * FmuInstance (set-up: status worse than fmi2Warning fails; the loop's fast path:
 * any status but fmi2OK fails, fmi2Warning accepted from doStep) and
 * cosim/host/loop.py run_loop (the order of the calls, the times, the samples).
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cosim_loop.h"

/* ---- Logs ---------------------------------------------------------------------------- */

/* The last lines of one instance's log, and its last lines with a status worse than
 * fmi2Warning (the host's FmuCallError names those, else the last lines). */
typedef struct {
    char lines[CL_LOG_LINES][CL_LINE_SIZE];
    long long n_lines;
    char problems[CL_LOG_LINES][CL_LINE_SIZE];
    long long n_problems;
} ClLog;

/* cosim/host/fmi.py _STATUS */
static const char *status_label(int status, char *buf, size_t size) {
    static const char *const labels[] = {"OK", "Warning", "Discard", "Error", "Fatal", "Pending"};
    if (status >= 0 && status < 6) return labels[status];
    snprintf(buf, size, "%d", status);
    return buf;
}

/* The FMUs' logger: the message is a printf format (the FMUs double a '%' of their
 * text), formatted here as fmpy's logger proxy formats it. */
static void cl_logger(fmi2ComponentEnvironment env, fmi2String instance_name, fmi2Status status,
                      fmi2String category, fmi2String message, ...) {
    ClLog *log = (ClLog *)env;
    char text[CL_LINE_SIZE - 32], label_buf[16], *line;    /* "[label] " fits the rest */
    const char *label;
    va_list args;
    (void)instance_name;
    (void)category;
    if (!log) return;
    text[0] = '\0';
    if (message) {
        va_start(args, message);
        vsnprintf(text, sizeof text, message, args);
        va_end(args);
    }
    label = status_label((int)status, label_buf, sizeof label_buf);
    line = log->lines[log->n_lines % CL_LOG_LINES];
    snprintf(line, CL_LINE_SIZE, "[%s] %s", label, text);
    log->n_lines++;
    if (status != fmi2OK && status != fmi2Warning) {
        memcpy(log->problems[log->n_problems % CL_LOG_LINES], line, CL_LINE_SIZE);
        log->n_problems++;
    }
}

/* The lines the host's error is made of, oldest first, one per line. */
static void log_text(const ClLog *log, char *out, size_t size) {
    int problems = log->n_problems > 0;
    long long n = problems ? log->n_problems : log->n_lines;
    long long first = n > CL_LOG_LINES ? n - CL_LOG_LINES : 0;
    size_t used = 0;
    out[0] = '\0';
    for (long long i = first; i < n; i++) {
        const char *line = problems ? log->problems[i % CL_LOG_LINES]
                                    : log->lines[i % CL_LOG_LINES];
        int w = snprintf(out + used, size - used, "%s%s", used ? "\n" : "", line);
        if (w < 0 || (size_t)w >= size - used) return;
        used += (size_t)w;
    }
}

/* ---- Instances ------------------------------------------------------------------------ */

typedef struct {
    const ClFmu *fmu;
    int role;                   /* CL_PLANT, CL_CONTROLLER */
    fmi2Component component;
    int alive;                  /* instantiated, never fmi2Fatal: terminate and free it */
    double time;                /* s: as FmuInstance.time, for the error */
    fmi2CallbackFunctions callbacks;
    ClLog log;
} Instance;

/* A refused call: the result, from the instance's log. Returns CL_REFUSED. */
static int refused(Instance *in, const char *call, int status, ClResult *result) {
    if (status >= fmi2Fatal) in->alive = 0;        /* FMI: no call after fmi2Fatal */
    result->status = CL_REFUSED;
    result->instance = in->role;
    result->fmi_status = status;
    result->time = in->time;
    snprintf(result->call, sizeof result->call, "%s", call);
    log_text(&in->log, result->message, sizeof result->message);
    return CL_REFUSED;
}

static int bad_input(ClResult *result, const char *format, long long a, long long b) {
    result->status = CL_BAD_INPUT;
    snprintf(result->message, sizeof result->message, format, a, b);
    return CL_BAD_INPUT;
}

/* FmuInstance.instantiate: fmi2Instantiate, fmi2SetupExperiment, the parameters,
 * fmi2EnterInitializationMode, fmi2ExitInitializationMode; a status worse than
 * fmi2Warning fails. */
static int instantiate(Instance *in, const ClRun *run, ClResult *result) {
    const ClFmu *f = in->fmu;
    const fmi2ValueReference *vr = f->param_vr;
    const double *reals = f->param_real;
    const int *ints = f->param_int;
    fmi2Status s;
    in->time = run->start_time;
    in->callbacks.logger = cl_logger;
    in->callbacks.allocateMemory = calloc;
    in->callbacks.freeMemory = free;
    in->callbacks.stepFinished = NULL;
    in->callbacks.componentEnvironment = &in->log;
    in->component = f->fmi.instantiate(f->instance_name, fmi2CoSimulation, f->guid,
                                       f->resource_location, &in->callbacks, fmi2False, fmi2True);
    if (!in->component) return refused(in, "fmi2Instantiate", fmi2Fatal, result);
    in->alive = 1;
    s = f->fmi.setup_experiment(in->component, fmi2False, 0.0, run->start_time, fmi2True,
                                run->stop_time);
    if (s > fmi2Warning) return refused(in, "fmi2SetupExperiment", s, result);
    for (int i = 0; i < f->n_sets; i++) {
        size_t n = (size_t)f->set_count[i];
        const char *call;
        if (f->set_type[i] == CL_REAL) {
            call = "fmi2SetReal";
            s = f->fmi.set_real(in->component, vr, n, reals);
            reals += n;
        } else if (f->set_type[i] == CL_INTEGER) {
            call = "fmi2SetInteger";
            s = f->fmi.set_integer(in->component, vr, n, ints);
            ints += n;
        } else {
            call = "fmi2SetBoolean";
            s = f->fmi.set_boolean(in->component, vr, n, ints);
            ints += n;
        }
        vr += n;
        if (s > fmi2Warning) return refused(in, call, s, result);
    }
    s = f->fmi.enter_initialization_mode(in->component);
    if (s > fmi2Warning) return refused(in, "fmi2EnterInitializationMode", s, result);
    s = f->fmi.exit_initialization_mode(in->component);
    if (s > fmi2Warning) return refused(in, "fmi2ExitInitializationMode", s, result);
    return CL_OK;
}

/* FmuInstance.free: fmi2Terminate (its status ignored), fmi2FreeInstance. */
static void release(Instance *in) {
    if (!in->alive) return;
    in->alive = 0;
    in->fmu->fmi.terminate(in->component);
    in->fmu->fmi.free_instance(in->component);
}

/* ---- Reading a list of variables ------------------------------------------------------- */

/* A list split by type, as FmuInstance.getter: one call per type present, Real first. */
typedef struct {
    int n[3];
    fmi2ValueReference vr[3][CL_MAX_VALUES];
    int pos[3][CL_MAX_VALUES];          /* where each value goes in the list */
} Getter;

static int make_getter(const ClList *list, Getter *g) {
    memset(g->n, 0, sizeof g->n);
    for (int i = 0; i < list->n; i++) {
        int t = list->type[i];
        if (t < CL_REAL || t > CL_BOOLEAN) return 1;
        g->vr[t][g->n[t]] = list->vr[i];
        g->pos[t][g->n[t]++] = i;
    }
    return 0;
}

/* Read the list into out[0..n); returns CL_OK or CL_REFUSED. */
static int get_values(Instance *in, const Getter *g, double *out, ClResult *result) {
    fmi2Real reals[CL_MAX_VALUES];
    fmi2Integer ints[CL_MAX_VALUES];
    const ClFunctions *fmi = &in->fmu->fmi;
    fmi2Status s;
    if (g->n[CL_REAL]) {
        s = fmi->get_real(in->component, g->vr[CL_REAL], (size_t)g->n[CL_REAL], reals);
        if (s != fmi2OK) return refused(in, "fmi2GetReal", s, result);
        for (int i = 0; i < g->n[CL_REAL]; i++) out[g->pos[CL_REAL][i]] = reals[i];
    }
    if (g->n[CL_INTEGER]) {
        s = fmi->get_integer(in->component, g->vr[CL_INTEGER], (size_t)g->n[CL_INTEGER], ints);
        if (s != fmi2OK) return refused(in, "fmi2GetInteger", s, result);
        for (int i = 0; i < g->n[CL_INTEGER]; i++) out[g->pos[CL_INTEGER][i]] = (double)ints[i];
    }
    if (g->n[CL_BOOLEAN]) {
        s = fmi->get_boolean(in->component, g->vr[CL_BOOLEAN], (size_t)g->n[CL_BOOLEAN], ints);
        if (s != fmi2OK) return refused(in, "fmi2GetBoolean", s, result);
        for (int i = 0; i < g->n[CL_BOOLEAN]; i++) out[g->pos[CL_BOOLEAN][i]] = (double)ints[i];
    }
    return CL_OK;
}

/* ---- Checks of the description -------------------------------------------------------- */

static int bad_fmu(const ClFmu *f, const char *role, ClResult *result) {
    long long n = 0, reals = 0, ints = 0;
    if (!f->fmi.instantiate || !f->fmi.free_instance || !f->fmi.setup_experiment
        || !f->fmi.enter_initialization_mode || !f->fmi.exit_initialization_mode
        || !f->fmi.terminate || !f->fmi.set_real || !f->fmi.set_integer || !f->fmi.set_boolean
        || !f->fmi.get_real || !f->fmi.get_integer || !f->fmi.get_boolean || !f->fmi.do_step
        || !f->instance_name || !f->guid || !f->resource_location) {
        result->status = CL_BAD_INPUT;
        snprintf(result->message, sizeof result->message, "the %s's FMI functions or "
                 "instantiation arguments are incomplete (a NULL pointer)", role);
        return 1;
    }
    if (f->n_sets < 0 || f->n_sets > CL_MAX_VALUES
        || (f->n_sets && (!f->set_type || !f->set_count))) {
        result->status = CL_BAD_INPUT;
        snprintf(result->message, sizeof result->message, "the %s has %d parameter set calls: "
                 "expected 0 to %d, with their types and counts", role, f->n_sets, CL_MAX_VALUES);
        return 1;
    }
    for (int i = 0; i < f->n_sets; i++) {
        if (f->set_count[i] < 1 || f->set_type[i] < CL_REAL || f->set_type[i] > CL_BOOLEAN) {
            result->status = CL_BAD_INPUT;
            snprintf(result->message, sizeof result->message, "the %s's parameter set call %d "
                     "has type %d and %d values: expected a type 0 to 2 and at least one value",
                     role, i, f->set_type[i], f->set_count[i]);
            return 1;
        }
        n += f->set_count[i];
        if (f->set_type[i] == CL_REAL) reals += f->set_count[i];
        else ints += f->set_count[i];
    }
    if (n > CL_MAX_VALUES || (n && !f->param_vr) || (reals && !f->param_real)
        || (ints && !f->param_int)) {
        result->status = CL_BAD_INPUT;
        snprintf(result->message, sizeof result->message, "the %s has %lld parameters: expected "
                 "at most %d, with their value references and values", role, n, CL_MAX_VALUES);
        return 1;
    }
    return 0;
}

static int bad_list(const ClList *list, const char *what, ClResult *result) {
    if (list->n < 0 || list->n > CL_MAX_VALUES || (list->n && (!list->vr || !list->type))) {
        result->status = CL_BAD_INPUT;
        snprintf(result->message, sizeof result->message, "%d %s: expected 0 to %d, with their "
                 "value references and types", list->n, what, CL_MAX_VALUES);
        return 1;
    }
    for (int i = 0; i < list->n; i++)
        if (list->type[i] < CL_REAL || list->type[i] > CL_BOOLEAN) {
            result->status = CL_BAD_INPUT;
            snprintf(result->message, sizeof result->message, "%s: entry %d has type %d, not "
                     "0 (Real), 1 (Integer) or 2 (Boolean)", what, i, list->type[i]);
            return 1;
        }
    return 0;
}

int cl_columns(const ClRun *run) {
    return 2 + run->outputs.n + run->commands.n + run->diagnostics.n;
}

long long cl_max_ticks(void) { return CL_MAX_TICKS; }

size_t cl_message_size(void) { return CL_MESSAGE_SIZE; }

int cl_code(const char *name) {
    static const struct { const char *name; int code; } codes[] = {
        {"CL_OK", CL_OK}, {"CL_REFUSED", CL_REFUSED}, {"CL_BAD_INPUT", CL_BAD_INPUT},
        {"CL_PLANT", CL_PLANT}, {"CL_CONTROLLER", CL_CONTROLLER}, {"CL_REAL", CL_REAL},
        {"CL_INTEGER", CL_INTEGER}, {"CL_BOOLEAN", CL_BOOLEAN}};
    for (size_t i = 0; name && i < sizeof codes / sizeof codes[0]; i++)
        if (strcmp(codes[i].name, name) == 0) return codes[i].code;
    return -1;
}

size_t cl_run_size(void) { return sizeof(ClRun); }

size_t cl_result_size(void) { return sizeof(ClResult); }

/* Everything cl_run needs that is not an FMU's business; 0 or CL_BAD_INPUT. */
static int check_run(const ClRun *run, size_t capacity, const double *out, ClResult *result) {
    long long rows, need;
    if (!(run->n_ticks >= 1 && run->n_ticks <= CL_MAX_TICKS))
        return bad_input(result, "the run has %lld plant steps; this engine takes 1 to %lld "
                         "(shorten the run or raise T_plant)", run->n_ticks, CL_MAX_TICKS);
    if (!(run->ratio >= 1 && run->ratio <= CL_MAX_TICKS) || run->n_ticks % run->ratio != 0)
        return bad_input(result, "%lld plant steps are not a whole number of controller "
                         "steps of %lld plant steps each", run->n_ticks, run->ratio);
    if (!(run->delay_ticks >= 0 && run->delay_ticks <= run->n_ticks))
        return bad_input(result, "the master's delay of %lld plant steps is not between 0 and "
                         "the run's %lld", run->delay_ticks, run->n_ticks);
    if (!(run->T_plant > 0 && isfinite(run->T_plant) && run->T_y > 0 && isfinite(run->T_y)
          && isfinite(run->start_time) && isfinite(run->stop_time))) {
        result->status = CL_BAD_INPUT;
        snprintf(result->message, sizeof result->message, "the schedule's times must be "
                 "finite, its steps > 0 (T_plant = %.17g s, T_y = %.17g s, start %.17g s, stop "
                 "%.17g s)", run->T_plant, run->T_y, run->start_time, run->stop_time);
        return CL_BAD_INPUT;
    }
    if (bad_fmu(&run->plant, "plant", result) || bad_fmu(&run->controller, "controller", result)
        || bad_list(&run->outputs, "plant outputs", result)
        || bad_list(&run->commands, "controller commands", result)
        || bad_list(&run->diagnostics, "controller diagnostics", result))
        return CL_BAD_INPUT;
    if (run->commands.n < 1)
        return bad_input(result, "the controller has %lld commands U[1..n]: expected at least "
                         "%lld", (long long)run->commands.n, 1LL);
    if (run->n_meas < 0 || run->n_meas > CL_MAX_VALUES || (run->n_meas && (!run->meas_from
                                                                          || !run->meas_vr)))
        return bad_input(result, "%lld measurements: expected 0 to %lld, with their sources "
                         "and value references", run->n_meas, CL_MAX_VALUES);
    for (int i = 0; i < run->n_meas; i++)
        if (run->meas_from[i] < 0 || run->meas_from[i] >= run->outputs.n)
            return bad_input(result, "measurement %lld reads plant output %lld, which does not "
                             "exist", i, run->meas_from[i]);
    rows = run->n_ticks + 1;
    need = rows * cl_columns(run);
    if (!out || capacity < (size_t)need)
        return bad_input(result, out ? "the output buffer holds %lld values; the run needs "
                         "%lld (a row per plant step and one for the stop time)"
                         : "no output buffer (%lld values); the run needs %lld",
                         (long long)capacity, need);
    return CL_OK;
}

/* ---- The loop --------------------------------------------------------------------------- */

/* cosim/host/loop.py run_loop after run_cosim's instantiations. */
static int loop(const ClRun *run, Instance *plant, Instance *controller, double *out,
                double *pending, ClResult *result) {
    Getter outputs, commands, diagnostics;
    const int cols = cl_columns(run), n_y = run->outputs.n, n_U = run->commands.n;
    const int n_diag = run->diagnostics.n;
    double y[CL_MAX_VALUES], U[CL_MAX_VALUES], diag[CL_MAX_VALUES], meas[CL_MAX_VALUES];
    const ClFunctions *pf = &plant->fmu->fmi, *cf = &controller->fmu->fmi;
    long long head = 0;             /* the oldest pending command */
    fmi2Status s;
    make_getter(&run->outputs, &outputs);
    make_getter(&run->commands, &commands);
    make_getter(&run->diagnostics, &diagnostics);
    memset(U, 0, sizeof U);
    memset(diag, 0, sizeof diag);
    if (get_values(plant, &outputs, y, result)) return CL_REFUSED;
    for (long long k = 0; k < run->n_ticks; k++) {
        const double t = run->start_time + (double)k * run->T_plant;
        const int j = (int)(k % run->ratio);
        double u, *row = out + k * cols;
        if (j == 0) {
            for (int i = 0; i < run->n_meas; i++) meas[i] = y[run->meas_from[i]];
            if (run->n_meas) {
                s = cf->set_real(controller->component, run->meas_vr, (size_t)run->n_meas, meas);
                if (s != fmi2OK) return refused(controller, "fmi2SetReal", s, result);
            }
            controller->time = t;
            s = cf->do_step(controller->component, t, run->T_y, fmi2True);
            if (s > fmi2Warning) return refused(controller, "fmi2DoStep", s, result);
            controller->time = t + run->T_y;
            if (get_values(controller, &commands, U, result)
                || get_values(controller, &diagnostics, diag, result))
                return CL_REFUSED;
        }
        u = U[(j * n_U) / run->ratio];          /* Schedule.output_index */
        if (run->delay_ticks) {                 /* the deque of loop.py, as a ring */
            double late = pending[head];
            pending[head] = u;
            head = (head + 1) % run->delay_ticks;
            u = late;
        }
        row[0] = t;
        row[1] = u;
        memcpy(row + 2, y, (size_t)n_y * sizeof *y);
        memcpy(row + 2 + n_y, U, (size_t)n_U * sizeof *U);
        memcpy(row + 2 + n_y + n_U, diag, (size_t)n_diag * sizeof *diag);
        s = pf->set_real(plant->component, &run->plant_u, 1, &u);
        if (s != fmi2OK) return refused(plant, "fmi2SetReal", s, result);
        plant->time = t;
        s = pf->do_step(plant->component, t, run->T_plant, fmi2True);
        if (s > fmi2Warning) return refused(plant, "fmi2DoStep", s, result);
        plant->time = t + run->T_plant;
        if (get_values(plant, &outputs, y, result)) return CL_REFUSED;
    }
    {
        double *row = out + run->n_ticks * cols;
        row[0] = run->start_time + (double)run->n_ticks * run->T_plant;
        row[1] = NAN;
        memcpy(row + 2, y, (size_t)n_y * sizeof *y);
        memcpy(row + 2 + n_y, U, (size_t)n_U * sizeof *U);
        memcpy(row + 2 + n_y + n_U, diag, (size_t)n_diag * sizeof *diag);
    }
    return CL_OK;
}

int cl_run(const ClRun *run, double *out, size_t capacity, ClResult *result) {
    Instance *plant, *controller;
    double *pending = NULL;
    int status;
    if (!result) return CL_BAD_INPUT;
    memset(result, 0, sizeof *result);
    if (!run) {
        result->status = CL_BAD_INPUT;
        snprintf(result->message, sizeof result->message, "no run (a NULL description)");
        return CL_BAD_INPUT;
    }
    if (check_run(run, capacity, out, result)) return CL_BAD_INPUT;
    /* The instances and their logs on the heap (7 kB each): not the caller's stack. */
    plant = (Instance *)calloc(2, sizeof *plant);
    if (run->delay_ticks) pending = (double *)calloc((size_t)run->delay_ticks, sizeof *pending);
    if (!plant || (run->delay_ticks && !pending)) {
        free(plant);
        free(pending);
        return bad_input(result, "out of memory for a run of %lld plant steps (delay %lld)",
                         run->n_ticks, run->delay_ticks);
    }
    controller = plant + 1;
    plant->fmu = &run->plant;
    plant->role = CL_PLANT;
    controller->fmu = &run->controller;
    controller->role = CL_CONTROLLER;
    status = instantiate(plant, run, result);
    if (status == CL_OK) status = instantiate(controller, run, result);
    if (status == CL_OK) status = loop(run, plant, controller, out, pending, result);
    release(controller);
    release(plant);
    free(pending);
    free(plant);
    if (status == CL_OK) result->status = CL_OK;
    return status;
}
