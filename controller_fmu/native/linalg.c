/*
 * linalg.c: the controller's own dense linear algebra (see linalg.h); the shared
 * products, LU, balancing and matrix exponential are in table_model/native/dense.c.
 */
#include <float.h>
#include <math.h>
#include <string.h>

#include "linalg.h"

CTL_API void la_eye(int n, la_mat *A)
{
    la_zero(A);
    for (int i = 0; i < n; i++) A->a[i][i] = 1.0;
}

CTL_API void la_mul_tn(int r, int k, int c, const la_mat *A, const la_mat *B, la_mat *C)
{
    for (int i = 0; i < r; i++)
        for (int j = 0; j < c; j++) {
            double s = 0.0;
            for (int l = 0; l < k; l++) s += A->a[l][i] * B->a[l][j];
            C->a[i][j] = s;
        }
}

CTL_API void la_mul_nt(int r, int k, int c, const la_mat *A, const la_mat *B, la_mat *C)
{
    for (int i = 0; i < r; i++)
        for (int j = 0; j < c; j++) {
            double s = 0.0;
            for (int l = 0; l < k; l++) s += A->a[i][l] * B->a[j][l];
            C->a[i][j] = s;
        }
}

CTL_API void la_transpose(int r, int c, const la_mat *A, la_mat *T)
{
    for (int i = 0; i < r; i++)
        for (int j = 0; j < c; j++) T->a[j][i] = A->a[i][j];
}

CTL_API int la_cholesky_ok(int n, const la_mat *A)
{
    la_mat L = {{{0}}};
    la_zero(&L);
    for (int j = 0; j < n; j++) {
        double s = A->a[j][j];
        for (int k = 0; k < j; k++) s -= L.a[j][k] * L.a[j][k];
        if (!(s > 0.0)) return 0;
        L.a[j][j] = sqrt(s);
        for (int i = j + 1; i < n; i++) {
            double t = A->a[i][j];
            for (int k = 0; k < j; k++) t -= L.a[i][k] * L.a[j][k];
            L.a[i][j] = t / L.a[j][j];
        }
    }
    return 1;
}


/* ---- Riccati and Stein equations --------------------------------------------------- */

static double rel_change(int n, const la_mat *X, const la_mat *Y)
{
    /* max |X - Y|_ij / sqrt(|Y_ii Y_jj|): a change that does not care about units */
    double worst = 0.0;
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            double d = sqrt(fabs(Y->a[i][i] * Y->a[j][j]));
            if (d == 0.0) d = 1.0;
            double e = fabs(X->a[i][j] - Y->a[i][j]) / d;
            if (!(e <= worst)) worst = e;
        }
    return worst;
}

CTL_API int la_dare_sda(int n, const la_mat *A, const la_mat *G, const la_mat *Q, la_mat *X)
{
    la_mat Ak = *A, Gk = *G, Hk = *Q;
    for (int it = 0; it < 100; it++) {
        la_mat W = {{{0}}}, T = {{{0}}}, T2 = {{{0}}}, AW = {{{0}}}, Hn = {{{0}}};
        int piv[LA_MAX];
        /* W = I + G H;  W^-1 A and W^-1 G through one LU */
        la_mul(n, n, n, &Gk, &Hk, &W);
        for (int i = 0; i < n; i++) W.a[i][i] += 1.0;
        if (la_lu(n, &W, piv)) return 1;
        T = Ak;                                   /* W^-1 A */
        la_lu_solve(n, &W, piv, n, &T);
        T2 = Gk;                                  /* W^-1 G */
        la_lu_solve(n, &W, piv, n, &T2);
        /* A+ = A W^-1 A ; G+ = G + A W^-1 G A' ; H+ = H + A' H W^-1 A */
        la_mat An = {{{0}}}, Gn = {{{0}}}, tmp = {{{0}}};
        la_mul(n, n, n, &Ak, &T, &An);
        la_mul(n, n, n, &Ak, &T2, &AW);
        la_mul_nt(n, n, n, &AW, &Ak, &tmp);
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) Gn.a[i][j] = Gk.a[i][j] + 0.5 * (tmp.a[i][j] + tmp.a[j][i]);
        la_mul(n, n, n, &Hk, &T, &AW);           /* H W^-1 A */
        la_mul_tn(n, n, n, &Ak, &AW, &tmp);       /* A' H W^-1 A */
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) Hn.a[i][j] = Hk.a[i][j] + 0.5 * (tmp.a[i][j] + tmp.a[j][i]);
        double change = rel_change(n, &Hn, &Hk);
        Ak = An; Gk = Gn; Hk = Hn;
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++)
                if (!isfinite(Hk.a[i][j])) return 1;
        if (change <= 1e-15) { *X = Hk; return 0; }
    }
    *X = Hk;
    return 1;
}

