/*
 * linalg.c: the controller's own dense linear algebra (see linalg.h); the shared
 * products, LU, balancing and matrix exponential are in table_model/native/dense.c.
 */
#include <float.h>
#include <math.h>
#include <string.h>

#include "linalg.h"

CTL_API void la_eye(int n, la_view A)
{
    la_zero(n, n, A);
    for (int i = 0; i < n; i++) LA_AT(A, i, i) = 1.0;
}

CTL_API void la_mul_tn(int r, int k, int c, la_view A, la_view B, la_view C)
{
    for (int i = 0; i < r; i++)
        for (int j = 0; j < c; j++) {
            double s = 0.0;
            for (int l = 0; l < k; l++) s += LA_AT(A, l, i) * LA_AT(B, l, j);
            LA_AT(C, i, j) = s;
        }
}

CTL_API void la_mul_nt(int r, int k, int c, la_view A, la_view B, la_view C)
{
    for (int i = 0; i < r; i++)
        for (int j = 0; j < c; j++) {
            double s = 0.0;
            for (int l = 0; l < k; l++) s += LA_AT(A, i, l) * LA_AT(B, j, l);
            LA_AT(C, i, j) = s;
        }
}

CTL_API void la_transpose(int r, int c, la_view A, la_view T)
{
    for (int i = 0; i < r; i++)
        for (int j = 0; j < c; j++) LA_AT(T, j, i) = LA_AT(A, i, j);
}

CTL_API int la_cholesky_ok(int n, la_view A, la_work *w)
{
    size_t mark = w->used;
    la_view L = la_take(w, n, n);
    int ok = !w->failed;
    for (int j = 0; j < n && ok; j++) {
        double s = LA_AT(A, j, j);
        for (int k = 0; k < j; k++) s -= LA_AT(L, j, k) * LA_AT(L, j, k);
        if (!(s > 0.0)) { ok = 0; break; }
        LA_AT(L, j, j) = sqrt(s);
        for (int i = j + 1; i < n; i++) {
            double t = LA_AT(A, i, j);
            for (int k = 0; k < j; k++) t -= LA_AT(L, i, k) * LA_AT(L, j, k);
            LA_AT(L, i, j) = t / LA_AT(L, j, j);
        }
    }
    w->used = mark;
    return ok;
}


/* ---- Riccati and Stein equations --------------------------------------------------- */

static double rel_change(int n, la_view X, la_view Y)
{
    /* max |X - Y|_ij / sqrt(|Y_ii Y_jj|): a change that does not care about units */
    double worst = 0.0;
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            double d = sqrt(fabs(LA_AT(Y, i, i) * LA_AT(Y, j, j)));
            if (d == 0.0) d = 1.0;
            double e = fabs(LA_AT(X, i, j) - LA_AT(Y, i, j)) / d;
            if (!(e <= worst)) worst = e;
        }
    return worst;
}

/* An n x n copy of A from w. */
static la_view copy_of(int n, la_view A, la_work *w)
{
    la_view C = la_take(w, n, n);
    la_copy(n, n, A, C);
    return C;
}

/* The iterates and temporaries are taken once; an iterate's successor takes its place by
 * exchanging the two views (the same numbers as a copy). */
