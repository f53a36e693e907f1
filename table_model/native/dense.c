/*
 * dense.c: the dense matrix numerics shared by the native models (see dense.h).
 */
#include <float.h>
#include <math.h>
#include <string.h>

#include "dense.h"

LA_API void la_work_init(la_work *w, double *base, size_t size)
{
    w->base = base;
    w->size = base ? size : 0;
    w->used = w->peak = 0;
    w->failed = 0;
}

LA_API la_view la_take(la_work *w, int r, int c)
{
    la_view V;
    size_t count = (size_t)(r > 0 ? r : 0) * (size_t)(c > 0 ? c : 0);
    if (count > w->size - w->used) {
        w->failed = 1;
        V.p = w->base;
        V.ld = 0;
        return V;
    }
    V.p = w->base + w->used;
    V.ld = c;
    w->used += count;
    if (w->used > w->peak) w->peak = w->used;
    for (size_t i = 0; i < count; i++) V.p[i] = 0.0;
    return V;
}

LA_API la_view la_view_of(const la_mat *M)
{
    /* The view is writable so that one type serves inputs and outputs; a callee writes
     * only its outputs. */
    la_view V;
    V.p = (double *)&M->a[0][0];
    V.ld = LA_MAX;
    return V;
}

LA_API void la_copy(int r, int c, la_view A, la_view C)
{
    for (int i = 0; i < r; i++)
        for (int j = 0; j < c; j++) LA_AT(C, i, j) = LA_AT(A, i, j);
}

LA_API void la_zero(int r, int c, la_view A)
{
    for (int i = 0; i < r; i++)
        for (int j = 0; j < c; j++) LA_AT(A, i, j) = 0.0;
}

/* The loops of the products below run over the result's columns innermost: each entry
 * is still the sum over l in ascending order from 0.0 (the same bits as the dot-product
 * loop), but the entries' sums are independent, so they do not wait on one another's
 * additions (four to five times faster on small matrices). */
LA_API void la_mul(int r, int k, int c, la_view A, la_view B, la_view C)
{
    for (int i = 0; i < r; i++) {
        double *Ci = &LA_AT(C, i, 0);
        for (int j = 0; j < c; j++) Ci[j] = 0.0;
        for (int l = 0; l < k; l++) {
            const double a = LA_AT(A, i, l), *Bl = &LA_AT(B, l, 0);
            for (int j = 0; j < c; j++) Ci[j] += a * Bl[j];
        }
    }
}

LA_API double la_norm_inf(int r, int c, la_view A)
{
    double norm = 0.0;
    for (int i = 0; i < r; i++) {
        double s = 0.0;
        for (int j = 0; j < c; j++) s += fabs(LA_AT(A, i, j));
        if (s > norm) norm = s;
    }
    return norm;
}

LA_API int la_lu(int n, la_view A, int *piv)
{
    int singular = 0;
    for (int k = 0; k < n; k++) {
        int p = k;
        double best = fabs(LA_AT(A, k, k));
        for (int i = k + 1; i < n; i++)
            if (fabs(LA_AT(A, i, k)) > best) { best = fabs(LA_AT(A, i, k)); p = i; }
        piv[k] = p;
        if (p != k)
            for (int j = 0; j < n; j++) {
                double t = LA_AT(A, k, j); LA_AT(A, k, j) = LA_AT(A, p, j); LA_AT(A, p, j) = t;
            }
        if (LA_AT(A, k, k) == 0.0) { singular = 1; continue; }
        for (int i = k + 1; i < n; i++) {
            double f = LA_AT(A, i, k) / LA_AT(A, k, k);
            LA_AT(A, i, k) = f;
            for (int j = k + 1; j < n; j++) LA_AT(A, i, j) -= f * LA_AT(A, k, j);
        }
    }
    return singular;
}

