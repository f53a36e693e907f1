/*
 * model.c of the native PneumaticIsolationTableMPC FMU: the closed loop of the
 * PneumaticIsolationTable (plant) and the MultirateMPCController in one FMU, coupled
 * as the co-simulation master couples the two FMUs (cosim/host/loop.py,
 * cosim/host/schedule.py):
 *
 *   time is start + k T_plant for the integer tick k (never a running sum);
 *   at every tick k with k mod r = 0 (r = T_y / T_plant), controller first: the
 *   plant's measured outputs at that instant become the controller's inputs, the
 *   controller steps over [t, t + T_y) (one measurement, one decision);
 *   over each tick the plant gets u = U[(k mod r) N / r + 1] of the last decision
 *   (no delay added: the loop's delay is the plant's L) and f_d of this FMU.
 *
 * The decision at a measurement instant is taken at the end of the step that
 * reaches it (and at initialization for the start time), so the outputs at every
 * communication point are those the master records there: the plant's outputs,
 * the decision in force and u, the command over the next plant step.
 *
 * Both parts are their own FMU's model.c, unchanged, each compiled in a
 * translation unit of its own with its own config.h (part.c; parts.h is their
 * interface); this file wires them by name from the generated tables
 * (FMU_CONST_PLANT_NAME, FMU_CONST_CONTROLLER_NAME, ... of closed_loop_fmu/table.py).
 *
 * ModelData is the wiring and the tick count, then the two parts' bytes, then a
 * copy of them: a step of several ticks is taken on the live parts with the copy
 * kept, so that a step the plant refuses half-way leaves everything as it was.
 * Nothing is a pointer: each part's address is computed from the base on each call,
 * so a saved state is a byte copy.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "fmu_model.h"
#include "parts.h"

#define N_MEAS FMU_CONST_MEASUREMENTS_LENGTH
#define N_COMMANDS FMU_CONST_COMMANDS_LENGTH
#define ALIGN 16
/* A communication step may take at most this many plant steps: more is refused (a
 * host that means it steps again), so that no step runs for minutes. */
#define MAX_TICKS 1000000LL

typedef struct {
    /* the wiring: part value references (-1: none), recomputed, never trusted */
    int plant_vr[N_VARIABLES], controller_vr[N_VARIABLES];
    int plant_u, meas_out[N_MEAS], meas_in[N_MEAS], commands[N_COMMANDS];
    /* from the parameters (model_setup) */
    int ready;
    int ratio;                      /* r = T_y / T_plant */
    double start_time, T_plant, T_y;
    /* dynamic */
    long long tick;                 /* plant steps since the start time */
} Loop;

struct ModelData {
    Loop loop;
    /* then, at parts_offset(): the plant part, the controller part, the copy of both */
};

static size_t round_up(size_t n) { return (n + ALIGN - 1) / ALIGN * ALIGN; }
static size_t parts_offset(void) { return round_up(sizeof(ModelData)); }
static size_t parts_size(void) {
    return round_up(cl_plant_size()) + round_up(cl_controller_size());
}

size_t model_data_size(void) { return parts_offset() + 2 * parts_size(); }

static unsigned char *parts(ModelData *m) { return (unsigned char *)m + parts_offset(); }
static cl_plant_Part *plant(ModelData *m) { return (cl_plant_Part *)parts(m); }
static cl_controller_Part *controller(ModelData *m) {
    return (cl_controller_Part *)(parts(m) + round_up(cl_plant_size()));
}
static unsigned char *copy(ModelData *m) { return parts(m) + parts_size(); }

/* ---- Wiring ------------------------------------------------------------------------ */

static int missing(char *why, size_t size, const char *part, const char *name) {
    if (why)
        snprintf(why, size, "internal: the %s has no variable %s (rebuild the FMU)", part, name);
    return 1;
}