CTL_API int la_dare_sda(int n, la_view A, la_view G, la_view Q, la_view X, la_work *w)
{
    size_t mark = w->used;
    la_view Ak = copy_of(n, A, w), Gk = copy_of(n, G, w), Hk = copy_of(n, Q, w);
    la_view W = la_take(w, n, n), T = la_take(w, n, n), T2 = la_take(w, n, n);
    la_view AW = la_take(w, n, n), Hn = la_take(w, n, n), An = la_take(w, n, n);
    la_view Gn = la_take(w, n, n), tmp = la_take(w, n, n), swap;
    int rc = 1;
    for (int it = 0; it < 100 && !w->failed; it++) {
        int piv[LA_MAX];
        /* W = I + G H;  W^-1 A and W^-1 G through one LU */
        la_mul(n, n, n, Gk, Hk, W);
        for (int i = 0; i < n; i++) LA_AT(W, i, i) += 1.0;
        if (la_lu(n, W, piv)) { w->used = mark; return 1; }
        la_copy(n, n, Ak, T);                      /* W^-1 A */
        la_lu_solve(n, W, piv, n, T);
        la_copy(n, n, Gk, T2);                     /* W^-1 G */
        la_lu_solve(n, W, piv, n, T2);
        /* A+ = A W^-1 A ; G+ = G + A W^-1 G A' ; H+ = H + A' H W^-1 A */
        la_mul(n, n, n, Ak, T, An);
        la_mul(n, n, n, Ak, T2, AW);
        la_mul_nt(n, n, n, AW, Ak, tmp);
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++)
                LA_AT(Gn, i, j) = LA_AT(Gk, i, j) + 0.5 * (LA_AT(tmp, i, j) + LA_AT(tmp, j, i));
        la_mul(n, n, n, Hk, T, AW);              /* H W^-1 A */
        la_mul_tn(n, n, n, Ak, AW, tmp);          /* A' H W^-1 A */
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++)
                LA_AT(Hn, i, j) = LA_AT(Hk, i, j) + 0.5 * (LA_AT(tmp, i, j) + LA_AT(tmp, j, i));
        double change = rel_change(n, Hn, Hk);
        swap = Ak; Ak = An; An = swap;
        swap = Gk; Gk = Gn; Gn = swap;
        swap = Hk; Hk = Hn; Hn = swap;
        int finite = 1;
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++)
                if (!isfinite(LA_AT(Hk, i, j))) finite = 0;
        if (!finite) { w->used = mark; return 1; }
        if (change <= 1e-15) { rc = 0; break; }
    }
    la_copy(n, n, Hk, X);
    w->used = mark;
    return rc || w->failed;
}

static int stein_doubling(int n, la_view A, la_view Q, la_view X, la_work *w)
{
    size_t mark = w->used;
    la_view Ak = copy_of(n, A, w), Xk = copy_of(n, Q, w);
    la_view T = la_take(w, n, n), add = la_take(w, n, n), swap;
    int rc = 1;
    for (int it = 0; it < 100 && !w->failed; it++) {
        la_mul(n, n, n, Xk, Ak, T);
        la_mul_tn(n, n, n, Ak, T, add);             /* A' X A */
        double worst = 0.0;
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) {
                double d = sqrt(fabs(LA_AT(Xk, i, i) * LA_AT(Xk, j, j)));
                if (d == 0.0) d = 1.0;
                double e = fabs(LA_AT(add, i, j)) / d;
                if (!(e <= worst)) worst = e;
            }
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) LA_AT(Xk, i, j) += 0.5 * (LA_AT(add, i, j) + LA_AT(add, j, i));
        la_mul(n, n, n, Ak, Ak, T);                 /* A^2 */
        swap = Ak; Ak = T; T = swap;
        if (!isfinite(worst)) { w->used = mark; return 1; }
        if (worst <= 1e-17) { rc = 0; break; }
    }
    la_copy(n, n, Xk, X);
    w->used = mark;
    return rc || w->failed;
}

CTL_API int la_stein(int n, la_view A, la_view Q, la_view X, la_work *w)
{
    if (stein_doubling(n, A, Q, X, w)) return 1;
    /* One refinement: X + E with A' E A - E + Res = 0, Res the residual of X. */
    size_t mark = w->used;
    la_view T = la_take(w, n, n), R = la_take(w, n, n);
    la_mul(n, n, n, X, A, T);
    la_mul_tn(n, n, n, A, T, R);
    la_view E = T;                                  /* T is free: E in its place */
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) LA_AT(R, i, j) += LA_AT(Q, i, j) - LA_AT(X, i, j);
    for (int i = 0; i < n; i++)
        for (int j = i; j < n; j++) LA_AT(R, i, j) = LA_AT(R, j, i) = 0.5 * (LA_AT(R, i, j) + LA_AT(R, j, i));
    if (stein_doubling(n, A, R, E, w) == 0)         /* else the unrefined X stands */
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) LA_AT(X, i, j) += LA_AT(E, i, j);
    w->used = mark;
    return w->failed;
}

