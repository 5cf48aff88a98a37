/* Small dense linear algebra for the controller: column-major m x n arrays
 * (element (i, j) at a[i + m*j]), sizes at most SL_MAX_N, no allocation.
 * Internal to the library; tests/test_linalg.c checks it on its own.
 *
 * The kernels are generic in their sizes and forced inline, so that each call
 * with constant sizes (all of the controller's) compiles to loops of known
 * length, vectorized, with the accumulators in registers. Loops run down
 * columns (the contiguous direction). No multiply-add contraction is assumed,
 * so host and target builds round alike (-ffp-contract=off), and no sum is
 * reordered. Divisions that would sit on a dependency chain are replaced by
 * one reciprocal each. */
#ifndef STEWART_LINALG_H
#define STEWART_LINALG_H

#include <math.h>
#include <string.h>

#if defined(__GNUC__) || defined(__clang__)
#define SL_INLINE static inline __attribute__((always_inline))
#else
#define SL_INLINE static inline
#endif

#define SL_MAX_N 27   /* largest dimension of any kernel call */

/* Unrolls the loop that follows completely (its trip count a constant of at
 * most SL_MAX_N): the triangle kernels' inner loops then have constant
 * lengths too, and compile to straight vector code. */
#if defined(__clang__)
#define SL_UNROLL _Pragma("unroll")
#elif defined(__GNUC__)
#define SL_UNROLL _Pragma("GCC unroll 28")
#else
#define SL_UNROLL
#endif

/* Where doubles have no vector unit (32-bit ARM: VFPv3, 32 registers), the
 * loops over pairs of rows (SL_UNROLL_SCALAR) are unrolled too, so that
 * their operands stay in registers; elsewhere (x86-64: SSE2, 16 registers of
 * two doubles) each pair is one register and the compiler unrolls as it
 * sees fit. The sums are the same either way. */
#if defined(__arm__) && !defined(__clang__) && defined(__GNUC__)
#define SL_UNROLL_SCALAR _Pragma("GCC unroll 28")
#else
#define SL_UNROLL_SCALAR
#endif

/* Two doubles at a time, the unit of the kernels that dominate a step
 * (rows in pairs down a column): GCC's and clang's generic vectors where
 * doubles have vector registers (SSE2 on x86-64, NEON on AArch64), else a
 * struct of two doubles that the compiler keeps in two scalar registers
 * (32-bit ARM's VFP: generic vectors go through memory there, 1.8 times
 * the step's instructions). Each lane is the scalar operation, rounded
 * alike, so a kernel written with pairs sums in the order of its scalar loop
 * and host and target builds agree bit for bit. (GCC's own vectorizer left
 * the update's rank-one loops scalar: about 5 instructions per entry.) */
#if (defined(__GNUC__) || defined(__clang__)) && (defined(__SSE2__) || defined(__aarch64__))
#define SL_PAIRS_ARE_VECTORS 1
#else
#define SL_PAIRS_ARE_VECTORS 0
#endif
#if SL_PAIRS_ARE_VECTORS
typedef double sl_v2 __attribute__((vector_size(16)));
SL_INLINE sl_v2 sl_splat2(double a) { const sl_v2 v = {a, a}; return v; }
SL_INLINE sl_v2 sl_add2(sl_v2 a, sl_v2 b) { return a + b; }
SL_INLINE sl_v2 sl_sub2(sl_v2 a, sl_v2 b) { return a - b; }
SL_INLINE sl_v2 sl_madd2(sl_v2 acc, sl_v2 a, sl_v2 b) { return acc + a * b; }
SL_INLINE sl_v2 sl_msub2(sl_v2 acc, sl_v2 a, sl_v2 b) { return acc - a * b; }
SL_INLINE sl_v2 sl_scale2(sl_v2 a, double s) { return a * s; }
/* unaligned loads and stores (memcpy: no alignment or aliasing assumed) */
SL_INLINE sl_v2 sl_load2(const double *p) { sl_v2 v; memcpy(&v, p, sizeof v); return v; }
SL_INLINE void sl_store2(double *p, sl_v2 v) { memcpy(p, &v, sizeof v); }
#else
typedef struct { double v[2]; } sl_v2;
SL_INLINE sl_v2 sl_splat2(double a) { sl_v2 r = {{a, a}}; return r; }
SL_INLINE sl_v2 sl_add2(sl_v2 a, sl_v2 b) { sl_v2 r = {{a.v[0] + b.v[0], a.v[1] + b.v[1]}}; return r; }
SL_INLINE sl_v2 sl_sub2(sl_v2 a, sl_v2 b) { sl_v2 r = {{a.v[0] - b.v[0], a.v[1] - b.v[1]}}; return r; }
SL_INLINE sl_v2 sl_madd2(sl_v2 acc, sl_v2 a, sl_v2 b)
{
    sl_v2 r = {{acc.v[0] + a.v[0] * b.v[0], acc.v[1] + a.v[1] * b.v[1]}};
    return r;
}
SL_INLINE sl_v2 sl_msub2(sl_v2 acc, sl_v2 a, sl_v2 b)
{
    sl_v2 r = {{acc.v[0] - a.v[0] * b.v[0], acc.v[1] - a.v[1] * b.v[1]}};
    return r;
}
SL_INLINE sl_v2 sl_scale2(sl_v2 a, double s) { sl_v2 r = {{a.v[0] * s, a.v[1] * s}}; return r; }
SL_INLINE sl_v2 sl_load2(const double *p) { sl_v2 v = {{p[0], p[1]}}; return v; }
SL_INLINE void sl_store2(double *p, sl_v2 v) { p[0] = v.v[0]; p[1] = v.v[1]; }
#endif

