/*
 * case_data.h: the host's data of one case (cosim/export/target.py writes its definitions
 * as exact hexadecimal doubles): the parameters by the FMU's names, then either the
 * controller's measurements and decisions (run_controller.c) or the closed loop's
 * samples (run_loop.c). A program links one case's data file.
 */
#ifndef CASE_DATA_H
#define CASE_DATA_H

typedef struct { const char *name; double value; } CaseValue;
typedef struct { const char *name; int start, count; } CaseSegment;

extern const char CASE_NAME[];
extern const int CASE_N_PARAMETERS;
extern const CaseValue CASE_PARAMETERS[];

/* the controller alone: each segment from a fresh controller */
extern const int CASE_N_COMMANDS, CASE_N_SEGMENTS, CASE_N_DECISIONS;
extern const CaseSegment CASE_SEGMENTS[];
extern const double CASE_Y[];     /* [decision][4] */
extern const double CASE_U[];     /* [decision][CASE_N_COMMANDS]: the controller FMU's */

/* the closed loop: its outputs at every CASE_STEP from the start (the FMU's) */
extern const int CASE_N_OUTPUTS, CASE_N_SAMPLES;
extern const char *const CASE_OUTPUTS[];
extern const double CASE_STEP;
extern const double CASE_SAMPLES[];   /* [sample][CASE_N_OUTPUTS] */

#endif /* CASE_DATA_H */