static int stein_doubling(int n, const la_mat *A, const la_mat *Q, la_mat *X)
{
    la_mat Ak = *A, Xk = *Q;
    for (int it = 0; it < 100; it++) {
        la_mat T = {{{0}}}, add = {{{0}}};
        la_mul(n, n, n, &Xk, &Ak, &T);
        la_mul_tn(n, n, n, &Ak, &T, &add);          /* A' X A */
        double worst = 0.0;
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) {
                double d = sqrt(fabs(Xk.a[i][i] * Xk.a[j][j]));
                if (d == 0.0) d = 1.0;
                double e = fabs(add.a[i][j]) / d;
                if (!(e <= worst)) worst = e;
            }
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) Xk.a[i][j] += 0.5 * (add.a[i][j] + add.a[j][i]);
        la_mul(n, n, n, &Ak, &Ak, &T);             /* A^2, into T: the stack is short */
        Ak = T;
        if (!isfinite(worst)) return 1;
        if (worst <= 1e-17) { *X = Xk; return 0; }
    }
    *X = Xk;
    return 1;
}

CTL_API int la_stein(int n, const la_mat *A, const la_mat *Q, la_mat *X)
{
    if (stein_doubling(n, A, Q, X)) return 1;
    /* One refinement: X + E with A' E A - E + Res = 0, Res the residual of X. */
    la_mat T = {{{0}}}, R = {{{0}}};
    la_mul(n, n, n, X, A, &T);
    la_mul_tn(n, n, n, A, &T, &R);
    la_mat *E = &T;                                 /* T is free: E in its place */
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) R.a[i][j] += Q->a[i][j] - X->a[i][j];
    for (int i = 0; i < n; i++)
        for (int j = i; j < n; j++) R.a[i][j] = R.a[j][i] = 0.5 * (R.a[i][j] + R.a[j][i]);
    if (stein_doubling(n, A, &R, E)) return 0;      /* the unrefined X stands */
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) X->a[i][j] += E->a[i][j];
    return 0;
}

/* ---- eigenvalues ------------------------------------------------------------------- */

CTL_API int la_eigenvalues(int n, const la_mat *A0, double *wr, double *wi)
{
    /* 1-based copy: elimination to Hessenberg form, then the shifted QR iteration. */
    /* Balanced first (as LAPACK dgeev does): the delay chain makes the
     * unbalanced matrix's small eigenvalues very sensitive. */
    double a[LA_MAX + 1][LA_MAX + 1], d[LA_MAX];
    la_balance(n, A0, d);
    for (int i = 1; i <= n; i++)
        for (int j = 1; j <= n; j++) a[i][j] = A0->a[i - 1][j - 1] / d[i - 1] * d[j - 1];
    for (int m = 2; m < n; m++) {
        double x = 0.0;
        int i = m;
        for (int j = m; j <= n; j++)
            if (fabs(a[j][m - 1]) > fabs(x)) { x = a[j][m - 1]; i = j; }
        if (i != m) {
            for (int j = m - 1; j <= n; j++) { double t = a[i][j]; a[i][j] = a[m][j]; a[m][j] = t; }
            for (int j = 1; j <= n; j++) { double t = a[j][i]; a[j][i] = a[j][m]; a[j][m] = t; }
        }
        if (x != 0.0)
            for (i = m + 1; i <= n; i++) {
                double y = a[i][m - 1];
                if (y != 0.0) {
                    y /= x;
                    a[i][m - 1] = y;
                    for (int j = m; j <= n; j++) a[i][j] -= y * a[m][j];
                    for (int j = 1; j <= n; j++) a[j][m] += y * a[j][i];
                }
            }
    }
    for (int i = 1; i <= n; i++)
        for (int j = 1; j < i - 1; j++) a[i][j] = 0.0;
    double anorm = 0.0;
    for (int i = 1; i <= n; i++)
        for (int j = (i > 1 ? i - 1 : 1); j <= n; j++) anorm += fabs(a[i][j]);
    int nn = n, l = 1;
    double t = 0.0, x, y, z, w, v, u, s, r = 0.0, q = 0.0, p = 0.0;
    while (nn >= 1) {
        int its = 0;
        do {
            for (l = nn; l >= 2; l--) {
                s = fabs(a[l - 1][l - 1]) + fabs(a[l][l]);
                if (s == 0.0) s = anorm;
                if (fabs(a[l][l - 1]) <= DBL_EPSILON * 0.5 * s) { a[l][l - 1] = 0.0; break; }
            }
            x = a[nn][nn];
            if (l == nn) {
                wr[nn - 1] = x + t;
                wi[nn - 1] = 0.0;
                nn--;
            } else {
                y = a[nn - 1][nn - 1];
                w = a[nn][nn - 1] * a[nn - 1][nn];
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
                    if (its == 60) return 1;
                    if (its == 10 || its == 20 || its == 40) {
                        t += x;
                        for (int i = 1; i <= nn; i++) a[i][i] -= x;
                        s = fabs(a[nn][nn - 1]) + fabs(a[nn - 1][nn - 2]);
                        y = x = 0.75 * s;
                        w = -0.4375 * s * s;
                    }
                    ++its;
                    for (m = nn - 2; m >= l; m--) {
                        z = a[m][m];
                        r = x - z;
                        s = y - z;
                        p = (r * s - w) / a[m + 1][m] + a[m][m + 1];
                        q = a[m + 1][m + 1] - z - r - s;
                        r = a[m + 2][m + 1];
                        s = fabs(p) + fabs(q) + fabs(r);
                        p /= s; q /= s; r /= s;
                        if (m == l) break;
                        u = fabs(a[m][m - 1]) * (fabs(q) + fabs(r));
                        v = fabs(p) * (fabs(a[m - 1][m - 1]) + fabs(z) + fabs(a[m + 1][m + 1]));
                        if (u <= DBL_EPSILON * 0.5 * v) break;
                    }
                    for (int i = m + 2; i <= nn; i++) {
                        a[i][i - 2] = 0.0;
                        if (i != m + 2) a[i][i - 3] = 0.0;
                    }
                    for (int k = m; k <= nn - 1; k++) {
                        if (k != m) {
                            p = a[k][k - 1];
                            q = a[k + 1][k - 1];
                            r = 0.0;
                            if (k != nn - 1) r = a[k + 2][k - 1];
                            if ((x = fabs(p) + fabs(q) + fabs(r)) != 0.0) { p /= x; q /= x; r /= x; }
                        }
                        double sq = sqrt(p * p + q * q + r * r);
                        s = p >= 0.0 ? sq : -sq;
                        if (s != 0.0) {
                            if (k == m) {
                                if (l != m) a[k][k - 1] = -a[k][k - 1];
                            } else {
                                a[k][k - 1] = -s * x;
                            }
                            p += s;
                            x = p / s; y = q / s; z = r / s;
                            q /= p; r /= p;
                            for (int j = k; j <= nn; j++) {
                                p = a[k][j] + q * a[k + 1][j];
                                if (k != nn - 1) { p += r * a[k + 2][j]; a[k + 2][j] -= p * z; }
                                a[k + 1][j] -= p * y;
                                a[k][j] -= p * x;
                            }
                            int mmin = nn < k + 3 ? nn : k + 3;
                            for (int i = l; i <= mmin; i++) {
                                p = x * a[i][k] + y * a[i][k + 1];
                                if (k != nn - 1) { p += z * a[i][k + 2]; a[i][k + 2] -= p * r; }
                                a[i][k + 1] -= p * q;
                                a[i][k] -= p;
                            }
                        }
                    }
                }
            }
        } while (nn >= 1 && l < nn - 1);
    }
    return 0;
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