/* C (m x n) = A (m x k) B (k x n). */
SL_INLINE void sl_gemm(int m, int n, int k, const double *restrict a, const double *restrict b,
                       double *restrict c)
{
    for (int j = 0; j < n; ++j) {
        double acc[SL_MAX_N] = {0};
        for (int p = 0; p < k; ++p) {
            const double bpj = b[p + k * j];
            const double *ap = a + m * p;
            for (int i = 0; i < m; ++i) acc[i] += ap[i] * bpj;
        }
        for (int i = 0; i < m; ++i) c[i + m * j] = acc[i];
    }
}

/* C (m x n) = A (m x k) B^T, B (n x k). */
SL_INLINE void sl_gemm_nt(int m, int n, int k, const double *restrict a, const double *restrict b,
                          double *restrict c)
{
    for (int j = 0; j < n; ++j) {
        double acc[SL_MAX_N] = {0};
        for (int p = 0; p < k; ++p) {
            const double bjp = b[j + n * p];
            const double *ap = a + m * p;
            for (int i = 0; i < m; ++i) acc[i] += ap[i] * bjp;
        }
        for (int i = 0; i < m; ++i) c[i + m * j] = acc[i];
    }
}

/* C (n x n) = A B^T for a product known to be symmetric, A and B (n x k): the
 * lower triangle is kept and mirrored, so C is exactly symmetric. */
SL_INLINE void sl_gemm_nt_sym(int n, int k, const double *restrict a, const double *restrict b,
                              double *restrict c)
{
    sl_gemm_nt(n, n, k, a, b, c);
    for (int j = 0; j < n; ++j)
        for (int i = 0; i < j; ++i) c[i + n * j] = c[j + n * i];
}

/* y (m) = A (m x n) x. */
SL_INLINE void sl_gemv(int m, int n, const double *restrict a, const double *restrict x,
                       double *restrict y)
{
    double acc[SL_MAX_N] = {0};
    for (int j = 0; j < n; ++j) {
        const double xj = x[j];
        const double *aj = a + m * j;
        for (int i = 0; i < m; ++i) acc[i] += aj[i] * xj;
    }
    for (int i = 0; i < m; ++i) y[i] = acc[i];
}

/* B (n x m) = A^T for A (m x n). */
SL_INLINE void sl_transpose(int m, int n, const double *restrict a, double *restrict b)
{
    for (int j = 0; j < n; ++j)
        for (int i = 0; i < m; ++i) b[j + n * i] = a[i + m * j];
}

/* A = (A + A^T) / 2 in place (n x n). */
SL_INLINE void sl_symmetrize(int n, double *a)
{
    for (int j = 0; j < n; ++j)
        for (int i = j + 1; i < n; ++i) {
            const double v = 0.5 * (a[i + n * j] + a[j + n * i]);
            a[i + n * j] = v;
            a[j + n * i] = v;
        }
}

/* In-place Cholesky factor A = L L^T: L in the lower triangle, the strict upper
 * triangle zeroed. Returns 0, or -1 if A is not (numerically) positive
 * definite or holds a non-finite value. Right-looking: each column updates
 * the trailing lower triangle, work that is independent down a column (a
 * left-looking dot product would be one long chain of dependent adds). */
