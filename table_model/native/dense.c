/*
 * dense.c: the dense matrix numerics shared by the native models (see dense.h).
 */
#include <float.h>
#include <math.h>
#include <string.h>

#include "dense.h"

LA_API void la_zero(la_mat *A) { memset(A, 0, sizeof *A); }

/* The loops of the products below run over the result's columns innermost: each entry
 * is still the sum over l in ascending order from 0.0 (the same bits as the dot-product
 * loop), but the entries' sums are independent, so they do not wait on one another's
 * additions (four to five times faster on small matrices). */
LA_API void la_mul(int r, int k, int c, const la_mat *A, const la_mat *B, la_mat *C)
{
    for (int i = 0; i < r; i++) {
        double *Ci = C->a[i];
        for (int j = 0; j < c; j++) Ci[j] = 0.0;
        for (int l = 0; l < k; l++) {
            const double a = A->a[i][l], *Bl = B->a[l];
            for (int j = 0; j < c; j++) Ci[j] += a * Bl[j];
        }
    }
}

LA_API double la_norm_inf(int r, int c, const la_mat *A)
{
    double norm = 0.0;
    for (int i = 0; i < r; i++) {
        double s = 0.0;
        for (int j = 0; j < c; j++) s += fabs(A->a[i][j]);
        if (s > norm) norm = s;
    }
    return norm;
}

LA_API int la_lu(int n, la_mat *A, int *piv)
{
    int singular = 0;
    for (int k = 0; k < n; k++) {
        int p = k;
        double best = fabs(A->a[k][k]);
        for (int i = k + 1; i < n; i++)
            if (fabs(A->a[i][k]) > best) { best = fabs(A->a[i][k]); p = i; }
        piv[k] = p;
        if (p != k)
            for (int j = 0; j < n; j++) {
                double t = A->a[k][j]; A->a[k][j] = A->a[p][j]; A->a[p][j] = t;
            }
        if (A->a[k][k] == 0.0) { singular = 1; continue; }
        for (int i = k + 1; i < n; i++) {
            double f = A->a[i][k] / A->a[k][k];
            A->a[i][k] = f;
            for (int j = k + 1; j < n; j++) A->a[i][j] -= f * A->a[k][j];
        }
    }
    return singular;
}

LA_API void la_lu_solve(int n, const la_mat *LU, const int *piv, int c, la_mat *B)
{
    for (int k = 0; k < n; k++)
        if (piv[k] != k)
            for (int j = 0; j < c; j++) {
                double t = B->a[k][j]; B->a[k][j] = B->a[piv[k]][j]; B->a[piv[k]][j] = t;
            }
    /* Column by column, each entry's updates in ascending l (as la_mul: the columns
     * innermost, the same bits). */
    for (int i = 1; i < n; i++)
        for (int l = 0; l < i; l++) {
            const double f = LU->a[i][l];
            for (int j = 0; j < c; j++) B->a[i][j] -= f * B->a[l][j];
        }
    for (int i = n - 1; i >= 0; i--) {
        for (int l = i + 1; l < n; l++) {
            const double f = LU->a[i][l];
            for (int j = 0; j < c; j++) B->a[i][j] -= f * B->a[l][j];
        }
        for (int j = 0; j < c; j++) B->a[i][j] = B->a[i][j] / LU->a[i][i];
    }
}

/* ---- matrix exponential ----------------------------------------------------------- */

/* w_out = |A| w_in, the power iteration scipy uses to bound ||A^(2m+1)|| (row-major:
 * the infinity norm; scipy's column-major view of a C array is the transpose). */
static void la_abs_spin(int n, const la_mat *absA, const double *in, double *out)
{
    for (int i = 0; i < n; i++) out[i] = 0.0;
    for (int j = 0; j < n; j++)            /* each out[i] summed in ascending j */
        for (int i = 0; i < n; i++) out[i] += absA->a[i][j] * in[j];
}

static double la_vmax(int n, const double *w)
{
    double m = 0.0;
    for (int i = 0; i < n; i++) if (w[i] > m) m = w[i];
    return m;
}

