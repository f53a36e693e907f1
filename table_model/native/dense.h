/*
 * dense.h: the dense matrix numerics shared by the native models: small matrices
 * of fixed maximum size, products, LU, the diagonal scaling of LAPACK dgebal, the
 * matrix exponential and the exact zero-order-hold discretization computed with
 * them. The plant (plant_fmu/native/model.c), the nonlinear plant's integrator
 * (plant_fmu/nonlinear/native/model.c) and the controller's design
 * (controller_fmu/native/design.c) use this one implementation, the twin of
 * table_model/discretization.py and scipy.linalg.expm. C99, libm only, no
 * allocation, no global state.
 *
 * A matrix is a view (la_view): row-major entries at p with row stride ld, the
 * dimensions given to every function. Storage of fixed maximum size (la_mat, LA_MAX x
 * LA_MAX: the controller's design needs at most 4 physical states plus 16 delay
 * states) is for plain data (a model's saved state); la_view_of gives its view. The
 * temporaries of a computation are taken from a workspace (la_work) of the caller's
 * memory, sized from the actual dimensions (LA_WORK_* below): a computation's stack
 * stays small however large its matrices are.
 *
 * A model compiles dense.c into its model.c with LA_API defined as `static`
 * (the FMU's sources stay fmi2Functions.c and model.c for any host); a test
 * harness may compile it as its own translation unit (LA_API empty, exported).
 */
#ifndef FMU_DENSE_H
#define FMU_DENSE_H

#ifndef LA_API
#define LA_API
#endif

#include <stddef.h>

#define LA_MAX 20

typedef struct { double a[LA_MAX][LA_MAX]; } la_mat;

/* A matrix: entry (i, j) at p[i * ld + j]. */
typedef struct { double *p; int ld; } la_view;
#define LA_AT(V, i, j) ((V).p[(i) * (V).ld + (j)])

/* Memory for temporaries: size doubles at base, used from the start like a stack
 * (la_take; a caller gives back what it took by restoring `used`). peak: the most
 * ever used. A request beyond size sets failed and gets a view of ld 0 on base
 * (its entries alias one row: wrong numbers, no access outside base); every
 * function that takes a workspace returns failure then. */
typedef struct {
    double *base;
    size_t size, used, peak;
    int failed;
} la_work;

LA_API void la_work_init(la_work *w, double *base, size_t size);
/* A zeroed r x c matrix (ld = c) from w. */
LA_API la_view la_take(la_work *w, int r, int c);
/* The view of a stored matrix (ld = LA_MAX); M is written through it only where the
 * callee's documentation says it writes. */
LA_API la_view la_view_of(const la_mat *M);

/* Doubles of workspace the functions below need at most for n x n matrices. */
#define LA_WORK_BALANCE(n) ((size_t)(n) * (size_t)(n))
#define LA_WORK_EXPM(n) (12 * (size_t)(n) * (size_t)(n))
#define LA_WORK_EXPM_BALANCED(n) (14 * (size_t)(n) * (size_t)(n))
/* la_zoh for n states and m inputs */
#define LA_WORK_ZOH(n, m) (16 * (size_t)((n) + (m)) * (size_t)((n) + (m)))
/* la_phi_times for n states and order k */
#define LA_WORK_PHI(n, k) ((size_t)(n) * (size_t)(n) + 14 * (size_t)((n) + (k)) * (size_t)((n) + (k)))