/* The part value references of the closed loop's variables and of the wires. */
static int wire(Loop *L, char *why, size_t size) {
    for (int vr = 0; vr < N_VARIABLES; vr++) {
        const char *p = FMU_CONST_PLANT_NAME[vr], *c = FMU_CONST_CONTROLLER_NAME[vr];
        L->plant_vr[vr] = p[0] ? cl_plant_find(p) : -1;
        L->controller_vr[vr] = c[0] ? cl_controller_find(c) : -1;
        if (p[0] && L->plant_vr[vr] < 0) return missing(why, size, "plant", p);
        if (c[0] && L->controller_vr[vr] < 0) return missing(why, size, "controller", c);
    }
    L->plant_u = cl_plant_find(FMU_CONST_PLANT_INPUT[0]);
    if (L->plant_u < 0) return missing(why, size, "plant", FMU_CONST_PLANT_INPUT[0]);
    for (int i = 0; i < N_MEAS; i++) {
        L->meas_out[i] = cl_plant_find(FMU_CONST_MEASUREMENTS[i]);
        L->meas_in[i] = cl_controller_find(FMU_CONST_MEASUREMENTS[i]);
        if (L->meas_out[i] < 0) return missing(why, size, "plant", FMU_CONST_MEASUREMENTS[i]);
        if (L->meas_in[i] < 0) return missing(why, size, "controller", FMU_CONST_MEASUREMENTS[i]);
    }
    for (int j = 0; j < N_COMMANDS; j++) {
        L->commands[j] = cl_controller_find(FMU_CONST_COMMANDS[j]);
        if (L->commands[j] < 0) return missing(why, size, "controller", FMU_CONST_COMMANDS[j]);
    }
    return 0;
}

/* Each part's parameters: the closed loop's value where it has the parameter, else
 * the part's start value (T_step = 0: the controller is stepped every T_y;
 * extra_delay = 0: nothing delays its commands). */
static void set_part_parameters(ModelData *m, const double *v) {
    const Loop *L = &m->loop;
    double *pv = cl_plant_values(plant(m)), *cv = cl_controller_values(controller(m));
    for (int pvr = 0; pvr < cl_plant_count(); pvr++)
        if (cl_plant_is_parameter(pvr)) pv[pvr] = cl_plant_start_value(pvr);
    for (int cvr = 0; cvr < cl_controller_count(); cvr++)
        if (cl_controller_is_parameter(cvr)) cv[cvr] = cl_controller_start_value(cvr);
    for (int vr = 0; vr < N_VARIABLES; vr++) {
        if (fmu_variable((unsigned int)vr)->causality != FMU_PARAMETER) continue;
        if (L->plant_vr[vr] >= 0) pv[L->plant_vr[vr]] = v[vr];
        if (L->controller_vr[vr] >= 0) cv[L->controller_vr[vr]] = v[vr];
    }
}

/* The command over tick k: U[(k mod r) N / r + 1] (Schedule.output_index). */
static double command(ModelData *m, long long k) {
    const Loop *L = &m->loop;
    int j = (int)(((k % L->ratio) * N_COMMANDS) / L->ratio);
    return cl_controller_values(controller(m))[L->commands[j]];
}

/* ---- Setup ----------------------------------------------------------------------------- */

void model_set_start_values(ModelData *m) {
    wire(&m->loop, NULL, 0);       /* cannot fail for a consistent build; setup says if it does */
    cl_plant_start(plant(m));
    cl_controller_start(controller(m));
}

/* The closed loop's own joint checks: T_y / T_plant and T_y / (N T_plant) whole. */
static int check_rates(Loop *L, const double *v, char *why, size_t size) {
    char a[40], b[40], c[40];
    long long r, per_command;
    double T_plant = v[VR_T_plant], T_y = v[VR_T_y];
    fmu_repr(T_plant, a, sizeof a);
    fmu_repr(T_y, b, sizeof b);
    if (!fmu_whole_multiple(T_y, T_plant, &r) || r < 1) {
        snprintf(why, size, "T_y = %s s is not a positive integer multiple of T_plant = %s s "
                 "(the plant's step)", b, a);
        return 1;
    }
    if (r > MAX_TICKS) {
        snprintf(why, size, "T_y = %s s is more than %lld steps of T_plant = %s s", b,
                 MAX_TICKS, a);
        return 1;
    }
    if (!fmu_whole_multiple(T_y / N_COMMANDS, T_plant, &per_command) || per_command < 1) {
        fmu_repr(T_y / N_COMMANDS, c, sizeof c);
        snprintf(why, size, "T_plant = %s s must divide T_y / N = %s s, the time each of the "
                 "controller's commands U[1..%d] holds (T_y = %s s)", a, c, N_COMMANDS, b);
        return 1;
    }
    L->ratio = (int)r;
    L->T_plant = T_plant;
    L->T_y = T_y;
    return 0;
}