static void la_spin_twice(int n, const la_mat *absA, double *w0, double *w1, int times)
{
    for (int t = 0; t < times; t++) {
        la_abs_spin(n, absA, w1, w0);
        la_abs_spin(n, absA, w0, w1);
    }
}

/* Extra squarings for the Pade error bound; LA_TOO_MANY for a non-finite bound
 * (the conversion to int is done only on values in range). */
#define LA_TOO_MANY 1001
static int la_ell(double temp, double normA, double coeff, double div)
{
    double lm = ceil(log2(temp / normA / coeff) / div);
    if (!(lm > 0.0)) return 0;               /* also temp = 0 (a nilpotent |A|) */
    return lm < LA_TOO_MANY ? (int)lm : LA_TOO_MANY;
}

/* Z = X Y for n x n matrices that are zero below the leading nb x nb block (X[i][j] = 0 for
 * i >= nb > j, and so Y and Z: the polynomials of such a matrix): the zero block's terms
 * are left out. Each entry is the sum in ascending l from 0.0 of la_mul, less terms that
 * are +-0 (which leave a sum from +0.0 unchanged), so the bits are la_mul's; nb = n is
 * la_mul itself. */
static void la_mul_block(int n, int nb, const la_mat *X, const la_mat *Y, la_mat *Z)
{
    if (nb >= n) {
        la_mul(n, n, n, X, Y, Z);
        return;
    }
    for (int i = 0; i < n; i++) {
        double *Zi = Z->a[i];
        for (int j = 0; j < n; j++) Zi[j] = 0.0;
        if (i < nb)
            for (int l = 0; l < nb; l++) {
                const double a = X->a[i][l], *Yl = Y->a[l];
                for (int j = 0; j < n; j++) Zi[j] += a * Yl[j];
            }
        for (int l = nb; l < n; l++) {
            const double a = X->a[i][l], *Yl = Y->a[l];
            for (int j = nb; j < n; j++) Zi[j] += a * Yl[j];
        }
    }
}

/* U, V of the Pade approximant of order m from the powers; R = (V - U)^-1 (V + U). */
static void la_pade(int n, int nb, int m, const la_mat *A, const la_mat *A2, const la_mat *A4,
                 const la_mat *A6, const la_mat *A8, la_mat *R)
{
    static const double b3[] = {120.0, 60.0, 12.0, 1.0};
    static const double b5[] = {30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0};
    static const double b7[] = {17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0,
                                56.0, 1.0};
    static const double b9[] = {17643225600.0, 8821612800.0, 2075673600.0, 302702400.0,
                                30270240.0, 2162160.0, 110880.0, 3960.0, 90.0, 1.0};
    static const double b13[] = {64764752532480000.0, 32382376266240000.0, 7771770303897600.0,
                                 1187353796428800.0, 129060195264000.0, 10559470521600.0,
                                 670442572800.0, 33522128640.0, 1323241920.0, 40840800.0,
                                 960960.0, 16380.0, 182.0, 1.0};
    la_mat inner = {{{0}}}, U = {{{0}}}, V = {{{0}}};
    la_zero(&inner);
    la_zero(&V);
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            double e = (i == j) ? 1.0 : 0.0;
            double a2 = A2->a[i][j], a4 = A4->a[i][j], a6 = A6->a[i][j];
            switch (m) {
            case 3:
                inner.a[i][j] = a2 + b3[1] * e;
                V.a[i][j] = b3[2] * a2 + b3[0] * e;
                break;
            case 5:
                inner.a[i][j] = a4 + b5[3] * a2 + b5[1] * e;
                V.a[i][j] = b5[4] * a4 + b5[2] * a2 + b5[0] * e;
                break;
            case 7:
                inner.a[i][j] = a6 + b7[5] * a4 + b7[3] * a2 + b7[1] * e;
                V.a[i][j] = b7[6] * a6 + b7[4] * a4 + b7[2] * a2 + b7[0] * e;
                break;
            case 9: {
                double a8 = A8->a[i][j];
                inner.a[i][j] = a8 + b9[7] * a6 + b9[5] * a4 + b9[3] * a2 + b9[1] * e;
                V.a[i][j] = b9[8] * a8 + b9[6] * a6 + b9[4] * a4 + b9[2] * a2 + b9[0] * e;
                break;
            }
            default:
                /* inner = N, T = M (for A6 (..)), V = R part, later + A6 (P part) */
                inner.a[i][j] = b13[7] * a6 + b13[5] * a4 + b13[3] * a2 + b13[1] * e;
                V.a[i][j] = b13[6] * a6 + b13[4] * a4 + b13[2] * a2 + b13[0] * e;
                break;
            }
        }
    if (m == 13) {
        la_mat Pq = {{{0}}}, Mw = {{{0}}}, prod = {{{0}}};
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) {
                double a2 = A2->a[i][j], a4 = A4->a[i][j], a6 = A6->a[i][j];
                Pq.a[i][j] = b13[12] * a6 + b13[10] * a4 + b13[8] * a2;
                Mw.a[i][j] = a6 + b13[11] * a4 + b13[9] * a2;
            }
        la_mul_block(n, nb, A6, &Pq, &prod);
        for (int i = 0; i < n; i++) for (int j = 0; j < n; j++) V.a[i][j] += prod.a[i][j];
        la_mul_block(n, nb, A6, &Mw, &prod);
        for (int i = 0; i < n; i++) for (int j = 0; j < n; j++) inner.a[i][j] += prod.a[i][j];
    }
    la_mul_block(n, nb, A, &inner, &U);
    /* R = I + 2 (V - U)^-1 U; V - U in inner's place and the solution in U's (both free
     * by then: fewer matrices on the stack). */
    int piv[LA_MAX];
    la_mat *M = &inner;
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) M->a[i][j] = V.a[i][j] - U.a[i][j];
    la_lu(n, M, piv);
    la_lu_solve(n, M, piv, n, &U);
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) R->a[i][j] = 2.0 * U.a[i][j] + (i == j ? 1.0 : 0.0);
}

