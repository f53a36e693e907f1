/*
 * mpc_embedded.h: the MultirateMPCController as a library for a program of one's own
 * (firmware on a microcontroller: docs/embedded.md). No FMI: parameters by name, one
 * decision from the four measurements per T_y, the N commands U[1..N] out, a status
 * and a message.
 *
 * The same C as the controller FMU and the closed-loop FMU: controller_fmu/native/
 * model.c (the design, the laws, the Kalman filter, the settling mode, every check)
 * driven by the FMI-free layer fmu_support/native/fmu_embedded.c; the parameter
 * names, their checks, their start values and the texts of every refusal are the
 * FMU's (generated into config.h from controller_fmu/variables.py). Compile
 * mpc_embedded.c, model.c (with the files it includes), fmu_embedded.c and
 * fmu_util.c with the controller's generated config.h (scripts/build_target.py
 * stages them).
 *
 * Memory: one block of mpc_size() bytes, the caller's (mpc_place: a static buffer)
 * or from the caller's allocator (mpc_create: one allocation), and a workspace for the
 * design in mpc_initialize, mpc_workspace_size() bytes: the caller's block beyond
 * mpc_size() (mpc_place), or one allocation given back before mpc_initialize returns
 * (mpc_create). Nothing is allocated after mpc_initialize, by the library or by
 * libm/libc on its decision path. No global state.
 *
 * Typical use (T_y = 20 ms):
 *     static double block[...];           (mpc_size() + mpc_workspace_size() bytes)
 *     MpcController *c = mpc_place(block, sizeof block);
 *     mpc_set(c, "method", 2); ...         (every parameter not at its start value)
 *     if (mpc_initialize(c) != MPC_OK) report(mpc_message(c));
 *     every T_y:  mpc_decide(c, y, U);     (y: z [m], dz [m/s], p_a [Pa], p_b [Pa])
 *                 then U[j] [kg/s] over [t + (j-1) T_y / N, t + j T_y / N)
 */
#ifndef MPC_EMBEDDED_H
#define MPC_EMBEDDED_H

#include <stddef.h>

/* Entries of a measurement: z, dz, p_a, p_b (the FMU's z_meas, dz_meas, p_a_meas, p_b_meas). */
#define MPC_MEASUREMENTS 4

typedef enum {
    MPC_OK = 0,
    /* decided, with a note in mpc_message: a measurement not finite or beyond its
     * bound (the valves closed, the filter predicting without correcting), as the
     * FMU's doStep returns fmi2Warning with the same text */
    MPC_WARNING = 1,
    /* nothing done (the controller and U unchanged); mpc_message says why */
    MPC_REFUSED = 2
} MpcStatus;

typedef struct MpcController MpcController;

/* Bytes and alignment of a controller (constants of the build). */
size_t mpc_size(void);
size_t mpc_alignment(void);

/* Bytes at the start of the block that hold the last call's message; the rest is the
 * controller's state, which a refused call leaves byte for byte as it was. */
size_t mpc_state_offset(void);

/* A controller with the start values of every parameter in the caller's block; NULL
 * if it is smaller than mpc_size() or not aligned to mpc_alignment(). The bytes beyond
 * mpc_size() are the design's workspace in mpc_initialize (free again afterwards). */
MpcController *mpc_place(void *block, size_t size);

/* The same in one block from allocate(context, mpc_size()) (NULL if that fails);
 * mpc_initialize allocates the design's workspace the same way and releases it before
 * it returns; mpc_destroy gives the block back through release(context, block). */
typedef struct {
    void *(*allocate)(void *context, size_t size);
    void (*release)(void *context, void *block);
    void *context;
} MpcAllocator;
MpcController *mpc_create(const MpcAllocator *allocator);
void mpc_destroy(MpcController *c, const MpcAllocator *allocator);

/* Bytes of workspace mpc_initialize needs for the parameters as set now (the delay
 * states d = (L + extra_delay) / T_u and n = T_y / T_u decide it; the paper's d = 4,
 * n = 4: docs/embedded.md); 0 for parameters mpc_initialize refuses anyway. */
size_t mpc_workspace_size(const MpcController *c);

/* The number N of commands of a decision (the build's U[1..N]). */
int mpc_commands(void);

/* Set a parameter by its FMU name ("method", "q[1]", "T_y", ...) before mpc_initialize
 * (dV_threshold, the one tunable, also after): refused, with the FMU's text, if the
 * name is unknown or the value fails the parameter's check. */
MpcStatus mpc_set(MpcController *c, const char *name, double value);

/* The design from the parameters (the FMU's joint rules first). Refused with the
 * FMU's text; then the controller is as before (set other values, call again). */
MpcStatus mpc_initialize(MpcController *c);

/* One decision from y[MPC_MEASUREMENTS]: the N commands into U[0..N-1] [kg/s].
 * Refused before a successful mpc_initialize (U untouched). */
MpcStatus mpc_decide(MpcController *c, const double y[MPC_MEASUREMENTS], double *U);

/* Any variable of the FMU by name (an output: "J", "V", "z_hat", "z_rest", "settling";
 * a parameter's value), NaN for an unknown name. */
double mpc_get(const MpcController *c, const char *name);

/* The text of the last refusal or warning, "" after a call that said nothing. */
const char *mpc_message(const MpcController *c);

#endif /* MPC_EMBEDDED_H */