LA_API void la_lu_solve(int n, la_view LU, const int *piv, int c, la_view B)
{
    for (int k = 0; k < n; k++)
        if (piv[k] != k)
            for (int j = 0; j < c; j++) {
                double t = LA_AT(B, k, j); LA_AT(B, k, j) = LA_AT(B, piv[k], j); LA_AT(B, piv[k], j) = t;
            }
    /* Column by column, each entry's updates in ascending l (as la_mul: the columns
     * innermost, the same bits). */
    for (int i = 1; i < n; i++)
        for (int l = 0; l < i; l++) {
            const double f = LA_AT(LU, i, l);
            for (int j = 0; j < c; j++) LA_AT(B, i, j) -= f * LA_AT(B, l, j);
        }
    for (int i = n - 1; i >= 0; i--) {
        for (int l = i + 1; l < n; l++) {
            const double f = LA_AT(LU, i, l);
            for (int j = 0; j < c; j++) LA_AT(B, i, j) -= f * LA_AT(B, l, j);
        }
        for (int j = 0; j < c; j++) LA_AT(B, i, j) = LA_AT(B, i, j) / LA_AT(LU, i, i);
    }
}

/* ---- matrix exponential ----------------------------------------------------------- */

/* w_out = |A| w_in, the power iteration scipy uses to bound ||A^(2m+1)|| (row-major:
 * the infinity norm; scipy's column-major view of a C array is the transpose). */
static void la_abs_spin(int n, la_view absA, const double *in, double *out)
{
    for (int i = 0; i < n; i++) out[i] = 0.0;
    for (int j = 0; j < n; j++)            /* each out[i] summed in ascending j */
        for (int i = 0; i < n; i++) out[i] += LA_AT(absA, i, j) * in[j];
}

static double la_vmax(int n, const double *w)
{
    double m = 0.0;
    for (int i = 0; i < n; i++) if (w[i] > m) m = w[i];
    return m;
}

static void la_spin_twice(int n, la_view absA, double *w0, double *w1, int times)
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
static void la_mul_block(int n, int nb, la_view X, la_view Y, la_view Z)
{
    if (nb >= n) {
        la_mul(n, n, n, X, Y, Z);
        return;
    }
    for (int i = 0; i < n; i++) {
        double *Zi = &LA_AT(Z, i, 0);
        for (int j = 0; j < n; j++) Zi[j] = 0.0;
        if (i < nb)
            for (int l = 0; l < nb; l++) {
                const double a = LA_AT(X, i, l), *Yl = &LA_AT(Y, l, 0);
                for (int j = 0; j < n; j++) Zi[j] += a * Yl[j];
            }
        for (int l = nb; l < n; l++) {
            const double a = LA_AT(X, i, l), *Yl = &LA_AT(Y, l, 0);
            for (int j = nb; j < n; j++) Zi[j] += a * Yl[j];
        }
    }
}