/* la_expm of a matrix zero below its leading nb x nb block (la_mul_block). */
static int la_expm_structured(int n, int nb, const la_mat *A, la_mat *E)
{
    static const double theta[5] = {1.495585217958292e-002, 2.539398330063230e-001,
                                    9.504178996162932e-001, 2.097847961257068e+000,
                                    4.250000000000000e+000};
    static const double coeff[5] = {1.1191048088221578e-11, 1.1167770708198077e-06,
                                    4.9826124310493469e-01, 6.5662862500000000e+05,
                                    1.2573361865339437e+19};
    int diagonal = 1;
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++)
            if (!isfinite(A->a[i][j])) return 1;
    for (int i = 0; i < n && diagonal; i++)
        for (int j = 0; j < n; j++)
            if (i != j && A->a[i][j] != 0.0) { diagonal = 0; break; }
    la_zero(E);
    if (diagonal) {
        for (int i = 0; i < n; i++) E->a[i][i] = exp(A->a[i][i]);
        return 0;
    }
    la_mat A1 = *A, A2 = {{{0}}}, A4 = {{{0}}}, A6 = {{{0}}}, A8 = {{{0}}};
    la_mat absA = {{{0}}};
    double w0[LA_MAX], w1[LA_MAX], ones[LA_MAX];
    int m = 0, s = 0;
    for (int i = 0; i < n; i++) {
        ones[i] = 1.0;
        for (int j = 0; j < n; j++) absA.a[i][j] = fabs(A->a[i][j]);
    }
    la_abs_spin(n, &absA, ones, w1);
    double normA = la_vmax(n, w1);
    la_mul_block(n, nb, &A1, &A1, &A2);
    la_mul_block(n, nb, &A2, &A2, &A4);
    la_mul_block(n, nb, &A4, &A2, &A6);
    la_zero(&A8);
    double d4 = pow(la_norm_inf(n, n, &A4), 0.25);
    double d6 = pow(la_norm_inf(n, n, &A6), 1.0 / 6.0);
    double eta0 = fmax(d4, d6);
    la_spin_twice(n, &absA, w0, w1, 3);                             /* |A|^7 */
    if (eta0 < theta[0] && la_ell(la_vmax(n, w1), normA, coeff[0], 6.0) == 0) m = 3;
    if (!m) {
        la_spin_twice(n, &absA, w0, w1, 2);                         /* |A|^11 */
        if (eta0 < theta[1] && la_ell(la_vmax(n, w1), normA, coeff[1], 10.0) == 0) m = 5;
    }
    double d8 = 0.0, eta2 = 0.0;
    if (!m) {
        la_mul_block(n, nb, &A4, &A4, &A8);
        d8 = pow(la_norm_inf(n, n, &A8), 0.125);
        eta2 = fmax(d6, d8);
        la_spin_twice(n, &absA, w0, w1, 2);                         /* |A|^15 */
        if (eta2 < theta[2] && la_ell(la_vmax(n, w1), normA, coeff[2], 14.0) == 0) m = 7;
    }
    if (!m) {
        la_spin_twice(n, &absA, w0, w1, 2);                         /* |A|^19 */
        if (eta2 < theta[3] && la_ell(la_vmax(n, w1), normA, coeff[3], 18.0) == 0) m = 9;
    }
    if (!m) {
        la_mat A10 = {{{0}}};
        la_mul_block(n, nb, &A6, &A4, &A10);
        double d10 = pow(la_norm_inf(n, n, &A10), 0.1);
        double eta4 = fmin(eta2, fmax(d8, d10));
        double squarings = ceil(log2(eta4 / theta[4]));
        if (!(squarings < LA_TOO_MANY)) return 1;      /* a norm overflowed */
        s = squarings > 0.0 ? (int)squarings : 0;
        if (s != 0) {
            double f = pow(2.0, -s);
            for (int i = 0; i < n; i++)
                for (int j = 0; j < n; j++) absA.a[i][j] *= f;
            double g = pow(2.0, -19.0 * s);
            for (int i = 0; i < n; i++) w1[i] *= g;
            normA *= f;
        }
        la_spin_twice(n, &absA, w0, w1, 4);                         /* |A|^27 */
        s += la_ell(la_vmax(n, w1), normA, coeff[4], 26.0);
        if (s >= LA_TOO_MANY) return 1;
        m = 13;
        if (s != 0) {
            double s0 = pow(2.0, -s), s1 = pow(4.0, -s), s2 = pow(16.0, -s), s3 = pow(64.0, -s);
            for (int i = 0; i < n; i++)
                for (int j = 0; j < n; j++) {
                    A1.a[i][j] *= s0; A2.a[i][j] *= s1; A4.a[i][j] *= s2; A6.a[i][j] *= s3;
                }
        }
    }
    la_pade(n, nb, m, &A1, &A2, &A4, &A6, &A8, E);
    for (int k = 0; k < s; k++) {
        la_mat T = *E;
        la_mul_block(n, nb, &T, &T, E);
    }
    return 0;
}

