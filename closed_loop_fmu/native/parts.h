/*
 * parts.h: what each part of the closed loop exports (part.c, compiled once per
 * part with its prefix: plant_part.c as cl_plant, controller_part.c as
 * cl_controller). A part is opaque here: plain data of P_size() bytes that the
 * closed loop keeps inside its own ModelData (so a saved state stays a byte copy);
 * its values are indexed by the part's own value references (P_find).
 */
#ifndef CL_PARTS_H
#define CL_PARTS_H

#include <stddef.h>

#include "fmu_model.h"      /* FmuInstance */

#define CL_PART_INTERFACE(P)                                                             \
    typedef struct P##_Part P##_Part;                                                    \
    size_t P##_size(void);                                     /* bytes of a part */    \
    void P##_start(P##_Part *p);              /* start values, model_set_start_values */ \
    double P##_start_value(int vr);                /* start of a parameter or input */  \
    int P##_count(void);                          /* variables of the part's table */  \
    int P##_find(const char *name);          /* value reference of a name, or -1 */     \
    int P##_is_parameter(int vr);                                                        \
    double *P##_values(P##_Part *p);               /* v, by the part's references */    \
    int P##_setup(FmuInstance *fmu, P##_Part *p, double start_time, char *why,          \
                  size_t why_size);                               /* model_setup */     \
    void P##_outputs(FmuInstance *fmu, P##_Part *p);   /* model_calculate_outputs */    \
    int P##_step(FmuInstance *fmu, P##_Part *p, double t, double h, char *why,          \
                 size_t why_size);                  /* model_do_step: 0 OK, 1 refused */ \
    void P##_parameter_changed(P##_Part *p, int vr);                                     \
    int P##_check(FmuInstance *fmu, P##_Part *p, int core_ready, char *why, size_t why_size);

CL_PART_INTERFACE(cl_plant)
CL_PART_INTERFACE(cl_controller)

#endif /* CL_PARTS_H */
