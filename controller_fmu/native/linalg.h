/*
 * linalg.h: the dense linear algebra of the controller's design beyond the shared
 * numerics of table_model/native/dense.h (la_mat, products, LU, balancing, the
 * matrix exponential and the ZOH discretization): Riccati, Stein and eigenvalue
 * solvers and the PBH test. C99, libm only, no allocation, no global state: the
 * temporaries come from the caller's workspace (la_work, dense.h), LA_WORK_* doubles.
 *
 * In the FMU this file is compiled into model.c (CTL_API = static); the test
 * harness compiles it as its own translation unit (CTL_API empty, exported).
 */
#ifndef CTL_LINALG_H
#define CTL_LINALG_H

#include "dense.h"

#ifndef CTL_API
#define CTL_API
#endif

/* Doubles of workspace the functions below need at most for n x n matrices. */
#define LA_WORK_CHOLESKY(n) ((size_t)(n) * (size_t)(n))
#define LA_WORK_DARE(n) (11 * (size_t)(n) * (size_t)(n))
#define LA_WORK_STEIN(n) (6 * (size_t)(n) * (size_t)(n))
#define LA_WORK_EIGENVALUES(n) ((size_t)((n) + 1) * (size_t)((n) + 1))
#define LA_WORK_PBH(n) (2 * (size_t)(n) * (2 * (size_t)(n) + 2))
#define LA_WORK_PBH_WEIGHT(n) (8 * (size_t)(n) * (size_t)(n))

CTL_API void la_eye(int n, la_view A);
/* C = A' B with A k x r, B k x c. */
CTL_API void la_mul_tn(int r, int k, int c, la_view A, la_view B, la_view C);
/* C = A B' with A r x k, B c x k. */
CTL_API void la_mul_nt(int r, int k, int c, la_view A, la_view B, la_view C);
CTL_API void la_transpose(int r, int c, la_view A, la_view T);
/* Cholesky of a symmetric matrix: 0 if positive definite (numerically), else 1. */
CTL_API int la_cholesky_ok(int n, la_view A, la_work *w);
/* Stabilizing solution X of the discrete algebraic Riccati equation
 * A' X A - X - A' X B (R + B' X B)^-1 B' X A + Q = 0, given G = B R^-1 B', by the
 * structure-preserving doubling algorithm (A0 = A, G0 = G, H0 = Q; H_k -> X).
 * Returns 0, or 1 without convergence. */
CTL_API int la_dare_sda(int n, la_view A, la_view G, la_view Q, la_view X, la_work *w);
/* X of A' X A - X + Q = 0 for a Schur-stable A (Smith doubling with one refinement).
 * Returns 0, or 1 without convergence. */
CTL_API int la_stein(int n, la_view A, la_view Q, la_view X, la_work *w);
/* Eigenvalues (wr + i wi) of a general real matrix (Hessenberg reduction and the
 * shifted QR algorithm of EISPACK hqr). Returns 0, or 1 without convergence. */
CTL_API int la_eigenvalues(int n, la_view A, double *wr, double *wi, la_work *w);
/* Smallest and largest singular value of the complex n x (n + 1) matrix
 * [A - lambda I, b], lambda = lre + i lim (one-sided Jacobi on its real embedding:
 * the small singular values come out accurate to eps times the largest). */
CTL_API void la_pbh_sigma(int n, la_view A, const double *b, double lre, double lim,
                          double *sigma_min, double *sigma_max, la_work *w);
/* Smallest and largest singular value of the complex 2n x n matrix [A - lambda I; diag(w)]
 * (the same one-sided Jacobi): near 0 when an eigenvector of lambda has no entry where
 * w is nonzero, i.e. the weight diag(w)^2 does not see that mode (the dual PBH test). */
CTL_API void la_pbh_weight_sigma(int n, la_view A, const double *w, double lre,
                                 double lim, double *sigma_min, double *sigma_max,
                                 la_work *work);

#endif /* CTL_LINALG_H */