CTL_API void la_pbh_sigma(int n, const la_mat *A, const double *b, double lre, double lim,
                          double *sigma_min, double *sigma_max)
{
    /* M = [A - lambda I, b] (n x (n+1), complex). Its real embedding
     * [[Re, -Im], [Im, Re]] has each singular value of M twice. One-sided Jacobi
     * orthogonalizes the 2n columns of the embedding of M^H (length 2n + 2); the
     * column norms are then the singular values. */
    enum { ROWS = 2 * LA_MAX + 2, COLS = 2 * LA_MAX };
    double g[COLS][ROWS];                   /* g[col][row] */
    int m = n + 1;
    memset(g, 0, sizeof g);
    /* M^H (m x n): (M^H)_kj = conj(M_jk). Embedding of C = Cr + i Ci:
     * [[Cr, -Ci], [Ci, Cr]]; here Cr_kj = Re M_jk, Ci_kj = -Im M_jk. */
    for (int j = 0; j < n; j++)
        for (int k = 0; k < m; k++) {
            double re = k < n ? A->a[j][k] - (j == k ? lre : 0.0) : b[j];
            double im = (k < n && j == k) ? -lim : 0.0;
            double cr = re, ci = -im;
            g[j][k] = cr;          g[n + j][k] = -ci;
            g[j][m + k] = ci;      g[n + j][m + k] = cr;
        }
    jacobi_sigma(&g[0][0], ROWS, 2 * m, 2 * n, sigma_min, sigma_max);
}

CTL_API void la_pbh_weight_sigma(int n, const la_mat *A, const double *w, double lre,
                                 double lim, double *sigma_min, double *sigma_max)
{
    /* M = [A - lambda I; diag(w)] (2n x n, complex), embedded as [[Mr, -Mi], [Mi, Mr]]
     * (4n x 2n, each singular value of M twice); one-sided Jacobi on its 2n columns. */
    enum { ROWS = 4 * LA_MAX, COLS = 2 * LA_MAX };
    double g[COLS][ROWS];                   /* g[col][row] */
    int rows = 2 * n;                       /* rows of M */
    memset(g, 0, sizeof g);
    for (int j = 0; j < n; j++) {           /* column j of M: Mr in g[j], Mi in g[n + j] */
        for (int i = 0; i < n; i++) {
            double re = A->a[i][j] - (i == j ? lre : 0.0), im = i == j ? -lim : 0.0;
            g[j][i] = re;          g[j][rows + i] = im;          /* [Mr; Mi] */
            g[n + j][i] = -im;     g[n + j][rows + i] = re;      /* [-Mi; Mr] */
        }
        g[j][n + j] = w[j];
        g[n + j][rows + n + j] = w[j];
    }
    jacobi_sigma(&g[0][0], ROWS, 2 * rows, 2 * n, sigma_min, sigma_max);
}
