/* Spectral radius by the eigenvalues themselves (see eagle_check.h), written after Golub & Van Loan,
 * "Matrix Computations", algorithms 7.4.2 (Hessenberg reduction) and 7.5.1-7.5.2 (Francis QR
 * step, deflation), with Parlett-Reinsch balancing by powers of two (exact in binary floating
 * point). Eigenvalues only: each QR step is applied to the active diagonal block, which alone
 * determines the eigenvalues still to be found. */
#include "eagle_check.h"

#include <float.h>
#include <math.h>
#include <string.h>

#define N EAGLE_CHECK_NMAX

int eagle_finite_bits64(uint64_t bits) { return ((bits >> 52) & 0x7ffu) != 0x7ffu; }

int eagle_finite_bits32(uint32_t bits) { return ((bits >> 23) & 0xffu) != 0xffu; }

int eagle_finite_double(double x) {
    uint64_t b;
    memcpy(&b, &x, sizeof b);
    return eagle_finite_bits64(b);
}

int eagle_finite_float(float x) {
    uint32_t b;
    memcpy(&b, &x, sizeof b);
    return eagle_finite_bits32(b);
}

/* Parlett-Reinsch: scale row i by 1/f and column i by f (f a power of 2) until each row and
 * column have similar norms; the eigenvalues do not change and rounding errors shrink. Bounded:
 * at most 32 sweeps of at most 64 doublings per index. */
static void balance(double a[N][N], int n) {
    int sweep, i, j, k;
    for (sweep = 0; sweep < 32; sweep++) {
        int done = 1;
        for (i = 0; i < n; i++) {
            double c = 0.0, r = 0.0, f = 1.0, s, g;
            for (j = 0; j < n; j++) {
                if (j == i) continue;
                c += fabs(a[j][i]);
                r += fabs(a[i][j]);
            }
            if (c == 0.0 || r == 0.0) continue;
            s = c + r;
            g = r / 2.0;
            for (k = 0; k < 64 && c < g; k++) {
                f *= 2.0;
                c *= 4.0;
            }
            g = r * 2.0;
            for (k = 0; k < 64 && c > g; k++) {
                f /= 2.0;
                c /= 4.0;
            }
            if ((c + r) / f < 0.95 * s) {
                done = 0;
                for (j = 0; j < n; j++) a[i][j] /= f;
                for (j = 0; j < n; j++) a[j][i] *= f;
            }
        }
        if (done) break;
    }
}

/* A Householder vector v (length len <= 3) with (I - beta v v') x = (-+||x||, 0, ...); returns
 * beta, 0 when x = 0 (the identity). x is scaled first, so no square overflows. */
static double house(const double *x, int len, double *v) {
    double scale = 0.0, norm2 = 0.0, alpha, vv = 0.0;
    int i;
    for (i = 0; i < len; i++)
        if (fabs(x[i]) > scale) scale = fabs(x[i]);
    if (scale == 0.0) return 0.0;
    for (i = 0; i < len; i++) {
        v[i] = x[i] / scale;
        norm2 += v[i] * v[i];
    }
    alpha = sqrt(norm2);
    v[0] += v[0] >= 0.0 ? alpha : -alpha;
    for (i = 0; i < len; i++) vv += v[i] * v[i];
    return vv > 0.0 ? 2.0 / vv : 0.0;
}

/* Rows r0..r0+len-1, columns c0..c1 of a := (I - beta v v') a. */
static void reflect_rows(double a[N][N], int r0, int len, int c0, int c1, const double *v, double beta) {
    int i, j;
    for (j = c0; j <= c1; j++) {
        double s = 0.0;
        for (i = 0; i < len; i++) s += v[i] * a[r0 + i][j];
        s *= beta;
        for (i = 0; i < len; i++) a[r0 + i][j] -= s * v[i];
    }
}

/* Columns c0..c0+len-1, rows r0..r1 of a := a (I - beta v v'). */
static void reflect_cols(double a[N][N], int c0, int len, int r0, int r1, const double *v, double beta) {
    int i, j;
    for (i = r0; i <= r1; i++) {
        double s = 0.0;
        for (j = 0; j < len; j++) s += a[i][c0 + j] * v[j];
        s *= beta;
        for (j = 0; j < len; j++) a[i][c0 + j] -= s * v[j];
    }
}

/* Upper Hessenberg form by Householder similarity transformations (column by column). */
static void hessenberg(double a[N][N], int n) {
    int k, i;
    double x[N], v[N];
    for (k = 0; k + 2 < n; k++) {
        int len = n - (k + 1);
        double scale = 0.0, norm2 = 0.0, alpha, vv = 0.0, beta;
        for (i = 0; i < len; i++) {
            x[i] = a[k + 1 + i][k];
            if (fabs(x[i]) > scale) scale = fabs(x[i]);
        }
        if (scale == 0.0) continue;
        for (i = 0; i < len; i++) {
            v[i] = x[i] / scale;
            norm2 += v[i] * v[i];
        }
        alpha = sqrt(norm2);
        v[0] += v[0] >= 0.0 ? alpha : -alpha;
        for (i = 0; i < len; i++) vv += v[i] * v[i];
        if (vv == 0.0) continue;
        beta = 2.0 / vv;
        reflect_rows(a, k + 1, len, 0, n - 1, v, beta);
        reflect_cols(a, k + 1, len, 0, n - 1, v, beta);
        for (i = k + 2; i < n; i++) a[i][k] = 0.0;
    }
}