LA_API int la_expm(int n, const la_mat *A, la_mat *E) { return la_expm_structured(n, n, A, E); }

LA_API int la_expm_block(int n, int nb, const la_mat *A, la_mat *E)
{
    for (int i = nb; i < n; i++)
        for (int j = 0; j < nb; j++)
            if (A->a[i][j] != 0.0) return la_expm(n, A, E);    /* not of that form */
    return la_expm_structured(n, nb < 0 ? 0 : nb, A, E);
}

/* ---- phi-function products --------------------------------------------------------- */

/* Powers of two d (d[i] = 2^e) that roughly equalize the 1-norms of row and column i of
 * D^-1 A D (Parlett and Reinsch's balancing with 1-norms, a few sweeps): exact to apply,
 * cheap (no square roots), and enough to bring the norm of a matrix whose entries span
 * many orders of magnitude (a Jacobian in mixed units) near its spectral radius. */
static void la_balance_1norm(int n, const la_mat *A, double *d)
{
    for (int i = 0; i < n; i++) d[i] = 1.0;
    for (int sweep = 0; sweep < 8; sweep++) {
        int changed = 0;
        for (int i = 0; i < n; i++) {
            double c = 0.0, r = 0.0;            /* of D^-1 A D, without the diagonal */
            for (int k = 0; k < n; k++) {
                if (k == i) continue;
                c += fabs(A->a[k][i]) * d[i] / d[k];
                r += fabs(A->a[i][k]) * d[k] / d[i];
            }
            if (!(c > 0.0 && r > 0.0 && isfinite(c + r))) continue;
            /* f = 2^e closest to sqrt(r / c): c f = r / f. */
            int e = (int)lround(0.5 * log2(r / c));
            if (e == 0 || (c * ldexp(1.0, e) + r * ldexp(1.0, -e)) >= 0.95 * (c + r)) continue;
            d[i] = ldexp(d[i], e);
            changed = 1;
        }
        if (!changed) break;
    }
}