/* U, V of the Pade approximant of order m from the powers; R = (V - U)^-1 (V + U). */
static void la_pade(int n, int nb, int m, la_view A, la_view A2, la_view A4, la_view A6,
                    la_view A8, la_view R, la_work *w)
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
    size_t mark = w->used;
    la_view inner = la_take(w, n, n), U = la_take(w, n, n), V = la_take(w, n, n);
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            double e = (i == j) ? 1.0 : 0.0;
            double a2 = LA_AT(A2, i, j), a4 = LA_AT(A4, i, j), a6 = LA_AT(A6, i, j);
            switch (m) {
            case 3:
                LA_AT(inner, i, j) = a2 + b3[1] * e;
                LA_AT(V, i, j) = b3[2] * a2 + b3[0] * e;
                break;
            case 5:
                LA_AT(inner, i, j) = a4 + b5[3] * a2 + b5[1] * e;
                LA_AT(V, i, j) = b5[4] * a4 + b5[2] * a2 + b5[0] * e;
                break;
            case 7:
                LA_AT(inner, i, j) = a6 + b7[5] * a4 + b7[3] * a2 + b7[1] * e;
                LA_AT(V, i, j) = b7[6] * a6 + b7[4] * a4 + b7[2] * a2 + b7[0] * e;
                break;
            case 9: {
                double a8 = LA_AT(A8, i, j);
                LA_AT(inner, i, j) = a8 + b9[7] * a6 + b9[5] * a4 + b9[3] * a2 + b9[1] * e;
                LA_AT(V, i, j) = b9[8] * a8 + b9[6] * a6 + b9[4] * a4 + b9[2] * a2 + b9[0] * e;
                break;
            }
            default:
                /* inner = N, T = M (for A6 (..)), V = R part, later + A6 (P part) */
                LA_AT(inner, i, j) = b13[7] * a6 + b13[5] * a4 + b13[3] * a2 + b13[1] * e;
                LA_AT(V, i, j) = b13[6] * a6 + b13[4] * a4 + b13[2] * a2 + b13[0] * e;
                break;
            }
        }
    if (m == 13) {
        size_t mark13 = w->used;
        la_view Pq = la_take(w, n, n), Mw = la_take(w, n, n), prod = la_take(w, n, n);
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) {
                double a2 = LA_AT(A2, i, j), a4 = LA_AT(A4, i, j), a6 = LA_AT(A6, i, j);
                LA_AT(Pq, i, j) = b13[12] * a6 + b13[10] * a4 + b13[8] * a2;
                LA_AT(Mw, i, j) = a6 + b13[11] * a4 + b13[9] * a2;
            }
        la_mul_block(n, nb, A6, Pq, prod);
        for (int i = 0; i < n; i++) for (int j = 0; j < n; j++) LA_AT(V, i, j) += LA_AT(prod, i, j);
        la_mul_block(n, nb, A6, Mw, prod);
        for (int i = 0; i < n; i++) for (int j = 0; j < n; j++) LA_AT(inner, i, j) += LA_AT(prod, i, j);
        w->used = mark13;
    }
    la_mul_block(n, nb, A, inner, U);
    /* R = I + 2 (V - U)^-1 U; V - U in inner's place and the solution in U's (both free
     * by then: fewer matrices in the workspace). */
    int piv[LA_MAX];
    la_view M = inner;
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) LA_AT(M, i, j) = LA_AT(V, i, j) - LA_AT(U, i, j);
    la_lu(n, M, piv);
    la_lu_solve(n, M, piv, n, U);
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) LA_AT(R, i, j) = 2.0 * LA_AT(U, i, j) + (i == j ? 1.0 : 0.0);
    w->used = mark;
}