SL_INLINE int sl_cholesky(int n, double *a)
{
    for (int j = 0; j < n; ++j) {
        double *aj = a + n * j;
        const double d2 = aj[j];
        if (!(d2 > 0.0) || !isfinite(d2)) return -1;
        const double d = sqrt(d2);
        const double inv_d = 1.0 / d;
        aj[j] = d;
        for (int i = j + 1; i < n; ++i) aj[i] *= inv_d;
        for (int k = j + 1; k < n; ++k) {
            const double lkj = aj[k];
            double *ak = a + n * k;
            for (int i = k; i < n; ++i) ak[i] -= aj[i] * lkj;
        }
    }
    for (int j = 1; j < n; ++j)
        for (int i = 0; i < j; ++i) a[i + n * j] = 0.0;
    return 0;
}

/* Solve L L^T X = B in place of B (n x nrhs), L from sl_cholesky. */
SL_INLINE void sl_cholesky_solve(int n, const double *restrict l, int nrhs, double *restrict b)
{
    double inv_diag[SL_MAX_N];
    for (int j = 0; j < n; ++j) inv_diag[j] = 1.0 / l[j + n * j];
    for (int r = 0; r < nrhs; ++r) {
        double *x = b + n * r;
        for (int j = 0; j < n; ++j) {            /* L z = b, column-oriented */
            x[j] *= inv_diag[j];
            const double xj = x[j];
            for (int i = j + 1; i < n; ++i) x[i] -= l[i + n * j] * xj;
        }
        for (int i = n - 1; i >= 0; --i) {       /* L^T x = z; row i of L^T is column i of L */
            double s = x[i];
            for (int p = i + 1; p < n; ++p) s -= l[p + n * i] * x[p];
            x[i] = s * inv_diag[i];
        }
    }
}

/* Solve X L L^T = B in place of B (m x n), L (n x n) from sl_cholesky: X = B A^-1,
 * e.g. a Kalman gain P H^T S^-1. First Z L^T = B, then X L = Z, a whole
 * column of m values at a time (independent work, no long chains). */
SL_INLINE void sl_cholesky_solve_right(int n, const double *restrict l, int m, double *restrict b)
{
    double inv_diag[SL_MAX_N];
    for (int j = 0; j < n; ++j) inv_diag[j] = 1.0 / l[j + n * j];
    for (int j = 0; j < n; ++j) {    /* Z[:, j] = (B[:, j] - sum_{p<j} Z[:, p] L[j, p]) / L[j, j] */
        double *zj = b + m * j;
        for (int p = 0; p < j; ++p) {
            const double ljp = l[j + n * p];
            const double *zp = b + m * p;
            for (int i = 0; i < m; ++i) zj[i] -= zp[i] * ljp;
        }
        for (int i = 0; i < m; ++i) zj[i] *= inv_diag[j];
    }
    for (int j = n - 1; j >= 0; --j) {   /* X[:, j] = (Z[:, j] - sum_{p>j} X[:, p] L[p, j]) / L[j, j] */
        double *xj = b + m * j;
        for (int p = j + 1; p < n; ++p) {
            const double lpj = l[p + n * j];
            const double *xp = b + m * p;
            for (int i = 0; i < m; ++i) xj[i] -= xp[i] * lpj;
        }
        for (int i = 0; i < m; ++i) xj[i] *= inv_diag[j];
    }
}

/* In-place LU factorization with partial pivoting, P A = L U (unit L below
 * the diagonal, U on and above); piv[i] is the row swapped with row i at
 * step i. Returns 0, or -1 if a pivot is zero or non-finite. */
SL_INLINE int sl_lu(int n, double *a, int *piv)
{
    SL_UNROLL
    for (int j = 0; j < n; ++j) {
        int p = j;
        double best = fabs(a[j + n * j]);
        for (int i = j + 1; i < n; ++i) {
            const double v = fabs(a[i + n * j]);
            if (v > best) { best = v; p = i; }
        }
        piv[j] = p;
        if (!(best > 0.0) || !isfinite(best)) return -1;
        if (p != j)
            for (int c = 0; c < n; ++c) {
                const double t = a[j + n * c];
                a[j + n * c] = a[p + n * c];
                a[p + n * c] = t;
            }
        const double inv_d = 1.0 / a[j + n * j];
        for (int i = j + 1; i < n; ++i) a[i + n * j] *= inv_d;
        for (int c = j + 1; c < n; ++c) {
            const double f = a[j + n * c];
            for (int i = j + 1; i < n; ++i) a[i + n * c] -= a[i + n * j] * f;
        }
    }
    return 0;
}

