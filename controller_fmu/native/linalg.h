/*
 * linalg.h: small dense matrices of fixed maximum size for the controller's design.
 * C99, libm only, no allocation, no global state.
 *
 * Matrices are row-major in a fixed LA_MAX x LA_MAX array; every function
 * takes the dimensions it works on. The design needs at most 4 physical
 * states plus 16 delay states (LA_MAX = 20).
 *
 * In the FMU this file is compiled into model.c (CTL_API = static); the test
 * harness compiles it as its own translation unit (CTL_API empty, exported).
 */
#ifndef CTL_LINALG_H
#define CTL_LINALG_H

#ifndef CTL_API
#define CTL_API
#endif

#define LA_MAX 20

typedef struct { double a[LA_MAX][LA_MAX]; } la_mat;

CTL_API void la_zero(la_mat *A);
CTL_API void la_eye(int n, la_mat *A);
/* C = A B with A r x k, B k x c; C must not alias A or B. */
CTL_API void la_mul(int r, int k, int c, const la_mat *A, const la_mat *B, la_mat *C);
/* C = A' B with A k x r, B k x c. */
CTL_API void la_mul_tn(int r, int k, int c, const la_mat *A, const la_mat *B, la_mat *C);
/* C = A B' with A r x k, B c x k. */
CTL_API void la_mul_nt(int r, int k, int c, const la_mat *A, const la_mat *B, la_mat *C);
CTL_API void la_transpose(int r, int c, const la_mat *A, la_mat *T);
/* Max row sum of |A| (the infinity norm), r x c. */
CTL_API double la_norm_inf(int r, int c, const la_mat *A);
/* LU with partial pivoting in place; 0, or 1 if a pivot is exactly zero. */
CTL_API int la_lu(int n, la_mat *A, int *piv);
/* Solve A X = B for c right-hand columns, A factored by la_lu; B is overwritten by X. */
CTL_API void la_lu_solve(int n, const la_mat *LU, const int *piv, int c, la_mat *B);
/* Cholesky of a symmetric matrix: 0 if positive definite (numerically), else 1. */
CTL_API int la_cholesky_ok(int n, const la_mat *A);
/* expm(A) by scaling and squaring with a Pade approximant (Al-Mohy and Higham 2009,
 * the order and scaling rules of scipy.linalg.expm). */
CTL_API void la_expm(int n, const la_mat *A, la_mat *E);
/* Diagonal scaling of LAPACK dgebal (job "S": scaling only, powers of two):
 * D^-1 A D is balanced for D = diag(scale). */
CTL_API void la_balance(int n, const la_mat *A, double *scale);
/* Stabilizing solution X of the discrete algebraic Riccati equation
 * A' X A - X - A' X B (R + B' X B)^-1 B' X A + Q = 0, given G = B R^-1 B', by the
 * structure-preserving doubling algorithm (A0 = A, G0 = G, H0 = Q; H_k -> X).
 * Returns 0, or 1 without convergence. */
CTL_API int la_dare_sda(int n, const la_mat *A, const la_mat *G, const la_mat *Q, la_mat *X);
/* X of A' X A - X + Q = 0 for a Schur-stable A (Smith doubling with one refinement).
 * Returns 0, or 1 without convergence. */
CTL_API int la_stein(int n, const la_mat *A, const la_mat *Q, la_mat *X);
/* Eigenvalues (wr + i wi) of a general real matrix (Hessenberg reduction and the
 * shifted QR algorithm of EISPACK hqr). Returns 0, or 1 without convergence. */
CTL_API int la_eigenvalues(int n, const la_mat *A, double *wr, double *wi);
/* Smallest and largest singular value of the complex n x (n + 1) matrix
 * [A - lambda I, b], lambda = lre + i lim (one-sided Jacobi on its real embedding:
 * the small singular values come out accurate to eps times the largest). */
CTL_API void la_pbh_sigma(int n, const la_mat *A, const double *b, double lre, double lim,
                          double *sigma_min, double *sigma_max);

#endif /* CTL_LINALG_H */