LA_API int la_phi_times(int n, const la_mat *A, const double *v, int k, double *out)
{
    double d[LA_MAX], w[LA_MAX], term[LA_MAX], next[LA_MAX], sum[LA_MAX];
    la_mat B;
    double norm = 0.0, fact = 1.0;
    if (n < 1 || n >= LA_MAX || k < 1 || k >= LA_MAX - n) return 1;
    for (int i = 0; i < n; i++) {
        if (!isfinite(v[i])) return 1;
        for (int j = 0; j < n; j++)
            if (!isfinite(A->a[i][j])) return 1;
    }
    la_balance_1norm(n, A, d);
    for (int j = 0; j < n; j++) {
        double col = 0.0;
        for (int i = 0; i < n; i++) {
            B.a[i][j] = A->a[i][j] / d[i] * d[j];
            col += fabs(B.a[i][j]);
        }
        if (col > norm) norm = col;
    }
    if (norm <= LA_PHI_TAYLOR_NORM) {
        /* phi_k(B) w = sum_j B^j w / (j + k)!, the terms by B term / (j + k). Past the
         * hump (j > norm) the terms fall at least by norm / j each: stop when one is below
         * round-off of the sum; the cancellation is bounded by the hump's height, at most
         * e^norm (about 3e3 at the bound, a few ulp of the result in practice). */
        for (int i = 2; i <= k; i++) fact *= i;
        for (int i = 0; i < n; i++) {
            w[i] = v[i] / d[i];
            term[i] = w[i] / fact;
            sum[i] = term[i];
        }
        for (int j = 1; j <= LA_PHI_TAYLOR_TERMS; j++) {
            double tmax = 0.0, smax = 0.0;
            for (int i = 0; i < n; i++) {
                double acc = 0.0;
                for (int m = 0; m < n; m++) acc += B.a[i][m] * term[m];
                next[i] = acc / (double)(j + k);
            }
            for (int i = 0; i < n; i++) {
                term[i] = next[i];
                sum[i] += term[i];
                if (fabs(term[i]) > tmax) tmax = fabs(term[i]);
                if (fabs(sum[i]) > smax) smax = fabs(sum[i]);
            }
            if (j > norm && tmax <= 0x1p-54 * smax) {
                for (int i = 0; i < n; i++) out[i] = d[i] * sum[i];
                return 0;
            }
        }
    }
    /* A larger norm (or a series that did not settle): the augmented matrix's exponential
     * (Al-Mohy and Higham 2011, Theorem 2.1), in the balanced basis. */
    {
        la_mat M, E;
        la_zero(&M);
        for (int i = 0; i < n; i++) {
            for (int j = 0; j < n; j++) M.a[i][j] = B.a[i][j];
            M.a[i][n] = v[i] / d[i];
        }
        for (int i = 0; i < k - 1; i++) M.a[n + i][n + i + 1] = 1.0;
        if (la_expm_block(n + k, n, &M, &E)) return 1;
        for (int i = 0; i < n; i++) out[i] = d[i] * E.a[i][n + k - 1];
    }
    return 0;
}

/* ---- balancing --------------------------------------------------------------------- */