/* Solve A x = b in place of b, with the factors of sl_lu. */
SL_INLINE void sl_lu_solve(int n, const double *restrict lu, const int *restrict piv,
                           double *restrict b)
{
    for (int j = 0; j < n; ++j)
        if (piv[j] != j) {
            const double t = b[j];
            b[j] = b[piv[j]];
            b[piv[j]] = t;
        }
    for (int j = 0; j < n; ++j) {                /* unit lower */
        const double bj = b[j];
        for (int i = j + 1; i < n; ++i) b[i] -= lu[i + n * j] * bj;
    }
    for (int j = n - 1; j >= 0; --j) {           /* upper */
        b[j] /= lu[j + n * j];
        const double bj = b[j];
        for (int i = 0; i < j; ++i) b[i] -= lu[i + n * j] * bj;
    }
}

/* A^-1 (n x n) from the factors of sl_lu: U^-1 L^-1 P, all n columns at once
 * (row operations on the identity, independent across columns). */
SL_INLINE void sl_lu_inverse(int n, const double *restrict lu, const int *restrict piv,
                             double *restrict inv)
{
    double inv_diag[SL_MAX_N];
    for (int j = 0; j < n; ++j) inv_diag[j] = 1.0 / lu[j + n * j];
    for (int j = 0; j < n; ++j)
        for (int i = 0; i < n; ++i) inv[i + n * j] = (i == j) ? 1.0 : 0.0;
    for (int j = 0; j < n; ++j)                  /* row swaps of P */
        if (piv[j] != j)
            for (int c = 0; c < n; ++c) {
                const double t = inv[j + n * c];
                inv[j + n * c] = inv[piv[j] + n * c];
                inv[piv[j] + n * c] = t;
            }
    SL_UNROLL
    for (int c = 0; c < n; ++c) {
        double *x = inv + n * c;
        SL_UNROLL
        for (int j = 0; j < n; ++j) {            /* unit lower */
            const double xj = x[j];
            for (int i = j + 1; i < n; ++i) x[i] -= lu[i + n * j] * xj;
        }
        SL_UNROLL
        for (int j = n - 1; j >= 0; --j) {       /* upper */
            x[j] *= inv_diag[j];
            const double xj = x[j];
            for (int i = 0; i < j; ++i) x[i] -= lu[i + n * j] * xj;
        }
    }
}

/* 1-norm of A (m x n): the largest column sum of absolute values (NaN if any). */
SL_INLINE double sl_norm1(int m, int n, const double *a)
{
    double best = 0.0;
    for (int j = 0; j < n; ++j) {
        double s = 0.0;
        for (int i = 0; i < m; ++i) s += fabs(a[i + m * j]);
        if (s > best || isnan(s)) best = s;
    }
    return best;
}

/* Symmetric matrices stored by their lower triangle: element (i, j), i >= j,
 * of an n x n matrix at a[i + lda*j] (lda >= n); the strict upper triangle
 * is not read. The covariance update keeps the first nf columns whole (both
 * triangles: the columns a scalar measurement row touches, so that P h^T
 * reads whole columns), the others as their lower part. */

/* sl_sym_downdate of the first nf columns only (whole): A - g g^T there; the
 * others' lower part is left to sl_sym_downdate (which calls this first) or
 * sl_sym_downdate_rest. */
SL_INLINE void sl_sym_downdate_whole(int n, int nf, double *restrict a, int lda,
                                     const double *restrict g)
{
    const int n2 = n / 2;                         /* pairs of rows; row n - 1 alone if n is odd */
    sl_v2 gv[SL_MAX_N / 2];                       /* g in registers */
    SL_UNROLL_SCALAR
    for (int v = 0; v < n2; ++v) gv[v] = sl_load2(g + 2 * v);
    for (int j = 0; j < nf; ++j) {                /* whole columns */
        const sl_v2 gj = sl_splat2(g[j]);
        double *aj = a + lda * j;
        SL_UNROLL_SCALAR
        for (int v = 0; v < n2; ++v) sl_store2(aj + 2 * v, sl_msub2(sl_load2(aj + 2 * v), gv[v], gj));
        if (n & 1) aj[n - 1] -= g[n - 1] * g[j];
    }
}