/* ---- eigenvalues ------------------------------------------------------------------- */

CTL_API int la_eigenvalues(int n, la_view A0, double *wr, double *wi, la_work *work)
{
    /* 1-based copy: elimination to Hessenberg form, then the shifted QR iteration. */
    /* Balanced first (as LAPACK dgeev does): the delay chain makes the
     * unbalanced matrix's small eigenvalues very sensitive. */
    double d[LA_MAX];
    la_balance(n, A0, d, work);
    size_t mark = work->used;
    la_view a = la_take(work, n + 1, n + 1);
    for (int i = 1; i <= n; i++)
        for (int j = 1; j <= n; j++) LA_AT(a, i, j) = LA_AT(A0, i - 1, j - 1) / d[i - 1] * d[j - 1];
    for (int m = 2; m < n; m++) {
        double x = 0.0;
        int i = m;
        for (int j = m; j <= n; j++)
            if (fabs(LA_AT(a, j, m - 1)) > fabs(x)) { x = LA_AT(a, j, m - 1); i = j; }
        if (i != m) {
            for (int j = m - 1; j <= n; j++) { double t = LA_AT(a, i, j); LA_AT(a, i, j) = LA_AT(a, m, j); LA_AT(a, m, j) = t; }
            for (int j = 1; j <= n; j++) { double t = LA_AT(a, j, i); LA_AT(a, j, i) = LA_AT(a, j, m); LA_AT(a, j, m) = t; }
        }
        if (x != 0.0)
            for (i = m + 1; i <= n; i++) {
                double y = LA_AT(a, i, m - 1);
                if (y != 0.0) {
                    y /= x;
                    LA_AT(a, i, m - 1) = y;
                    for (int j = m; j <= n; j++) LA_AT(a, i, j) -= y * LA_AT(a, m, j);
                    for (int j = 1; j <= n; j++) LA_AT(a, j, m) += y * LA_AT(a, j, i);
                }
            }
    }
    for (int i = 1; i <= n; i++)
        for (int j = 1; j < i - 1; j++) LA_AT(a, i, j) = 0.0;
    double anorm = 0.0;
    for (int i = 1; i <= n; i++)
        for (int j = (i > 1 ? i - 1 : 1); j <= n; j++) anorm += fabs(LA_AT(a, i, j));
    int nn = n, l = 1;
    double t = 0.0, x, y, z, w, v, u, s, r = 0.0, q = 0.0, p = 0.0;
    while (nn >= 1) {
        int its = 0;
        do {
            for (l = nn; l >= 2; l--) {
                s = fabs(LA_AT(a, l - 1, l - 1)) + fabs(LA_AT(a, l, l));
                if (s == 0.0) s = anorm;
                if (fabs(LA_AT(a, l, l - 1)) <= DBL_EPSILON * 0.5 * s) { LA_AT(a, l, l - 1) = 0.0; break; }
            }
            x = LA_AT(a, nn, nn);
            if (l == nn) {
                wr[nn - 1] = x + t;
                wi[nn - 1] = 0.0;
                nn--;
            } else {
                y = LA_AT(a, nn - 1, nn - 1);
                w = LA_AT(a, nn, nn - 1) * LA_AT(a, nn - 1, nn);
                if (l == nn - 1) {
                    p = 0.5 * (y - x);
                    q = p * p + w;
                    z = sqrt(fabs(q));
                    x += t;
                    if (q >= 0.0) {
                        z = p + (p >= 0.0 ? fabs(z) : -fabs(z));
                        wr[nn - 2] = wr[nn - 1] = x + z;
                        if (z != 0.0) wr[nn - 1] = x - w / z;
                        wi[nn - 2] = wi[nn - 1] = 0.0;
                    } else {
                        wr[nn - 2] = wr[nn - 1] = x + p;
                        wi[nn - 2] = -z;
                        wi[nn - 1] = z;
                    }
                    nn -= 2;
                } else {
                    int m;
                    if (its == 60) { work->used = mark; return 1; }
                    if (its == 10 || its == 20 || its == 40) {
                        t += x;
                        for (int i = 1; i <= nn; i++) LA_AT(a, i, i) -= x;
                        s = fabs(LA_AT(a, nn, nn - 1)) + fabs(LA_AT(a, nn - 1, nn - 2));
                        y = x = 0.75 * s;
                        w = -0.4375 * s * s;
                    }
                    ++its;
                    for (m = nn - 2; m >= l; m--) {
                        z = LA_AT(a, m, m);
                        r = x - z;
                        s = y - z;
                        p = (r * s - w) / LA_AT(a, m + 1, m) + LA_AT(a, m, m + 1);
                        q = LA_AT(a, m + 1, m + 1) - z - r - s;
                        r = LA_AT(a, m + 2, m + 1);
                        s = fabs(p) + fabs(q) + fabs(r);
                        p /= s; q /= s; r /= s;
                        if (m == l) break;
                        u = fabs(LA_AT(a, m, m - 1)) * (fabs(q) + fabs(r));
                        v = fabs(p) * (fabs(LA_AT(a, m - 1, m - 1)) + fabs(z) + fabs(LA_AT(a, m + 1, m + 1)));
                        if (u <= DBL_EPSILON * 0.5 * v) break;
                    }
                    for (int i = m + 2; i <= nn; i++) {
                        LA_AT(a, i, i - 2) = 0.0;
                        if (i != m + 2) LA_AT(a, i, i - 3) = 0.0;
                    }
                    for (int k = m; k <= nn - 1; k++) {
                        if (k != m) {
                            p = LA_AT(a, k, k - 1);
                            q = LA_AT(a, k + 1, k - 1);
                            r = 0.0;
                            if (k != nn - 1) r = LA_AT(a, k + 2, k - 1);
                            if ((x = fabs(p) + fabs(q) + fabs(r)) != 0.0) { p /= x; q /= x; r /= x; }
                        }
                        double sq = sqrt(p * p + q * q + r * r);
                        s = p >= 0.0 ? sq : -sq;
                        if (s != 0.0) {
                            if (k == m) {
                                if (l != m) LA_AT(a, k, k - 1) = -LA_AT(a, k, k - 1);
                            } else {
                                LA_AT(a, k, k - 1) = -s * x;
                            }
                            p += s;
                            x = p / s; y = q / s; z = r / s;
                            q /= p; r /= p;
                            for (int j = k; j <= nn; j++) {
                                p = LA_AT(a, k, j) + q * LA_AT(a, k + 1, j);
                                if (k != nn - 1) { p += r * LA_AT(a, k + 2, j); LA_AT(a, k + 2, j) -= p * z; }
                                LA_AT(a, k + 1, j) -= p * y;
                                LA_AT(a, k, j) -= p * x;
                            }
                            int mmin = nn < k + 3 ? nn : k + 3;
                            for (int i = l; i <= mmin; i++) {
                                p = x * LA_AT(a, i, k) + y * LA_AT(a, i, k + 1);
                                if (k != nn - 1) { p += z * LA_AT(a, i, k + 2); LA_AT(a, i, k + 2) -= p * r; }
                                LA_AT(a, i, k + 1) -= p * q;
                                LA_AT(a, i, k) -= p;
                            }
                        }
                    }
                }
            }
        } while (nn >= 1 && l < nn - 1);
    }
    work->used = mark;
    return work->failed;
}