/* la_expm of a matrix zero below its leading nb x nb block (la_mul_block). */
static int la_expm_structured(int n, int nb, la_view A, la_view E, la_work *w)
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
            if (!isfinite(LA_AT(A, i, j))) return 1;
    for (int i = 0; i < n && diagonal; i++)
        for (int j = 0; j < n; j++)
            if (i != j && LA_AT(A, i, j) != 0.0) { diagonal = 0; break; }
    la_zero(n, n, E);
    if (diagonal) {
        for (int i = 0; i < n; i++) LA_AT(E, i, i) = exp(LA_AT(A, i, i));
        return 0;
    }
    size_t mark = w->used;
    la_view A1 = la_take(w, n, n), A2 = la_take(w, n, n), A4 = la_take(w, n, n);
    la_view A6 = la_take(w, n, n), A8 = la_take(w, n, n), absA = la_take(w, n, n);
    double w0[LA_MAX], w1[LA_MAX], ones[LA_MAX];
    int m = 0, s = 0;
    for (int i = 0; i < n; i++) {
        ones[i] = 1.0;
        for (int j = 0; j < n; j++) {
            LA_AT(A1, i, j) = LA_AT(A, i, j);
            LA_AT(absA, i, j) = fabs(LA_AT(A, i, j));
        }
    }
    la_abs_spin(n, absA, ones, w1);
    double normA = la_vmax(n, w1);
    la_mul_block(n, nb, A1, A1, A2);
    la_mul_block(n, nb, A2, A2, A4);
    la_mul_block(n, nb, A4, A2, A6);
    double d4 = pow(la_norm_inf(n, n, A4), 0.25);
    double d6 = pow(la_norm_inf(n, n, A6), 1.0 / 6.0);
    double eta0 = fmax(d4, d6);
    la_spin_twice(n, absA, w0, w1, 3);                             /* |A|^7 */
    if (eta0 < theta[0] && la_ell(la_vmax(n, w1), normA, coeff[0], 6.0) == 0) m = 3;
    if (!m) {
        la_spin_twice(n, absA, w0, w1, 2);                         /* |A|^11 */
        if (eta0 < theta[1] && la_ell(la_vmax(n, w1), normA, coeff[1], 10.0) == 0) m = 5;
    }
    double d8 = 0.0, eta2 = 0.0;
    if (!m) {
        la_mul_block(n, nb, A4, A4, A8);
        d8 = pow(la_norm_inf(n, n, A8), 0.125);
        eta2 = fmax(d6, d8);
        la_spin_twice(n, absA, w0, w1, 2);                         /* |A|^15 */
        if (eta2 < theta[2] && la_ell(la_vmax(n, w1), normA, coeff[2], 14.0) == 0) m = 7;
    }
    if (!m) {
        la_spin_twice(n, absA, w0, w1, 2);                         /* |A|^19 */
        if (eta2 < theta[3] && la_ell(la_vmax(n, w1), normA, coeff[3], 18.0) == 0) m = 9;
    }
    if (!m) {
        size_t mark10 = w->used;
        la_view A10 = la_take(w, n, n);
        la_mul_block(n, nb, A6, A4, A10);
        double d10 = pow(la_norm_inf(n, n, A10), 0.1);
        w->used = mark10;
        double eta4 = fmin(eta2, fmax(d8, d10));
        double squarings = ceil(log2(eta4 / theta[4]));
        if (!(squarings < LA_TOO_MANY)) { w->used = mark; return 1; }  /* a norm overflowed */
        s = squarings > 0.0 ? (int)squarings : 0;
        if (s != 0) {
            double f = pow(2.0, -s);
            for (int i = 0; i < n; i++)
                for (int j = 0; j < n; j++) LA_AT(absA, i, j) *= f;
            double g = pow(2.0, -19.0 * s);
            for (int i = 0; i < n; i++) w1[i] *= g;
            normA *= f;
        }
        la_spin_twice(n, absA, w0, w1, 4);                         /* |A|^27 */
        s += la_ell(la_vmax(n, w1), normA, coeff[4], 26.0);
        if (s >= LA_TOO_MANY) { w->used = mark; return 1; }
        m = 13;
        if (s != 0) {
            double s0 = pow(2.0, -s), s1 = pow(4.0, -s), s2 = pow(16.0, -s), s3 = pow(64.0, -s);
            for (int i = 0; i < n; i++)
                for (int j = 0; j < n; j++) {
                    LA_AT(A1, i, j) *= s0; LA_AT(A2, i, j) *= s1;
                    LA_AT(A4, i, j) *= s2; LA_AT(A6, i, j) *= s3;
                }
        }
    }
    la_pade(n, nb, m, A1, A2, A4, A6, A8, E, w);
    {
        la_view T = la_take(w, n, n);
        for (int k = 0; k < s; k++) {
            for (int i = 0; i < n; i++)
                for (int j = 0; j < n; j++) LA_AT(T, i, j) = LA_AT(E, i, j);
            la_mul_block(n, nb, T, T, E);
        }
    }
    w->used = mark;
    return w->failed;
}

LA_API int la_expm(int n, la_view A, la_view E, la_work *w)
{
    return la_expm_structured(n, n, A, E, w);
}

LA_API int la_expm_block(int n, int nb, la_view A, la_view E, la_work *w)
{
    for (int i = nb; i < n; i++)
        for (int j = 0; j < nb; j++)
            if (LA_AT(A, i, j) != 0.0) return la_expm(n, A, E, w);    /* not of that form */
    return la_expm_structured(n, nb < 0 ? 0 : nb, A, E, w);
}

