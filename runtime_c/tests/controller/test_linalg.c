/* The linear algebra kernels against results known in closed form. */
#include <string.h>

#include "check.h"
#include "linalg.h"

/* column-major from row-major literal, for readability */
static void from_rows(int m, int n, const double *rows, double *a)
{
    for (int i = 0; i < m; ++i)
        for (int j = 0; j < n; ++j) a[i + m * j] = rows[n * i + j];
}

static void test_products(void)
{
    const double ar[6] = {1, 2, 3, 4, 5, 6};             /* 2 x 3 */
    const double br[6] = {7, 8, 9, 10, 11, 12};          /* 3 x 2 */
    double a[6], b[6], c[4], bt[6];
    from_rows(2, 3, ar, a);
    from_rows(3, 2, br, b);
    sl_gemm(2, 2, 3, a, b, c);                         /* [[58, 64], [139, 154]] */
    CHECK(c[0] == 58 && c[2] == 64 && c[1] == 139 && c[3] == 154);
    sl_transpose(3, 2, b, bt);                          /* B^T (2 x 3) */
    CHECK(bt[0] == 7 && bt[1] == 8 && bt[2] == 9 && bt[5] == 12);
    sl_gemm_nt(2, 2, 3, a, bt, c);                      /* A (B^T)^T = A B */
    CHECK(c[0] == 58 && c[2] == 64 && c[1] == 139 && c[3] == 154);
    double aat[4];
    sl_gemm_nt_sym(2, 3, a, a, aat);                    /* A A^T = [[14, 32], [32, 77]] */
    CHECK(aat[0] == 14 && aat[1] == 32 && aat[2] == 32 && aat[3] == 77);
    const double x[3] = {1, 0, -1};
    double y[2];
    sl_gemv(2, 3, a, x, y);                             /* [-2, -2] */
    CHECK(y[0] == -2 && y[1] == -2);
    double s[4] = {1, 2, 4, 3};                         /* [[1, 4], [2, 3]] */
    sl_symmetrize(2, s);
    CHECK(s[1] == 3 && s[2] == 3 && s[0] == 1 && s[3] == 3);
    /* zero skipping must not change a product with zeros in B */
    const double zr[6] = {0, 1, 0, 0, 0, 2};
    double z[6];
    from_rows(3, 2, zr, z);
    sl_gemm(2, 2, 3, a, z, c);                          /* [[0, 1+6], [0, 4+12]] */
    CHECK(c[0] == 0 && c[2] == 7 && c[1] == 0 && c[3] == 16);
}

static void test_cholesky(void)
{
    /* the classic example: L = [[2, 0, 0], [6, 1, 0], [-8, 5, 3]] */
    const double ar[9] = {4, 12, -16, 12, 37, -43, -16, -43, 98};
    double a[9];
    from_rows(3, 3, ar, a);
    CHECK(sl_cholesky(3, a) == 0);
    const double lr[9] = {2, 0, 0, 6, 1, 0, -8, 5, 3};
    double l[9];
    from_rows(3, 3, lr, l);
    for (int i = 0; i < 9; ++i) CHECK(a[i] == l[i]);
    /* A x = b with x = (1, -2, 3): b = A x */
    double b[3] = {4 - 24 - 48, 12 - 74 - 129, -16 + 86 + 294};
    sl_cholesky_solve(3, a, 1, b);
    CHECK_NEAR(b[0], 1, 1e-12);
    CHECK_NEAR(b[1], -2, 1e-12);
    CHECK_NEAR(b[2], 3, 1e-12);
    /* two right-hand sides at once: the identity gives A^-1, A A^-1 = I */
    double inv[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1}, prod[9], a0[9];
    sl_cholesky_solve(3, a, 3, inv);
    from_rows(3, 3, ar, a0);
    sl_gemm(3, 3, 3, a0, inv, prod);
    for (int j = 0; j < 3; ++j)
        for (int i = 0; i < 3; ++i) CHECK_NEAR(prod[i + 3 * j], i == j, 1e-12);
    /* from the right: X A = B with X = [[1, 0, 2], [-1, 3, 1]] */
    const double br[6] = {-28, -74, 180, 16, 56, -15};
    double xb[6];
    from_rows(2, 3, br, xb);
    sl_cholesky_solve_right(3, a, 2, xb);
    const double xr[6] = {1, 0, 2, -1, 3, 1};
    double xe[6];
    from_rows(2, 3, xr, xe);
    for (int i = 0; i < 6; ++i) CHECK_NEAR(xb[i], xe[i], 1e-12);
    double indefinite[4] = {1, 2, 2, 1};                /* eigenvalues 3 and -1 */
    CHECK(sl_cholesky(2, indefinite) == -1);
    double singular[4] = {1, 1, 1, 1};
    CHECK(sl_cholesky(2, singular) == -1);
    double with_nan[4] = {1, 0, 0, NAN};
    CHECK(sl_cholesky(2, with_nan) == -1);
}