/* ---- PBH test ---------------------------------------------------------------------- */

/* One-sided Jacobi on the `cols` columns (length `rows`) of g, column p at g + p * stride:
 * orthogonalizes them; the column norms are then the singular values. Returns the
 * smallest and the largest. */
static void jacobi_sigma(double *g, int stride, int rows, int cols, double *sigma_min,
                         double *sigma_max)
{
    for (int sweep = 0; sweep < 60; sweep++) {
        double off = 0.0;
        for (int p = 0; p < cols - 1; p++)
            for (int q = p + 1; q < cols; q++) {
                double *gp = g + p * stride, *gq = g + q * stride;
                double alpha = 0.0, beta = 0.0, gamma = 0.0;
                for (int i = 0; i < rows; i++) {
                    alpha += gp[i] * gp[i];
                    beta += gq[i] * gq[i];
                    gamma += gp[i] * gq[i];
                }
                if (gamma == 0.0 || fabs(gamma) <= 1e-300) continue;
                double c = fabs(gamma) / sqrt(alpha * beta);
                if (c > off) off = c;
                if (c < 1e-15) continue;
                double zeta = (beta - alpha) / (2.0 * gamma);
                double t = (zeta >= 0.0 ? 1.0 : -1.0) / (fabs(zeta) + sqrt(1.0 + zeta * zeta));
                double cs = 1.0 / sqrt(1.0 + t * t), sn = cs * t;
                for (int i = 0; i < rows; i++) {
                    double x = gp[i], y = gq[i];
                    gp[i] = cs * x - sn * y;
                    gq[i] = sn * x + cs * y;
                }
            }
        if (off < 1e-15) break;
    }
    double lo = INFINITY, hi = 0.0;
    for (int p = 0; p < cols; p++) {
        double s = 0.0;
        for (int i = 0; i < rows; i++) s = hypot(s, g[p * stride + i]);
        if (s < lo) lo = s;
        if (s > hi) hi = s;
    }
    *sigma_min = lo;
    *sigma_max = hi;
}

