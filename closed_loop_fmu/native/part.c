/*
 * part.c: one FMU's model.c compiled as a part of the closed loop, in a translation
 * unit of its own (plant_part.c, controller_part.c include this file after naming
 * the part):
 *   PART_PREFIX         prefix of every name the part exports (cl_plant, cl_controller)
 *   FMU_CONFIG_HEADER   the part's generated config.h, under its shipped name
 *   PART_MODEL          the part's model.c, under its shipped name
 *
 * The part's model.c is compiled as it is. Its model_* functions and its ModelData
 * are renamed with the prefix (so that both parts link into one binary), and two
 * of the layer's functions are the part's own here:
 *   fmu_variable   the part's variable table (its own value references, names,
 *                  bounds), not the closed loop's;
 *   fmu_stop_time  no stop time: the closed loop checks the experiment against its
 *                  own step (T_plant); the controller's check is against T_y.
 * The rest of the layer (fmu_log, fmu_repr, fmu_whole_multiple, ...) is the closed
 * loop's: messages of a part reach the host through the closed loop's instance.
 *
 * A part is its values v (by the part's own value references) and its ModelData,
 * plain data in one struct, held by value inside the closed loop's ModelData.
 * parts.h declares what this file exports.
 */
#include <math.h>
#include <stddef.h>
#include <stdio.h>
#include <string.h>

#define CL_CAT2(a, b) a##_##b
#define CL_CAT(a, b) CL_CAT2(a, b)
#define PART(name) CL_CAT(PART_PREFIX, name)

#define ModelData PART(Data)
#define model_data_size PART(model_data_size)
#define model_set_start_values PART(model_set_start_values)
#define model_setup PART(model_setup)
#define model_calculate_outputs PART(model_calculate_outputs)
#define model_do_step PART(model_do_step)
#define model_parameter_changed PART(model_parameter_changed)
#define model_check_data PART(model_check_data)
#define fmu_variable PART(variable)
#define fmu_stop_time PART(stop_time)

#include "fmu_model.h"
#include PART_MODEL

#include "parts.h"

static const FmuVariable PART_TABLE[N_VARIABLES] = { FMU_VARIABLE_TABLE };

struct PART(Part) {
    double v[N_VARIABLES];
    ModelData m;
};

const FmuVariable *fmu_variable(unsigned int vr) {
    return vr < N_VARIABLES ? &PART_TABLE[vr] : NULL;
}

double fmu_stop_time(const FmuInstance *fmu, int *defined) {
    (void)fmu;
    if (defined) *defined = 0;
    return 0.0;
}

size_t PART(size)(void) { return sizeof(struct PART(Part)); }

void PART(start)(struct PART(Part) *p) {
    memset(p, 0, sizeof *p);
    for (unsigned int vr = 0; vr < N_VARIABLES; vr++)
        p->v[vr] = PART(start_value)((int)vr);
    model_set_start_values(&p->m);
}

double PART(start_value)(int vr) {
    const FmuVariable *var = fmu_variable((unsigned int)vr);
    return var && (var->causality == FMU_PARAMETER || var->causality == FMU_INPUT) ? var->start
                                                                                    : 0.0;
}

int PART(count)(void) { return N_VARIABLES; }

int PART(find)(const char *name) {
    for (unsigned int vr = 0; vr < N_VARIABLES; vr++)
        if (strcmp(PART_TABLE[vr].name, name) == 0) return (int)vr;
    return -1;
}

int PART(is_parameter)(int vr) {
    const FmuVariable *var = fmu_variable((unsigned int)vr);
    return var && var->causality == FMU_PARAMETER;
}

double *PART(values)(struct PART(Part) *p) { return p->v; }

int PART(setup)(FmuInstance *fmu, struct PART(Part) *p, double start_time, char *why,
                size_t why_size) {
    return model_setup(fmu, &p->m, p->v, start_time, why, why_size);
}

void PART(outputs)(FmuInstance *fmu, struct PART(Part) *p) {
    model_calculate_outputs(fmu, &p->m, p->v);
}

int PART(step)(FmuInstance *fmu, struct PART(Part) *p, double t, double h, char *why,
               size_t why_size) {
    return model_do_step(fmu, &p->m, p->v, t, h, why, why_size) != FMU_STEP_OK;
}

void PART(parameter_changed)(struct PART(Part) *p, int vr) {
    model_parameter_changed(&p->m, p->v, (unsigned int)vr);
}

int PART(check)(FmuInstance *fmu, struct PART(Part) *p, int core_ready, char *why,
                size_t why_size) {
    /* The values as the layer would take them from a saved state: finite Reals within
     * their bounds (inputs that allow it excepted), whole Integers and Booleans; then
     * the model's own check of its data against them. */
    for (unsigned int vr = 0; vr < N_VARIABLES; vr++) {
        const FmuVariable *var = &PART_TABLE[vr];
        double x = p->v[vr];
        int settable = var->causality == FMU_PARAMETER || var->causality == FMU_INPUT;
        if (var->type != FMU_REAL) {
            if (!(x == floor(x) && fabs(x) <= 2147483647.0
                  && (var->type != FMU_BOOLEAN || x == 0.0 || x == 1.0))) {
                snprintf(why, why_size, "%s = %g is not a whole number of its type", var->name, x);
                return 1;
            }
        } else if (!(var->allow_nonfinite && var->causality == FMU_INPUT)) {
            if (!isfinite(x) || (settable && var->bound > 0 && fabs(x) > var->bound)) {
                snprintf(why, why_size, "%s = %g is not finite or beyond its bound", var->name, x);
                return 1;
            }
        }
    }
    return model_check_data(fmu, &p->m, p->v, core_ready, why, why_size);
}