/* ---- phi-function products --------------------------------------------------------- */

/* Powers of two d (d[i] = 2^e) that roughly equalize the 1-norms of row and column i of
 * D^-1 A D (Parlett and Reinsch's balancing with 1-norms, a few sweeps): exact to apply,
 * cheap (no square roots), and enough to bring the norm of a matrix whose entries span
 * many orders of magnitude (a Jacobian in mixed units) near its spectral radius. */
static void la_balance_1norm(int n, la_view A, double *d)
{
    for (int i = 0; i < n; i++) d[i] = 1.0;
    for (int sweep = 0; sweep < 8; sweep++) {
        int changed = 0;
        for (int i = 0; i < n; i++) {
            double c = 0.0, r = 0.0;            /* of D^-1 A D, without the diagonal */
            for (int k = 0; k < n; k++) {
                if (k == i) continue;
                c += fabs(LA_AT(A, k, i)) * d[i] / d[k];
                r += fabs(LA_AT(A, i, k)) * d[k] / d[i];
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

LA_API int la_phi_basis(int n, la_view A, la_view B, double *d, double *norm)
{
    if (n < 1 || n >= LA_MAX) return 1;
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++)
            if (!isfinite(LA_AT(A, i, j))) return 1;
    la_balance_1norm(n, A, d);
    *norm = 0.0;
    for (int j = 0; j < n; j++) {
        double col = 0.0;
        for (int i = 0; i < n; i++) {
            LA_AT(B, i, j) = LA_AT(A, i, j) / d[i] * d[j];
            col += fabs(LA_AT(B, i, j));
        }
        if (col > *norm) *norm = col;
    }
    return 0;
}

LA_API int la_phi_times_in(int n, la_view B, const double *d, double norm, const double *v,
                           int k, double *out, la_work *work)
{
    double w[LA_MAX], term[LA_MAX], next[LA_MAX], sum[LA_MAX];
    double fact = 1.0;
    if (n < 1 || n >= LA_MAX || k < 1 || k >= LA_MAX - n) return 1;
    for (int i = 0; i < n; i++)
        if (!isfinite(v[i])) return 1;
    size_t mark = work->used;
    int failed = 0;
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
                for (int m = 0; m < n; m++) acc += LA_AT(B, i, m) * term[m];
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
                return work->failed;
            }
        }
    }
    /* A larger norm (or a series that did not settle): the augmented matrix's exponential
     * (Al-Mohy and Higham 2011, Theorem 2.1), in the balanced basis. */
    {
        la_view M = la_take(work, n + k, n + k), E = la_take(work, n + k, n + k);
        for (int i = 0; i < n; i++) {
            for (int j = 0; j < n; j++) LA_AT(M, i, j) = LA_AT(B, i, j);
            LA_AT(M, i, n) = v[i] / d[i];
        }
        for (int i = 0; i < k - 1; i++) LA_AT(M, n + i, n + i + 1) = 1.0;
        failed = la_expm_block(n + k, n, M, E, work);
        if (!failed)
            for (int i = 0; i < n; i++) out[i] = d[i] * LA_AT(E, i, n + k - 1);
    }
    work->used = mark;
    return failed || work->failed;
}

LA_API int la_phi_times(int n, la_view A, const double *v, int k, double *out, la_work *work)
{
    double d[LA_MAX], norm;
    if (n < 1 || n >= LA_MAX || k < 1 || k >= LA_MAX - n) return 1;
    for (int i = 0; i < n; i++)
        if (!isfinite(v[i])) return 1;
    size_t mark = work->used;
    la_view B = la_take(work, n, n);
    int failed = la_phi_basis(n, A, B, d, &norm) ||
                 la_phi_times_in(n, B, d, norm, v, k, out, work);
    work->used = mark;
    return failed || work->failed;
}