LA_API void la_zero(int r, int c, la_view A);
/* C = A, r x c. */
LA_API void la_copy(int r, int c, la_view A, la_view C);
/* C = A B with A r x k, B k x c; C must not alias A or B. */
LA_API void la_mul(int r, int k, int c, la_view A, la_view B, la_view C);
/* Max row sum of |A| (the infinity norm), r x c. */
LA_API double la_norm_inf(int r, int c, la_view A);
/* LU with partial pivoting in place; 0, or 1 if a pivot is exactly zero. */
LA_API int la_lu(int n, la_view A, int *piv);
/* Solve A X = B for c right-hand columns, A factored by la_lu; B is overwritten by X. */
LA_API void la_lu_solve(int n, la_view LU, const int *piv, int c, la_view B);
/* Diagonal scaling of LAPACK dgebal (job "S": scaling only, powers of two):
 * D^-1 A D is balanced for D = diag(scale); the same scale as
 * scipy.linalg.matrix_balance(A, permute=False, separate=True). Without the workspace
 * (LA_WORK_BALANCE) the scale is all ones. */
LA_API void la_balance(int n, la_view A, double *scale, la_work *w);
/* expm(A) by scaling and squaring with a Pade approximant (Al-Mohy and Higham 2009,
 * the order and scaling rules of scipy.linalg.expm). Returns 0, or 1 (E undefined)
 * if A is not finite or would need more than 1000 squarings. E must not alias A. */
LA_API int la_expm(int n, la_view A, la_view E, la_work *w);
/* la_expm of a matrix zero below its leading nb x nb block (A[i][j] = 0 for i >= nb > j),
 * e.g. the augmented matrices of the phi functions: the same bits, the zero block's
 * products left out (about half the work for nb = 6 of 9). Any other A: la_expm. */
LA_API int la_expm_block(int n, int nb, la_view A, la_view E, la_work *w);
/* out = phi_k(A) v (n x n A, k >= 1, n + k < LA_MAX), phi_k(A) = sum_j A^j / (j + k)!, the
 * products of exponential integrators: by the Taylor series in a basis balanced by
 * powers of two when its 1-norm is at most LA_PHI_TAYLOR_NORM (a few matrix-vector
 * products instead of a matrix exponential), else from la_expm_block of the augmented
 * matrix [[A, v, 0], [0, 0, I], [0, 0, 0]] in that basis. Agrees with the augmented
 * matrix's exponential (scipy.linalg.expm) to round-off. Returns 0, or 1 if A or v is
 * not finite or the exponential failed. */
#define LA_PHI_TAYLOR_NORM 8.0
#define LA_PHI_TAYLOR_TERMS 80
LA_API int la_phi_times(int n, la_view A, const double *v, int k, double *out, la_work *w);
/* la_phi_times in two parts, for several products with one matrix (an exponential
 * integrator's step takes phi_1(hJ) and phi_3(hJ) of the same hJ): la_phi_basis writes
 * B = D^-1 A D (n x n, not aliasing A), the powers of two d and B's 1-norm, or returns 1 if
 * A is not finite; la_phi_times_in(B, d, norm) then gives la_phi_times(A)'s bits for each
 * v and k, its workspace the exponential's (LA_WORK_PHI less n x n). The balancing is
 * about half of a product's work. */
LA_API int la_phi_basis(int n, la_view A, la_view B, double *d, double *norm);
LA_API int la_phi_times_in(int n, la_view B, const double *d, double norm, const double *v,
                           int k, double *out, la_work *w);
/* expm(M) = D expm(D^-1 M D) D^-1 with D = diag(la_balance(M)): powers of two, so
 * the change of basis is exact, and the balanced exponential is accurate entry by
 * entry although M's entries span many orders of magnitude. Returns as la_expm. */
LA_API int la_expm_balanced(int n, la_view M, la_view E, la_work *w);
/* The exact ZOH discretization of dx/dt = A x + B u over dt [s] (A n x n, B n x m,
 * n + m <= LA_MAX): Ad = expm(A dt), Bd = integral_0^dt expm(A s) ds B, from the
 * balanced exponential of [[A, B], [0, 0]] dt (table_model/discretization.py c2d_zoh).
 * Returns 0, or 1 if the exponential failed or is not finite. */
LA_API int la_zoh(int n, int m, la_view A, la_view B, double dt, la_view Ad, la_view Bd,
                  la_work *w);

#endif /* FMU_DENSE_H */