static void test_lu(void)
{
    const double ar[4] = {1, 2, 3, 4};                  /* needs a row swap */
    double a[4], lu[4];
    int piv[2];
    from_rows(2, 2, ar, a);
    memcpy(lu, a, sizeof a);
    CHECK(sl_lu(2, lu, piv) == 0);
    CHECK(piv[0] == 1);
    double b[2] = {5, 11};                               /* x = (1, 2) */
    sl_lu_solve(2, lu, piv, b);
    CHECK_NEAR(b[0], 1, 1e-14);
    CHECK_NEAR(b[1], 2, 1e-14);
    /* A^-1 = [[-2, 1], [1.5, -0.5]]; ||A||_1 = 6, ||A^-1||_1 = 3.5 */
    double inv[4];
    sl_lu_inverse(2, lu, piv, inv);
    CHECK_NEAR(inv[0], -2.0, 1e-15);
    CHECK_NEAR(inv[2], 1.0, 1e-15);
    CHECK_NEAR(inv[1], 1.5, 1e-15);
    CHECK_NEAR(inv[3], -0.5, 1e-15);
    CHECK(sl_norm1(2, 2, a) == 6.0);
    CHECK_NEAR(sl_norm1(2, 2, inv), 3.5, 1e-15);
    double sing[4] = {1, 2, 2, 4};
    CHECK(sl_lu(2, sing, piv) == -1);

    /* Hilbert matrix of order 6: its inverse has integer entries, ||H||_1 = 49/20,
     * ||H^-1||_1 = 11865420, kappa_1 = 29070279 */
    double h[36], hlu[36], hinv[36];
    int hp[6];
    for (int j = 0; j < 6; ++j)
        for (int i = 0; i < 6; ++i) h[i + 6 * j] = 1.0 / (i + j + 1);
    memcpy(hlu, h, sizeof h);
    CHECK(sl_lu(6, hlu, hp) == 0);
    sl_lu_inverse(6, hlu, hp, hinv);
    CHECK_NEAR(hinv[0] / 36.0, 1.0, 1e-7);
    CHECK_NEAR(hinv[35] / 698544.0, 1.0, 1e-7);
    CHECK_NEAR(hinv[2 + 6 * 3] / -1411200.0, 1.0, 1e-7);
    CHECK_NEAR(sl_norm1(6, 6, h), 2.45, 1e-15);
    const double kappa = sl_norm1(6, 6, h) * sl_norm1(6, 6, hinv);
    CHECK_NEAR(kappa / 29070279.0, 1.0, 1e-7);
    /* solve H x = H 1 */
    double hx[6];
    for (int i = 0; i < 6; ++i) {
        hx[i] = 0;
        for (int j = 0; j < 6; ++j) hx[i] += h[i + 6 * j];
    }
    sl_lu_solve(6, hlu, hp, hx);
    for (int i = 0; i < 6; ++i) CHECK_NEAR(hx[i], 1.0, 1e-8);
}

static void test_finite(void)
{
    const double ok[3] = {0, -1e300, 5};
    const double bad[3] = {0, INFINITY, 5};
    const double nan_[2] = {NAN, 0};
    CHECK(sl_all_finite(3, ok) == 1);
    CHECK(sl_all_finite(3, bad) == 0);
    CHECK(sl_all_finite(2, nan_) == 0);
}

/* P = L L^T + I (N x N), L a fixed pattern; the strict upper triangle of
 * `lower` is NaN: the lower-storage kernels must neither read nor write it. */
enum { N = 5 };
static void test_matrix(double *p, double *lower)
{
    for (int j = 0; j < N; ++j)
        for (int i = 0; i < N; ++i) {
            double s = i == j ? 1.0 : 0.0;
            for (int q = 0; q <= (i < j ? i : j); ++q) s += (1.0 + i + q) * (1.0 + j + q) * 0.1;
            p[i + N * j] = s;
            lower[i + N * j] = i >= j ? s : NAN;
        }
}

/* The covariance update P - g g^T, g = P h^T / sqrt(s), columns 0..1 whole
 * and the others' lower part, against the Joseph form (I - k h) P (I - k h)^T
 * + r k k^T of the optimal gain k = P h^T / s written out densely (the two
 * agree in real arithmetic; the short form (I - k h) P would too, but not
 * exactly symmetric). */