/* The controller measures the plant at tick L->tick and decides (controller first). */
static int decide(FmuInstance *fmu, ModelData *m, char *why, size_t size) {
    const Loop *L = &m->loop;
    double *pv = cl_plant_values(plant(m)), *cv = cl_controller_values(controller(m));
    double t = L->start_time + (double)L->tick * L->T_plant;
    char part[512];
    for (int i = 0; i < N_MEAS; i++) cv[L->meas_in[i]] = pv[L->meas_out[i]];
    if (cl_controller_step(fmu, controller(m), t, L->T_y, part, sizeof part)) {
        snprintf(why, size, "controller at t = %.17g s: %s", t, part);
        return 1;
    }
    cl_controller_outputs(fmu, controller(m));
    return 0;
}

/* A stop time off the plant's step grid cannot be reached: say so now. */
static void check_experiment(FmuInstance *fmu, const Loop *L) {
    int defined = 0;
    double start = fmu_start_time(fmu), stop = fmu_stop_time(fmu, &defined);
    if (defined && !fmu_whole_multiple(stop - start, L->T_plant, NULL)) {
        char a[40], b[40];
        fmu_repr(stop, a, sizeof a);
        fmu_repr(L->T_plant, b, sizeof b);
        fmu_log(fmu, FMU_LOG_WARNING, "stopTime = %s s is not startTime + a multiple of "
                "T_plant = %s s (every step is a whole multiple of it): the last step that can "
                "be made ends at %.6g s, a step to stopTime will be refused", a, b,
                start + floor((stop - start) / L->T_plant) * L->T_plant);
    }
}

int model_setup(FmuInstance *fmu, ModelData *m, const double *v, double start_time,
                char *why, size_t why_size) {
    Loop *L = &m->loop;
    char part[512];
    L->ready = 0;
    if (wire(L, why, why_size)) return 1;
    cl_plant_start(plant(m));
    cl_controller_start(controller(m));
    set_part_parameters(m, v);
    /* The controller's joint checks first: they say more than the closed loop's. */
    if (cl_controller_setup(fmu, controller(m), start_time, part, sizeof part)) {
        snprintf(why, why_size, "controller: %s", part);
        return 1;
    }
    if (check_rates(L, v, why, why_size)) return 1;
    if (cl_plant_setup(fmu, plant(m), start_time, part, sizeof part)) {
        snprintf(why, why_size, "plant: %s", part);
        return 1;
    }
    cl_plant_outputs(fmu, plant(m));     /* the measurements at the start time */
    L->start_time = start_time;
    L->tick = 0;
    if (decide(fmu, m, why, why_size)) return 1;
    L->ready = 1;
    check_experiment(fmu, L);
    return 0;
}

void model_calculate_outputs(FmuInstance *fmu, ModelData *m, double *v) {
    const Loop *L = &m->loop;
    const double *pv = cl_plant_values(plant(m)), *cv = cl_controller_values(controller(m));
    (void)fmu;
    for (int vr = 0; vr < N_VARIABLES; vr++) {
        if (fmu_variable((unsigned int)vr)->causality != FMU_OUTPUT) continue;
        if (L->plant_vr[vr] >= 0) v[vr] = pv[L->plant_vr[vr]];
        else if (L->controller_vr[vr] >= 0) v[vr] = cv[L->controller_vr[vr]];
    }
    v[VR_u] = command(m, L->tick);
}

/* ---- The step ------------------------------------------------------------------------ */