/* The larger modulus of the two eigenvalues of [[p, q], [r, s]]. */
static double radius2(double p, double q, double r, double s) {
    double m = 0.5 * (p + s), h = 0.5 * (p - s), disc = h * h + q * r;
    if (disc >= 0.0) return fabs(m) + sqrt(disc); /* real pair m +- sqrt(disc) */
    return sqrt(m * m - disc);                    /* complex pair m +- i sqrt(-disc) */
}

/* One Francis double-shift step on the unreduced block lo..hi (hi - lo >= 2) with the shifts'
 * sum tr and product det (GVL algorithm 7.5.1, restricted to the block). */
static void francis(double a[N][N], int lo, int hi, double tr, double det) {
    double x, y, z, w[3], v[3], beta;
    int k;
    x = a[lo][lo] * a[lo][lo] + a[lo][lo + 1] * a[lo + 1][lo] - tr * a[lo][lo] + det;
    y = a[lo + 1][lo] * (a[lo][lo] + a[lo + 1][lo + 1] - tr);
    z = a[lo + 1][lo] * a[lo + 2][lo + 1];
    for (k = lo - 1; k <= hi - 3; k++) {
        int c0 = k > lo ? k : lo;
        int r1 = k + 4 < hi ? k + 4 : hi;
        w[0] = x;
        w[1] = y;
        w[2] = z;
        beta = house(w, 3, v);
        if (beta != 0.0) {
            reflect_rows(a, k + 1, 3, c0, hi, v, beta);
            reflect_cols(a, k + 1, 3, lo, r1, v, beta);
        }
        if (k >= lo) a[k + 2][k] = a[k + 3][k] = 0.0; /* the bulge, chased down */
        x = a[k + 2][k + 1];
        y = a[k + 3][k + 1];
        if (k < hi - 3) z = a[k + 4][k + 1];
    }
    w[0] = x;
    w[1] = y;
    beta = house(w, 2, v);
    if (beta != 0.0) {
        reflect_rows(a, hi - 1, 2, hi - 2, hi, v, beta);
        reflect_cols(a, hi - 1, 2, lo, hi, v, beta);
    }
    a[hi][hi - 2] = 0.0;
}

static int qr_radius(double a[N][N], int n, double *rho) {
    double norm = 0.0, best = 0.0;
    int hi = n - 1, its = 0, total = 0, i, j;
    for (i = 0; i < n; i++)
        for (j = i > 0 ? i - 1 : 0; j < n; j++) norm += fabs(a[i][j]);
    while (hi >= 0) {
        int l = hi;
        while (l > 0) { /* the start of the unreduced block that ends at hi */
            double s = fabs(a[l - 1][l - 1]) + fabs(a[l][l]);
            if (s == 0.0) s = norm;
            if (fabs(a[l][l - 1]) <= DBL_EPSILON * s) {
                a[l][l - 1] = 0.0;
                break;
            }
            l--;
        }
        if (l == hi) { /* a 1 x 1 block: one real eigenvalue */
            if (fabs(a[hi][hi]) > best) best = fabs(a[hi][hi]);
            hi -= 1;
            its = 0;
        } else if (l == hi - 1) { /* a 2 x 2 block: a real or a complex pair */
            double r = radius2(a[hi - 1][hi - 1], a[hi - 1][hi], a[hi][hi - 1], a[hi][hi]);
            if (r > best) best = r;
            hi -= 2;
            its = 0;
        } else {
            double tr, det;
            if (its >= 30 || total >= 30 * N) return -2;
            its++;
            total++;
            if (its == 10 || its == 20) { /* exceptional shifts, as EISPACK's hqr takes them */
                double s = fabs(a[hi][hi - 1]) + fabs(a[hi - 1][hi - 2]);
                tr = 1.5 * s;
                det = s * s;
            } else {
                tr = a[hi - 1][hi - 1] + a[hi][hi];
                det = a[hi - 1][hi - 1] * a[hi][hi] - a[hi - 1][hi] * a[hi][hi - 1];
            }
            francis(a, l, hi, tr, det);
        }
    }
    *rho = best;
    return 0;
}

int eagle_spectral_radius(const double *m, int n, double *rho) {
    double a[N][N];
    int i, j;
    if (n < 1 || n > N) return -1;
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) {
            if (!eagle_finite_double(m[i * n + j])) return -1;
            a[i][j] = m[i * n + j];
        }
    balance(a, n);
    hessenberg(a, n);
    return qr_radius(a, n, rho);
}

double eagle_rel_frobenius(const double *x, const double *ref, size_t n) {
    double d = 0.0, r = 0.0;
    size_t i;
    for (i = 0; i < n; i++) {
        if (!(fabs(x[i]) <= 1e12) || !(fabs(ref[i]) <= 1e12)) return 1e300;
        d += (x[i] - ref[i]) * (x[i] - ref[i]);
        r += ref[i] * ref[i];
    }
    return sqrt(d) / (r > 0.0 ? sqrt(r) : 1.0);
}