LA_API void la_balance(int n, const la_mat *A0, double *scale)
{
    /* LAPACK 3.12 dgebal, job = 'S', ilo = 1, ihi = n. */
    const double sclfac = 2.0, factor = 0.95;
    const double sfmin1 = DBL_MIN / (DBL_EPSILON), sfmax1 = 1.0 / sfmin1;
    const double sfmin2 = sfmin1 * sclfac, sfmax2 = 1.0 / sfmin2;
    la_mat A = *A0;
    for (int i = 0; i < n; i++) scale[i] = 1.0;
    int noconv = 1, sweeps = 0;
    while (noconv && sweeps++ < 1000) {
        noconv = 0;
        for (int i = 0; i < n; i++) {
            double c = 0.0, r = 0.0, ca = 0.0, ra = 0.0;
            for (int k = 0; k < n; k++) {
                c = hypot(c, A.a[k][i]);
                r = hypot(r, A.a[i][k]);
                if (fabs(A.a[k][i]) > ca) ca = fabs(A.a[k][i]);
                if (fabs(A.a[i][k]) > ra) ra = fabs(A.a[i][k]);
            }
            if (c == 0.0 || r == 0.0) continue;
            if (isnan(c + ca + r + ra)) return;
            double g = r / sclfac, f = 1.0, s = c + r;
            while (c < g && fmax(f, fmax(c, ca)) < sfmax2 && fmin(r, fmin(g, ra)) > sfmin2) {
                f *= sclfac; c *= sclfac; ca *= sclfac;
                r /= sclfac; g /= sclfac; ra /= sclfac;
            }
            g = c / sclfac;
            while (g >= r && fmax(r, ra) < sfmax2 && fmin(fmin(f, c), fmin(g, ca)) > sfmin2) {
                f /= sclfac; c /= sclfac; g /= sclfac; ca /= sclfac;
                r *= sclfac; ra *= sclfac;
            }
            if (c + r >= factor * s) continue;
            if (f < 1.0 && scale[i] < 1.0 && f * scale[i] <= sfmin1) continue;
            if (f > 1.0 && scale[i] > 1.0 && scale[i] >= sfmax1 / f) continue;
            g = 1.0 / f;
            scale[i] *= f;
            noconv = 1;
            for (int k = 0; k < n; k++) A.a[i][k] *= g;
            for (int k = 0; k < n; k++) A.a[k][i] *= f;
        }
    }
}

/* ---- the balanced exponential and the ZOH discretization -------------------------- */

LA_API int la_expm_balanced(int n, const la_mat *M, la_mat *E)
{
    /* As table_model/discretization.py expm_balanced, operation for operation:
     * M_s = M / s_i * s_j, E = s_i * expm(M_s) / s_j (exact: powers of two). */
    double s[LA_MAX];
    la_mat Ms = {{{0}}}, Es = {{{0}}};
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++)
            if (!isfinite(M->a[i][j])) return 1;
    la_balance(n, M, s);
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) Ms.a[i][j] = M->a[i][j] / s[i] * s[j];
    if (la_expm(n, &Ms, &Es)) return 1;
    la_zero(E);
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) E->a[i][j] = s[i] * Es.a[i][j] / s[j];
    return 0;
}

LA_API int la_zoh(int n, int m, const la_mat *A, const la_mat *B, double dt, la_mat *Ad,
                  la_mat *Bd)
{
    la_mat M = {{{0}}}, E = {{{0}}};
    int failed = 0;
    if (n < 1 || m < 0 || n + m > LA_MAX) return 1;
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < n; j++) M.a[i][j] = A->a[i][j] * dt;
        for (int j = 0; j < m; j++) M.a[i][n + j] = B->a[i][j] * dt;
    }
    if (la_expm_balanced(n + m, &M, &E)) return 1;
    la_zero(Ad);
    la_zero(Bd);
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < n; j++) {
            Ad->a[i][j] = E.a[i][j];
            if (!isfinite(E.a[i][j])) failed = 1;
        }
        for (int j = 0; j < m; j++) {
            Bd->a[i][j] = E.a[i][n + j];
            if (!isfinite(E.a[i][n + j])) failed = 1;
        }
    }
    return failed;
}