FmuStepResult model_do_step(FmuInstance *fmu, ModelData *m, const double *v, double t, double h,
                            char *why, size_t why_size) {
    Loop *L = &m->loop;
    long long k = 0, tick0 = L->tick;
    int whole = fmu_whole_multiple(h, L->T_plant, &k);
    char part[512];
    double *pv = cl_plant_values(plant(m));
    (void)t;                    /* = start + tick T_plant, within the layer's tolerance */
    if (!whole || k < 1 || k > MAX_TICKS) {
        char a[40], b[40];
        fmu_repr(h, a, sizeof a);
        fmu_repr(L->T_plant, b, sizeof b);
        if (whole && k > MAX_TICKS)
            snprintf(why, why_size, "communicationStepSize = %s s is more than %lld steps of "
                     "T_plant = %s s; take shorter steps", a, MAX_TICKS, b);
        else
            snprintf(why, why_size, "communicationStepSize = %s s must be a whole multiple of "
                     "T_plant = %s s (the plant's step inside the closed loop)", a, b);
        return FMU_STEP_DISCARD;
    }
    if (k > 1) memcpy(copy(m), parts(m), parts_size());
    for (long long j = 0; j < k; j++) {
        double tp = L->start_time + (double)L->tick * L->T_plant;
        int failed;
        for (int vr = 0; vr < N_VARIABLES; vr++)       /* this FMU's inputs: f_d */
            if (fmu_variable((unsigned int)vr)->causality == FMU_INPUT && L->plant_vr[vr] >= 0)
                pv[L->plant_vr[vr]] = v[vr];
        pv[L->plant_u] = command(m, L->tick);
        failed = cl_plant_step(fmu, plant(m), tp, L->T_plant, part, sizeof part);
        if (failed) {
            snprintf(why, why_size, "plant at t = %.17g s: %s", tp, part);
        } else {
            cl_plant_outputs(fmu, plant(m));
            L->tick++;
            failed = L->tick % L->ratio == 0 && decide(fmu, m, why, why_size);
        }
        if (failed) {
            /* the plant leaves a refused step undone itself; earlier ticks are undone here */
            if (k > 1) memcpy(parts(m), copy(m), parts_size());
            L->tick = tick0;
            return FMU_STEP_DISCARD;
        }
    }
    return FMU_STEP_OK;
}

void model_parameter_changed(ModelData *m, const double *v, unsigned int vr) {
    const Loop *L = &m->loop;
    if (L->plant_vr[vr] >= 0) {
        cl_plant_values(plant(m))[L->plant_vr[vr]] = v[vr];
        cl_plant_parameter_changed(plant(m), L->plant_vr[vr]);
    }
    if (L->controller_vr[vr] >= 0) {
        cl_controller_values(controller(m))[L->controller_vr[vr]] = v[vr];
        cl_controller_parameter_changed(controller(m), L->controller_vr[vr]);
    }
}

/* ---- Saved states -------------------------------------------------------------------- */

int model_check_data(FmuInstance *fmu, ModelData *m, const double *v, int core_ready, char *why,
                     size_t why_size) {
    Loop *L = &m->loop;
    char part[512];
    memset(copy(m), 0, parts_size());                  /* scratch between steps */
    if (wire(L, why, why_size)) return 1;
    if (!core_ready) {                                 /* nothing computed yet: the start */
        memset(L, 0, sizeof *L);
        model_set_start_values(m);
        return 0;
    }
    if (L->ready != 1) {
        snprintf(why, why_size, "the closed loop's ready flag is %d, not 1", L->ready);
        return 1;
    }
    if (check_rates(L, v, why, why_size)) return 1;
    if (!(L->tick >= 0 && L->tick < (1LL << 53)) || !isfinite(L->start_time)) {
        snprintf(why, why_size, "the closed loop's tick count %lld or start time is not one a "
                 "run can reach", L->tick);
        return 1;
    }
    /* the parameters are the values the layer has checked; the wires follow from them */
    set_part_parameters(m, v);
    if (cl_controller_check(fmu, controller(m), core_ready, part, sizeof part)) {
        snprintf(why, why_size, "controller: %s", part);
        return 1;
    }
    cl_plant_values(plant(m))[L->plant_u] = command(m, L->tick);
    if (cl_plant_check(fmu, plant(m), core_ready, part, sizeof part)) {
        snprintf(why, why_size, "plant: %s", part);
        return 1;
    }
    return 0;
}