/* A = A - g g^T (A symmetric, g (n)): columns j < nf whole, the others from
 * row j on: a scalar measurement's covariance update P - (P h^T)(P h^T)^T / s
 * with g = P h^T / sqrt(s). g_i g_j and g_j g_i are the same product, so the
 * whole columns stay exactly symmetric. */
SL_INLINE void sl_sym_downdate(int n, int nf, double *restrict a, int lda,
                               const double *restrict g)
{
    sl_sym_downdate_whole(n, nf, a, lda, g);
    const int n2 = n / 2;
    sl_v2 gv[SL_MAX_N / 2];
    SL_UNROLL_SCALAR
    for (int v = 0; v < n2; ++v) gv[v] = sl_load2(g + 2 * v);
    SL_UNROLL
    for (int j = nf; j < n; ++j) {                /* the others' lower part */
        const sl_v2 gj = sl_splat2(g[j]);
        double *aj = a + lda * j;
        if (j & 1) aj[j] -= g[j] * g[j];          /* an odd row alone: pairs start even */
        SL_UNROLL_SCALAR
        for (int v = (j + 1) / 2; v < n2; ++v)
            sl_store2(aj + 2 * v, sl_msub2(sl_load2(aj + 2 * v), gv[v], gj));
        if (n & 1) aj[n - 1] -= g[n - 1] * g[j];
    }
}

/* Rows [i0, i0 + 2 np) (1 <= np <= 4) of columns j, j + 1 of
 * sl_sym_downdate_rest: both columns' entries in registers while the m
 * vectors pass (one load of g_q[i] serves two multiply-adds). */
SL_INLINE void sl_downdate_rest_rows(int j, int i0, int np, double *restrict a, int lda,
                                     const double *restrict gs, int ldg, int m)
{
    double *a0 = a + lda * j + i0, *a1 = a + lda * (j + 1) + i0;
    sl_v2 c0[4], c1[4];
    SL_UNROLL_SCALAR
    for (int v = 0; v < np; ++v) {
        c0[v] = sl_load2(a0 + 2 * v);
        c1[v] = sl_load2(a1 + 2 * v);
    }
    for (int q = 0; q < m; ++q) {
        const double *g = gs + ldg * q;
        const sl_v2 g0 = sl_splat2(g[j]), g1 = sl_splat2(g[j + 1]);
        SL_UNROLL_SCALAR
        for (int v = 0; v < np; ++v) {
            const sl_v2 t = sl_load2(g + i0 + 2 * v);
            c0[v] = sl_msub2(c0[v], t, g0);
            c1[v] = sl_msub2(c1[v], t, g1);
        }
    }
    SL_UNROLL_SCALAR
    for (int v = 0; v < np; ++v) {
        sl_store2(a0 + 2 * v, c0[v]);
        sl_store2(a1 + 2 * v, c1[v]);
    }
}

/* The lower part of columns nf .. n - 1 of A (sl_sym_downdate's layout; nf
 * even) downdated by m vectors in turn, A - g_0 g_0^T - ... - g_{m-1}
 * g_{m-1}^T (g_q at gs + ldg q): each entry the same differences in the same
 * order as m calls of sl_sym_downdate, so the update may defer these parts
 * while it reads the whole columns only (sl_sym_downdate_whole) and no bit
 * changes; two columns and up to 8 rows at a time, 1.5 loads and stores
 * fewer per multiply-add than m calls. */
SL_INLINE void sl_sym_downdate_rest(int n, int nf, double *restrict a, int lda,
                                    const double *restrict gs, int ldg, int m)
{
    for (int j = nf; j < n; j += 2) {
        double *a0 = a + lda * j;
        if (j + 1 == n) {                         /* an odd n's last column: its diagonal */
            double h = a0[j];
            for (int q = 0; q < m; ++q) h -= gs[j + ldg * q] * gs[j + ldg * q];
            a0[j] = h;
            break;
        }
        double *a1 = a0 + lda;
        double h00 = a0[j], h10 = a0[j + 1], h11 = a1[j + 1];
        for (int q = 0; q < m; ++q) {
            const double *g = gs + ldg * q;
            h00 -= g[j] * g[j];
            h10 -= g[j + 1] * g[j];
            h11 -= g[j + 1] * g[j + 1];
        }
        a0[j] = h00;
        a0[j + 1] = h10;
        a1[j + 1] = h11;
        int i = j + 2;
        for (; i + 8 <= n; i += 8) sl_downdate_rest_rows(j, i, 4, a, lda, gs, ldg, m);
        const int np = (n - i) / 2;
        if (np == 3) sl_downdate_rest_rows(j, i, 3, a, lda, gs, ldg, m);
        else if (np == 2) sl_downdate_rest_rows(j, i, 2, a, lda, gs, ldg, m);
        else if (np == 1) sl_downdate_rest_rows(j, i, 1, a, lda, gs, ldg, m);
        if ((n - i) & 1) {                        /* an odd n's last row */
            double c0 = a0[n - 1], c1 = a1[n - 1];
            for (int q = 0; q < m; ++q) {
                const double *g = gs + ldg * q;
                c0 -= g[n - 1] * g[j];
                c1 -= g[n - 1] * g[j + 1];
            }
            a0[n - 1] = c0;
            a1[n - 1] = c1;
        }
    }
}

