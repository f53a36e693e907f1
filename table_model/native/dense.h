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
 * Matrices are row-major in a fixed LA_MAX x LA_MAX array; every function takes
 * the dimensions it works on. The controller's design needs at most 4 physical
 * states plus 16 delay states (LA_MAX = 20).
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

#define LA_MAX 20

typedef struct { double a[LA_MAX][LA_MAX]; } la_mat;

LA_API void la_zero(la_mat *A);
/* C = A B with A r x k, B k x c; C must not alias A or B. */
LA_API void la_mul(int r, int k, int c, const la_mat *A, const la_mat *B, la_mat *C);
/* Max row sum of |A| (the infinity norm), r x c. */
LA_API double la_norm_inf(int r, int c, const la_mat *A);
/* LU with partial pivoting in place; 0, or 1 if a pivot is exactly zero. */
LA_API int la_lu(int n, la_mat *A, int *piv);
/* Solve A X = B for c right-hand columns, A factored by la_lu; B is overwritten by X. */
LA_API void la_lu_solve(int n, const la_mat *LU, const int *piv, int c, la_mat *B);
/* Diagonal scaling of LAPACK dgebal (job "S": scaling only, powers of two):
 * D^-1 A D is balanced for D = diag(scale); the same scale as
 * scipy.linalg.matrix_balance(A, permute=False, separate=True). */
LA_API void la_balance(int n, const la_mat *A, double *scale);
/* expm(A) by scaling and squaring with a Pade approximant (Al-Mohy and Higham 2009,
 * the order and scaling rules of scipy.linalg.expm). Returns 0, or 1 (E undefined)
 * if A is not finite or would need more than 1000 squarings. */
LA_API int la_expm(int n, const la_mat *A, la_mat *E);
/* la_expm of a matrix zero below its leading nb x nb block (A[i][j] = 0 for i >= nb > j),
 * e.g. the augmented matrices of the phi functions: the same bits, the zero block's
 * products left out (about half the work for nb = 6 of 9). Any other A: la_expm. */
LA_API int la_expm_block(int n, int nb, const la_mat *A, la_mat *E);
/* out = phi_k(A) v (n x n A, k >= 1, n + k < LA_MAX), phi_k(A) = sum_j A^j / (j + k)!, the
 * products of exponential integrators: by the Taylor series in a basis balanced by
 * powers of two when its 1-norm is at most LA_PHI_TAYLOR_NORM (a few matrix-vector
 * products instead of a matrix exponential), else from la_expm_block of the augmented
 * matrix [[A, v, 0], [0, 0, I], [0, 0, 0]] in that basis. Agrees with the augmented
 * matrix's exponential (scipy.linalg.expm) to round-off. Returns 0, or 1 if A or v is
 * not finite or the exponential failed. */
#define LA_PHI_TAYLOR_NORM 8.0
#define LA_PHI_TAYLOR_TERMS 80
LA_API int la_phi_times(int n, const la_mat *A, const double *v, int k, double *out);
/* expm(M) = D expm(D^-1 M D) D^-1 with D = diag(la_balance(M)): powers of two, so
 * the change of basis is exact, and the balanced exponential is accurate entry by
 * entry although M's entries span many orders of magnitude. Returns as la_expm. */
LA_API int la_expm_balanced(int n, const la_mat *M, la_mat *E);
/* The exact ZOH discretization of dx/dt = A x + B u over dt [s] (A n x n, B n x m,
 * n + m <= LA_MAX): Ad = expm(A dt), Bd = integral_0^dt expm(A s) ds B, from the
 * balanced exponential of [[A, B], [0, 0]] dt (table_model/discretization.py c2d_zoh).
 * Returns 0, or 1 if the exponential failed or is not finite. */
LA_API int la_zoh(int n, int m, const la_mat *A, const la_mat *B, double dt, la_mat *Ad,
                  la_mat *Bd);

#endif /* FMU_DENSE_H */