static void test_sym_downdate_is_joseph(void)
{
    enum { NF = 2 };
    double p[N * N], lower[N * N], dense[N * N], a[N * N], ap[N * N], ph[N], g[N], k[N];
    const double h[N] = {1.0, 0.4, -0.6, 0.2, 1.5}, r = 0.25;
    test_matrix(p, lower);
    for (int j = 0; j < NF; ++j)
        for (int i = 0; i < j; ++i) lower[i + N * j] = p[i + N * j];
    sl_gemv(N, N, p, h, ph);
    double s = r;
    for (int i = 0; i < N; ++i) s += h[i] * ph[i];
    for (int i = 0; i < N; ++i) {
        k[i] = ph[i] / s;
        g[i] = ph[i] / sqrt(s);
    }
    for (int j = 0; j < N; ++j)
        for (int i = 0; i < N; ++i) a[i + N * j] = (i == j) - k[i] * h[j];
    sl_gemm(N, N, N, a, p, ap);                   /* (I - k h) P */
    sl_gemm_nt(N, N, N, ap, a, dense);            /* ... (I - k h)^T */
    for (int j = 0; j < N; ++j)
        for (int i = 0; i < N; ++i) dense[i + N * j] += r * k[i] * k[j];
    sl_sym_downdate(N, NF, lower, N, g);
    for (int j = 0; j < N; ++j)
        for (int i = 0; i < N; ++i) {
            if (i >= j || j < NF)
                CHECK_NEAR(lower[i + N * j], dense[i + N * j], 1e-12 * (1.0 + fabs(dense[i + N * j])));
            else CHECK(isnan(lower[i + N * j]));     /* the upper part of the others: untouched */
        }
    for (int j = 0; j < NF; ++j)                  /* the whole columns: exactly symmetric */
        for (int i = 0; i < NF; ++i) CHECK(lower[i + N * j] == lower[j + N * i]);
    double full[N * N];
    sl_sym_to_full(N, NF, lower, N, full, N);
    for (int j = 0; j < N; ++j)
        for (int i = 0; i < N; ++i) {
            CHECK(full[i + N * j] == full[j + N * i]);
            CHECK(full[i + N * j] == lower[(i > j ? i : j) + N * (i > j ? j : i)]);
        }
}

/* Positive definiteness from the lower triangle: closed-form cases, and a
 * non-finite entry anywhere in the triangle (never in the upper) refused. */
static void test_lower_is_pd(void)
{
    double p[N * N], lower[N * N], w[N * N];
    test_matrix(p, lower);
    CHECK(sl_lower_is_pd(N, lower, N, w) == 1);
    CHECK(sl_lower_all_finite(N, lower, N) == 1);
    const double indefinite[4] = {1.0, 2.0, NAN, 1.0};   /* [[1, 2], [2, 1]]: eigenvalues 3, -1 */
    CHECK(sl_lower_is_pd(2, indefinite, 2, w) == 0);
    const double semidefinite[4] = {1.0, 1.0, NAN, 1.0};  /* [[1, 1], [1, 1]]: singular */
    CHECK(sl_lower_is_pd(2, semidefinite, 2, w) == 0);
    const double values[3] = {NAN, INFINITY, -INFINITY};
    for (int v = 0; v < 3; ++v)
        for (int j = 0; j < N; ++j)
            for (int i = j; i < N; ++i) {
                const double keep = lower[i + N * j];
                lower[i + N * j] = values[v];
                CHECK(sl_lower_is_pd(N, lower, N, w) == 0);
                CHECK(sl_lower_all_finite(N, lower, N) == 0);
                lower[i + N * j] = keep;
            }
    CHECK(sl_lower_is_pd(N, lower, N, w) == 1);
}

/* The update's deferred downdates (sl_sym_downdate_whole per vector, then
 * sl_sym_downdate_rest of all of them) give the bits of one sl_sym_downdate
 * per vector in turn, for the controller's sizes (27 and 12 states, six whole
 * columns), odd sizes and any number of vectors; the upper part of the
 * columns after the whole ones is never touched. */
static void test_sym_downdate_deferred(void)
{
    enum { NMAX = SL_MAX_N, NF = 6, MMAX = 9 };
    static const int sizes[] = {27, 12, 13, 8, 7};
    unsigned long long seed = 12345u;
    for (size_t t = 0; t < sizeof sizes / sizeof sizes[0]; ++t) {
        const int n = sizes[t];
        for (int m = 0; m <= MMAX; ++m) {
            double seq[NMAX * NMAX], def[NMAX * NMAX], gs[MMAX * NMAX];
            for (int j = 0; j < n; ++j)
                for (int i = 0; i < n; ++i) {
                    seed = seed * 6364136223846793005ull + 1442695040888963407ull;
                    const double v = (double)(seed >> 11) / 9007199254740992.0 - 0.5;
                    seq[i + n * j] = (i >= j || j < NF) ? v + (i == j ? n : 0.0) : NAN;
                }
            for (int q = 0; q < m * n; ++q) {
                seed = seed * 6364136223846793005ull + 1442695040888963407ull;
                gs[q] = (double)(seed >> 11) / 9007199254740992.0 - 0.5;
            }
            memcpy(def, seq, sizeof(double) * (size_t)(n * n));
            for (int q = 0; q < m; ++q) {
                sl_sym_downdate(n, NF, seq, n, gs + n * q);
                sl_sym_downdate_whole(n, NF, def, n, gs + n * q);
            }
            sl_sym_downdate_rest(n, NF, def, n, gs, n, m);
            for (int j = 0; j < n; ++j)
                for (int i = 0; i < n; ++i) {
                    if (i >= j || j < NF) CHECK(def[i + n * j] == seq[i + n * j]);
                    else CHECK(isnan(def[i + n * j]));
                }
        }
    }
}

int main(void)
{
    test_sym_downdate_is_joseph();
    test_sym_downdate_deferred();
    test_lower_is_pd();
    test_products();
    test_cholesky();
    test_lu();
    test_finite();
    return check_report("test_linalg");
}