/* B (n x n, full, leading dimension ldb) = A symmetric, its first nf
 * columns whole and the others' lower part (sl_sym_downdate's layout): both
 * triangles, so B is exactly symmetric when A's whole columns are. */
SL_INLINE void sl_sym_to_full(int n, int nf, const double *restrict a, int lda,
                              double *restrict b, int ldb)
{
    for (int j = 0; j < nf; ++j)
        for (int i = 0; i < n; ++i) b[i + ldb * j] = a[i + lda * j];
    SL_UNROLL
    for (int j = nf; j < n; ++j) {
        for (int i = 0; i < nf; ++i) b[i + ldb * j] = a[j + lda * i];
        for (int i = j; i < n; ++i) b[i + ldb * j] = b[j + ldb * i] = a[i + lda * j];
    }
}

/* 1 if every entry of A's lower triangle is finite, else 0. */
SL_INLINE int sl_lower_all_finite(int n, const double *a, int lda)
{
    int ok = 1;
    for (int j = 0; j < n; ++j)
        for (int i = j; i < n; ++i) ok &= isfinite(a[i + lda * j]) != 0;
    return ok;
}

/* 1 if A (symmetric, lower storage) is positive definite: its Cholesky
 * factorization (into w, n x n, leading dimension n) runs through with every
 * pivot positive and finite; else 0. A NaN or infinite entry of the triangle
 * always fails a pivot (it reaches pivot i as L_ij^2, or is one), so success
 * also proves every entry finite. */
SL_INLINE int sl_lower_is_pd(int n, const double *restrict a, int lda, double *restrict w)
{
    const int n2 = n / 2;
    SL_UNROLL
    for (int j = 0; j < n; ++j) {    /* left-looking: L[j:, j] from the columns before it */
        double acc[SL_MAX_N + 1];
        const int v0 = j / 2;        /* rows in pairs from 2 v0 (row j - 1 as well for an odd j: unused) */
        sl_v2 av[SL_MAX_N / 2];
        SL_UNROLL_SCALAR
        for (int v = v0; v < n2; ++v) av[v] = sl_load2(a + lda * j + 2 * v);
        double tail = (n & 1) ? a[n - 1 + lda * j] : 0.0;
        for (int k = 0; k < j; ++k) {
            const double ljk = w[j + n * k];
            const sl_v2 lv = sl_splat2(ljk);
            const double *wk = w + n * k;
            SL_UNROLL_SCALAR
            for (int v = v0; v < n2; ++v) av[v] = sl_msub2(av[v], sl_load2(wk + 2 * v), lv);
            if (n & 1) tail -= wk[n - 1] * ljk;
        }
        SL_UNROLL_SCALAR
        for (int v = v0; v < n2; ++v) sl_store2(acc + 2 * v, av[v]);
        if (n & 1) acc[n - 1] = tail;
        const double d2 = acc[j];
        if (!(d2 > 0.0) || !isfinite(d2)) return 0;
        const double d = sqrt(d2), inv_d = 1.0 / d;
        w[j + n * j] = d;
        for (int i = j + 1; i < n; ++i) w[i + n * j] = acc[i] * inv_d;
    }
    return 1;
}

/* 1 if every one of the n values is finite, else 0. */
SL_INLINE int sl_all_finite(int n, const double *x)
{
    double z = 0.0;            /* v - v is 0 for a finite v, NaN otherwise: no branch */
    for (int i = 0; i < n; ++i) z += x[i] - x[i];
    return z == 0.0;
}

#endif /* STEWART_LINALG_H */
