/*
 * cosim_loop.h: the co-simulation master's closed loop (cosim/host/loop.py) in C, over
 * the FMI 2.0 functions of two native FMUs (a plant and a controller) that the host
 * has loaded: one call runs a whole scenario and writes every plant step's sample
 * into the caller's buffer (the engine "c" of cosim/host/engines.py).
 *
 * The calls, their order and their arguments are those of the Python master
 * (cosim/host/fmus.py run_cosim and cosim/host/fmi.py FmuInstance): instantiate the
 * plant (fmi2Instantiate, fmi2SetupExperiment with the stop time, its parameters in
 * one set call per type, fmi2EnterInitializationMode, fmi2ExitInitializationMode),
 * then the controller the same way; then per plant step k (time start + k T_plant,
 * never a running sum), controller first: at every k with k mod r = 0 the plant's
 * measured outputs go to the controller (fmi2SetReal), the controller steps over
 * [t, t + T_y) and its commands U[1..n] and diagnostics are read; the plant gets
 * u = U[(k mod r) n / r + 1] (held back by the master's delay, if any), steps by
 * T_plant and its outputs are read. The same binaries with the same calls: the
 * same numbers, bit for bit.
 *
 * A refused call (fmi2Instantiate returning NULL; in the set-up a status worse
 * than fmi2Warning; in the loop any status but fmi2OK, fmi2Warning for doStep)
 * ends the run: both instances are terminated and freed and the result names the
 * instance, the call, the time, the status and the FMU's own last log lines, from
 * which the host writes the same error as the Python master. Arguments this loop
 * cannot take (a buffer too small, a run too long, a malformed description)
 * return CL_BAD_INPUT with the reason. Nothing is fatal to the host.
 *
 * C99, libm only; no global or static mutable data: every run has its own
 * logs (the loggers' componentEnvironment), any number of runs may go on in one
 * process at once.
 */
#ifndef COSIM_LOOP_H
#define COSIM_LOOP_H

#include <stddef.h>

#include "fmi2FunctionTypes.h"

/* The most plant steps of one run: a 5 s scenario is 1000; 10^6 steps of a
 * 25-column sample are 200 MB of buffer. */
#define CL_MAX_TICKS 1000000LL
/* The most values of one variable list (parameters of one FMU, outputs, ...). */
#define CL_MAX_VALUES 256
/* The FMU log lines kept per instance (the host's error names the last three). */
#define CL_LOG_LINES 3
#define CL_LINE_SIZE 1100
#define CL_MESSAGE_SIZE (CL_LOG_LINES * CL_LINE_SIZE + 64)

/* cl_run's result status */
enum { CL_OK = 0, CL_REFUSED = 1, CL_BAD_INPUT = 2 };
/* which instance refused */
enum { CL_PLANT = 0, CL_CONTROLLER = 1 };
/* variable types of a list */
enum { CL_REAL = 0, CL_INTEGER = 1, CL_BOOLEAN = 2 };

/* The FMI 2.0 functions of one FMU's binary, as the host loaded them. */
typedef struct {
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2SetupExperimentTYPE *setup_experiment;
    fmi2EnterInitializationModeTYPE *enter_initialization_mode;
    fmi2ExitInitializationModeTYPE *exit_initialization_mode;
    fmi2TerminateTYPE *terminate;
    fmi2SetRealTYPE *set_real;
    fmi2SetIntegerTYPE *set_integer;
    fmi2SetBooleanTYPE *set_boolean;
    fmi2GetRealTYPE *get_real;
    fmi2GetIntegerTYPE *get_integer;
    fmi2GetBooleanTYPE *get_boolean;
    fmi2DoStepTYPE *do_step;
} ClFunctions;

/* A list of variables read together: n value references and their types (CL_REAL,
 * CL_INTEGER, CL_BOOLEAN); read with one get call per type present, Real first,
 * then Integer, then Boolean, as the Python master's getter does. */
typedef struct {
    int n;
    const fmi2ValueReference *vr;
    const int *type;
} ClList;

/* One FMU of the loop: its functions, instantiation arguments and parameters.
 * The parameters are set in n_sets calls, call i of type set_type[i] with
 * set_count[i] values, in order: value references from param_vr, Reals from
 * param_real and Integers or Booleans from param_int (each consumed in turn). */
typedef struct {
    ClFunctions fmi;
    const char *instance_name;
    const char *guid;
    const char *resource_location;
    int n_sets;
    const int *set_type;
    const int *set_count;
    const fmi2ValueReference *param_vr;
    const double *param_real;
    const int *param_int;
} ClFmu;

/* A run: the two FMUs, the schedule and the wiring. */
typedef struct {
    ClFmu plant;
    ClFmu controller;
    double T_plant;             /* s: the plant's step */
    double T_y;                 /* s: the controller's step, ratio * T_plant */
    double start_time;          /* s */
    double stop_time;           /* s: the experiment's stop time (stopTimeDefined) */
    long long n_ticks;          /* plant steps of the run */
    int ratio;                  /* T_y / T_plant */
    int delay_ticks;            /* the master's added delay, in plant steps */
    fmi2ValueReference plant_u; /* the plant's input u */
    ClList outputs;             /* the plant's outputs */
    int n_meas;                 /* measurements: plant output meas_from[i] -> meas_vr[i] */
    const int *meas_from;
    const fmi2ValueReference *meas_vr;
    ClList commands;            /* the controller's U[1..n] */
    ClList diagnostics;         /* the controller's diagnostics */
} ClRun;

/* What a run did. */
typedef struct {
    int status;                 /* CL_OK, CL_REFUSED, CL_BAD_INPUT */
    int instance;               /* CL_REFUSED: CL_PLANT or CL_CONTROLLER */
    int fmi_status;             /* CL_REFUSED: the call's status (4 for fmi2Instantiate) */
    double time;                /* CL_REFUSED: the instance's time at the call [s] */
    char call[40];              /* CL_REFUSED: the FMI function, e.g. "fmi2SetReal" */
    /* CL_REFUSED: the instance's last log lines with a status worse than fmi2Warning,
     * else its last lines, oldest first, each "[Status] text", separated by '\n';
     * CL_BAD_INPUT: the reason, one sentence. */
    char message[CL_MESSAGE_SIZE];
} ClResult;

/* Columns of a sample: time, u, the plant's outputs, the commands, the diagnostics. */
int cl_columns(const ClRun *run);

/* Run one closed loop. out holds capacity doubles: (n_ticks + 1) rows of
 * cl_columns(run) values, row k the sample at plant step k (the last row's u is
 * NaN: nothing is applied after the stop time). Returns result->status. */
int cl_run(const ClRun *run, double *out, size_t capacity, ClResult *result);

/* CL_MAX_TICKS, CL_MESSAGE_SIZE and the structs' sizes, for the host (which checks
 * that its copies of the structs have the C layout). */
long long cl_max_ticks(void);
/* The value of one of the enumerators above by its name ("CL_REAL", ...), -1 if none:
 * the host takes the codes from here, never copies them. */
int cl_code(const char *name);
size_t cl_message_size(void);
size_t cl_run_size(void);
size_t cl_result_size(void);

#endif /* COSIM_LOOP_H */