CTL_API void la_pbh_sigma(int n, la_view A, const double *b, double lre, double lim,
                          double *sigma_min, double *sigma_max, la_work *w)
{
    /* M = [A - lambda I, b] (n x (n+1), complex). Its real embedding
     * [[Re, -Im], [Im, Re]] has each singular value of M twice. One-sided Jacobi
     * orthogonalizes the 2n columns of the embedding of M^H (length 2n + 2); the
     * column norms are then the singular values. */
    int m = n + 1;
    size_t mark = w->used;
    la_view g = la_take(w, 2 * n, 2 * m);  /* g[col][row] */
    /* M^H (m x n): (M^H)_kj = conj(M_jk). Embedding of C = Cr + i Ci:
     * [[Cr, -Ci], [Ci, Cr]]; here Cr_kj = Re M_jk, Ci_kj = -Im M_jk. */
    for (int j = 0; j < n; j++)
        for (int k = 0; k < m; k++) {
            double re = k < n ? LA_AT(A, j, k) - (j == k ? lre : 0.0) : b[j];
            double im = (k < n && j == k) ? -lim : 0.0;
            double cr = re, ci = -im;
            LA_AT(g, j, k) = cr;          LA_AT(g, n + j, k) = -ci;
            LA_AT(g, j, m + k) = ci;      LA_AT(g, n + j, m + k) = cr;
        }
    jacobi_sigma(g.p, g.ld, 2 * m, 2 * n, sigma_min, sigma_max);
    w->used = mark;
}

CTL_API void la_pbh_weight_sigma(int n, la_view A, const double *w, double lre,
                                 double lim, double *sigma_min, double *sigma_max,
                                 la_work *work)
{
    /* M = [A - lambda I; diag(w)] (2n x n, complex), embedded as [[Mr, -Mi], [Mi, Mr]]
     * (4n x 2n, each singular value of M twice); one-sided Jacobi on its 2n columns. */
    int rows = 2 * n;                       /* rows of M */
    size_t mark = work->used;
    la_view g = la_take(work, 2 * n, 2 * rows);   /* g[col][row] */
    for (int j = 0; j < n; j++) {           /* column j of M: Mr in g[j], Mi in g[n + j] */
        for (int i = 0; i < n; i++) {
            double re = LA_AT(A, i, j) - (i == j ? lre : 0.0), im = i == j ? -lim : 0.0;
            LA_AT(g, j, i) = re;          LA_AT(g, j, rows + i) = im;          /* [Mr; Mi] */
            LA_AT(g, n + j, i) = -im;     LA_AT(g, n + j, rows + i) = re;      /* [-Mi; Mr] */
        }
        LA_AT(g, j, n + j) = w[j];
        LA_AT(g, n + j, rows + n + j) = w[j];
    }
    jacobi_sigma(g.p, g.ld, 2 * rows, 2 * n, sigma_min, sigma_max);
    work->used = mark;
}