/* ---- balancing --------------------------------------------------------------------- */

LA_API void la_balance(int n, la_view A0, double *scale, la_work *w)
{
    /* LAPACK 3.12 dgebal, job = 'S', ilo = 1, ihi = n. */
    const double sclfac = 2.0, factor = 0.95;
    const double sfmin1 = DBL_MIN / (DBL_EPSILON), sfmax1 = 1.0 / sfmin1;
    const double sfmin2 = sfmin1 * sclfac, sfmax2 = 1.0 / sfmin2;
    for (int i = 0; i < n; i++) scale[i] = 1.0;
    size_t mark = w->used;
    la_view A = la_take(w, n, n);
    if (w->failed) return;
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) LA_AT(A, i, j) = LA_AT(A0, i, j);
    int noconv = 1, sweeps = 0;
    while (noconv && sweeps++ < 1000) {
        noconv = 0;
        for (int i = 0; i < n; i++) {
            double c = 0.0, r = 0.0, ca = 0.0, ra = 0.0;
            for (int k = 0; k < n; k++) {
                c = hypot(c, LA_AT(A, k, i));
                r = hypot(r, LA_AT(A, i, k));
                if (fabs(LA_AT(A, k, i)) > ca) ca = fabs(LA_AT(A, k, i));
                if (fabs(LA_AT(A, i, k)) > ra) ra = fabs(LA_AT(A, i, k));
            }
            if (c == 0.0 || r == 0.0) continue;
            if (isnan(c + ca + r + ra)) { w->used = mark; return; }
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
            for (int k = 0; k < n; k++) LA_AT(A, i, k) *= g;
            for (int k = 0; k < n; k++) LA_AT(A, k, i) *= f;
        }
    }
    w->used = mark;
}

/* ---- the balanced exponential and the ZOH discretization -------------------------- */

LA_API int la_expm_balanced(int n, la_view M, la_view E, la_work *w)
{
    /* As table_model/discretization.py expm_balanced, operation for operation:
     * M_s = M / s_i * s_j, E = s_i * expm(M_s) / s_j (exact: powers of two). */
    double s[LA_MAX];
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++)
            if (!isfinite(LA_AT(M, i, j))) return 1;
    la_balance(n, M, s, w);
    size_t mark = w->used;
    la_view Ms = la_take(w, n, n), Es = la_take(w, n, n);
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) LA_AT(Ms, i, j) = LA_AT(M, i, j) / s[i] * s[j];
    int failed = la_expm(n, Ms, Es, w);
    if (!failed) {
        la_zero(n, n, E);
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) LA_AT(E, i, j) = s[i] * LA_AT(Es, i, j) / s[j];
    }
    w->used = mark;
    return failed || w->failed;
}

LA_API int la_zoh(int n, int m, la_view A, la_view B, double dt, la_view Ad, la_view Bd,
                  la_work *w)
{
    int failed = 0;
    if (n < 1 || m < 0 || n + m > LA_MAX) return 1;
    size_t mark = w->used;
    la_view M = la_take(w, n + m, n + m), E = la_take(w, n + m, n + m);
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < n; j++) LA_AT(M, i, j) = LA_AT(A, i, j) * dt;
        for (int j = 0; j < m; j++) LA_AT(M, i, n + j) = LA_AT(B, i, j) * dt;
    }
    if (la_expm_balanced(n + m, M, E, w)) { w->used = mark; return 1; }
    la_zero(n, n, Ad);
    la_zero(n, m, Bd);
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < n; j++) {
            LA_AT(Ad, i, j) = LA_AT(E, i, j);
            if (!isfinite(LA_AT(E, i, j))) failed = 1;
        }
        for (int j = 0; j < m; j++) {
            LA_AT(Bd, i, j) = LA_AT(E, i, n + j);
            if (!isfinite(LA_AT(E, i, n + j))) failed = 1;
        }
    }
    w->used = mark;
    return failed || w->failed;
}
