/* dieselgov firmware: the DOLMPC law (eqs 36-47, matrices rebuilt every step), see dg_law_dolmpc.h.
 * Its first move in steps: the horizon sums (dolmpc_sums), the prediction error (dolmpc_error), the
 * normal equations (dolmpc_gram), their block floating point (dolmpc_normalise), the elimination
 * (dolmpc_eliminate) and the one division (dolmpc_divide). */
#include <stdint.h>

#include "dg_fixed.h"
#include "dg_gov.h"
#include "dg_gov_int.h"
#include "dg_law.h"
#include "dg_law_dolmpc.h"
#include "dg_status.h"

/* X_R(i), i = 1..P (for DOLMPC, which rebuilds its matrices anyway): ref + sign min(i step, mag),
 * the move grown by one step per i (no multiplication).
 * Scaling and overflow: move <= mag < 2^31 and step <= INT32_MAX (ramp_of), so move + step < 2^32
 * in uint32; every X_R(i) lies between ref and the target, both in 0 .. ref_max (checked by the
 * task), so the int64 sum fits int32 (dg_sat32 only guards that argument). */
static void projected_reference(const dg_gov_in_t *in, int32_t h_q, int32_t xr[DG_P])
{
    uint32_t i;
    uint32_t move = 0U;
    dg_ramp_t r;
    ramp_of(in, h_q, &r);
    for (i = 0U; i < DG_P; i++) {
        move = ((r.mag - move) > r.step) ? (move + r.step) : r.mag; /* min((i + 1) step, mag) */
        xr[i] = dg_sat32((int64_t)in->ref_x + ((r.down != 0U) ? -(int64_t)move : (int64_t)move));
    }
}

/* The formats of the law, fixed from the generated ones (the proven range of each in brackets):
 * DG_F_S   the horizon sums cum_i = sum_{j=0..i} a^j and S_x(i) = cum_{i+1} - 1: 0 < a <= 1 (checked),
 *          so 0 <= S_x(i) < cum_{i+1} <= P + 1 <= 21 (the #error below): [0, 21 * 2^23 < 2^28]
 * DG_F_SD  S_d(i) = h cum_i: 0 <= h_q < 2^31 in Q F_T, so |S_d| < 21 * 2^(31 - F_T) s: [< 2^31]
 * DG_F_CH  C h: |c| <= 2^30 (codegen keeps |C| below 2^30 in its format; interpolated_bc stays between
 *          two tables) and h_q < 2^31, so c h_q < 2^61 in Q(F_C + F_T): [< 2^31] (dg_sat32 guards it)
 * DG_F_SU  D_{i+1} = C h cum_i, the entry of S_u and s_prev: [< 2^31 * 21 / 32 < 2^31]
 * The three terms of the prediction error (S_x dx, S_d dD, s_prev du_prev) are products of two int32
 * (S_x dx < 2^59, the others < 2^61.4) rounded at least 2 bits down to Q F_X (the #error below), the
 * last two apart or as one sum (< 2^62.4) when they share a format: below 2^60.4 together, and with
 * X_R - x (< 2^32) below 2^62. */
#if DG_P > 20U
#error "dolmpc_move proves its ranges for a prediction horizon of at most 20 steps"
#endif
#define DG_F_S 23U
#define DG_ONE_S 8388608 /* 1.0 in Q F_S (2^23) */
#define DG_F_SD (DG_F_T - 5U)
#define DG_F_CH ((DG_F_C + DG_F_T) - 30U)
#define DG_F_SU (DG_F_CH - 5U)
#if ((DG_F_C + DG_F_T) < 35U) || ((DG_F_T + DG_F_D) < (DG_F_X + 7U)) || \
    ((DG_F_C + DG_F_T + DG_F_U) < (DG_F_X + 37U))
#error "dolmpc_move needs F_C + F_T >= 35, F_T + F_D >= F_X + 7 and F_C + F_T + F_U >= F_X + 37"
#endif

/* |v| for v >= 0, |v| - 1 for v < 0 (v with its bits flipped when negative: no negation, no shift of
 * a negative value). OR-ed over values, its bit count B bounds them all: |v| <= 2^B. */
static inline uint64_t dolmpc_mag(int64_t v)
{
    const uint32_t hi = (uint32_t)((uint64_t)v >> 32);
    const uint32_t sign = 0U - (hi >> 31); /* all ones when v < 0 */
    return (uint64_t)v ^ (((uint64_t)sign << 32) | (uint64_t)sign);
}

/* The significant bits of m: m < 2^bits (0 for m = 0). */
static inline uint32_t dolmpc_bits(uint64_t m)
{
    const uint32_t hi = (uint32_t)(m >> 32);
    return (hi != 0U) ? (64U - dg_nlz32(hi)) : (32U - dg_nlz32((uint32_t)m));
}

/* The right shift that brings every value of magnitude <= 2^bits(m) to at most 2^30 once rounded:
 * 0 when bits(m) <= 30, else bits(m) - 30 (then |v| <= 2^(30 + s)); <= 32 for m < 2^62. */
static inline uint32_t dolmpc_norm(uint64_t m)
{
    const uint32_t bits = dolmpc_bits(m);
    uint32_t s = 0U;
    if (bits > 30U) {
        s = bits - 30U;
    }
    return s;
}

/* v / 2^s rounded to nearest (ties up), for s <= 32 and |v| <= 2^(30 + s) (so |result| <= 2^30), in
 * 32-bit words: bits s .. s + 31 of v + 2^(s - 1) in two's complement are the result whatever the
 * sign of v (how the sign extends above bit 63 does not reach them), so no 64-bit shift by a variable
 * count (a libgcc call on PowerPC) and no shift of a negative value. */
static inline int32_t dolmpc_narrow(int64_t v, uint32_t s)
{
    const uint64_t t = (uint64_t)v;
    uint32_t lo = (uint32_t)t;
    uint32_t hi = (uint32_t)(t >> 32);
    uint32_t r;
    if (s == 0U) {
        r = lo; /* |v| <= 2^30: the low word is v */
    } else {
        const uint32_t sum = lo + ((uint32_t)1U << (s - 1U));
        hi += (sum < lo) ? 1U : 0U; /* the carry into the high word */
        lo = sum;
        r = (s >= 32U) ? hi : ((lo >> s) | (hi << (32U - s)));
    }
    return (int32_t)r;
}

/* v 2^s for a signed s: rounded right (|v| < 2^62) or saturated left (dg_shl_sat, |result| <= 2^62). */
static inline int64_t dolmpc_scale(int64_t v, int32_t s)
{
    return (s >= 0) ? dg_shl_sat(v, (uint32_t)s) : dg_shr_round(v, 0U - (uint32_t)s);
}

/* The normal equations of dolmpc_move as they are formed, normalised and eliminated. */
typedef struct {
    int64_t h64[DG_M][DG_M]; /* TT, then the unnormalised matrix (upper half, l <= k) */
    int64_t g64[DG_M];       /* G, then the unnormalised right-hand side */
    int32_t hm[DG_M][DG_M];  /* the normalised matrix, upper half, |.| <= 2^30 */
    int32_t gm[DG_M];        /* the normalised right-hand side, |.| <= 2^30 */
    uint64_t gtop;           /* the OR of the right-hand side's magnitudes (dolmpc_mag) */
    int32_t chn;             /* C h normalised, 2^29 <= |chn| <= 2^30, Q qc */
    int32_t qc;
    int32_t ex;              /* the first move du = ch (H^-1 G)_0 is chn (hm^-1 gm)_0 2^(ex - qc) */
} dolmpc_sys_t;

/* The powers a^j (Q30, <= 2^30) and their sums cum_i = sum_{j=0..i} a^j, exact in Q30, rounded to
 * Q F_S, for 0 < a <= 2^30 (checked by the caller). */
static void dolmpc_sums(int32_t a, int32_t cum[DG_P + 1U])
{
    uint32_t i;
    uint32_t pw = (uint32_t)DG_ONE_Q30;
    uint64_t acc = (uint64_t)DG_ONE_Q30;
    cum[0] = DG_ONE_S;
    for (i = 1U; i <= DG_P; i++) {
        pw = (uint32_t)(((uint64_t)dg_mul32((int32_t)pw, a) + (1ULL << 29)) >> 30);
        acc += (uint64_t)pw;
        const uint32_t cu = (uint32_t)((acc + (1ULL << (29U - DG_F_S))) >> (30U - DG_F_S));
        cum[i] = (int32_t)cu;
    }
}

/* E_p(i) = X_R(i) - x - S_x(i) dx - S_d(i) dD - s_prev(i) du_prev, Q F_X, from the horizon sums cum
 * (Q F_S) and C h (ch64, Q(F_C + F_T), exact). */
static void dolmpc_error(const int32_t cum[DG_P + 1U], int64_t ch64, int32_t h_q, const int32_t xr[DG_P],
                         int32_t x, int32_t dx, int32_t dd, int32_t du_prev, int32_t ep[DG_P])
{
    const uint32_t delay = (uint32_t)dg_cal.delay;
    uint32_t i;
    const int32_t ch = dg_sat32(dg_requant(ch64, DG_F_C + DG_F_T, DG_F_CH));
    for (i = 0U; i < DG_P; i++) {
        const int32_t sx = cum[i + 1U] - DG_ONE_S; /* Q F_S */
        /* h_q, cum > 0: rounded as unsigned, Q F_SD */
        const uint32_t sdu = (uint32_t)(((uint64_t)dg_mul32(h_q, cum[i]) + (1ULL << (DG_F_S + 4U))) >> (DG_F_S + 5U));
        const int32_t sd = (int32_t)sdu;
        int64_t e = (int64_t)xr[i] - (int64_t)x;
        e -= dg_shr_round(dg_mul32(sx, dx), DG_F_S);
        if (delay != 0U) {
            const int32_t su = (int32_t)dg_shr_round(dg_mul32(ch, cum[i]), DG_F_S + 5U); /* Q F_SU */
#if (DG_F_SD + DG_F_D) == (DG_F_SU + DG_F_U)
            /* the two products share a format: one rounding of their sum (each < 2^61.4, since
             * |S_d|, |D| < 21 2^26 and |dD|, |du_prev| <= 2^31: the sum < 2^62.4) */
            e -= dg_shr_round(dg_mul32(sd, dd) + dg_mul32(su, du_prev), (DG_F_SD + DG_F_D) - DG_F_X);
#else
            e -= dg_shr_round(dg_mul32(sd, dd), (DG_F_SD + DG_F_D) - DG_F_X);
            e -= dg_shr_round(dg_mul32(su, du_prev), (DG_F_SU + DG_F_U) - DG_F_X);
#endif
        } else {
            e -= dg_shr_round(dg_mul32(sd, dd), (DG_F_SD + DG_F_D) - DG_F_X);
        }
        ep[i] = dg_sat32(e);
    }
}

/* G = T' E_p and the upper half of TT = T'T (see dolmpc_move), exact, into q->g64 and q->h64; the OR of
 * G's magnitudes into q->gtop. */
static void dolmpc_gram(dolmpc_sys_t *q, const int32_t cum[DG_P + 1U], const int32_t ep[DG_P])
{
    const uint32_t delay = (uint32_t)dg_cal.delay;
    uint32_t j;
    uint32_t k;
    uint32_t l;
    q->gtop = 0U;
    /* G_k = sum_j cum_j E_p(j + k + delay), over the band j + k + delay < P of column k of S_u */
    for (k = 0U; k < DG_M; k++) {
        int64_t s = 0;
        for (j = 0U; (j + k + delay) < DG_P; j++) {
            s += dg_mul32(cum[j], ep[j + k + delay]);
        }
        q->g64[k] = s;
        q->gtop |= dolmpc_mag(s);
        for (l = 0U; l <= k; l++) {
            q->h64[l][k] = 0;
        }
    }
    /* TT_{l,l+t} = sum_{j + l + t + delay < P} cum_j cum_{j+t}: along the diagonal t the running sum
     * over j, taken for row r = P - 1 - t - delay - j when j reaches the end of its band; the bands of
     * the rows r + t < M end at j + M + delay >= P (the second loop) */
    for (k = 0U; k < DG_M; k++) { /* k = t here */
        int64_t s = 0;
        for (j = 0U; (j + DG_M + delay) < DG_P; j++) {
            s += dg_mul32(cum[j], cum[j + k]);
        }
        for (; (j + k + delay) < DG_P; j++) {
            const uint32_t r = ((DG_P - 1U) - k - delay) - j; /* r + k < M */
            s += dg_mul32(cum[j], cum[j + k]);
            q->h64[r][r + k] = s;
        }
    }
}

/* C h to 2^29 <= |chn| <= 2^30 (Q qc); the matrix ch^2 TT + w I at one exponent qm, then the matrix
 * and G normalised to magnitudes <= 2^30 (q->hm, q->gm) with the exponent q->ex (see dolmpc_move). */
static void dolmpc_normalise(dolmpc_sys_t *q, int64_t ch64, int32_t w)
{
    int32_t qm; /* the exponent the matrix is formed at */
    uint32_t k;
    uint32_t l;
    const uint32_t bc = dolmpc_bits(dolmpc_mag(ch64)); /* 2^(bc - 1) <= |ch64| <= 2^bc, bc <= 62 */
    const int32_t bw = 32 - (int32_t)dg_nlz32((uint32_t)w); /* 0 < w < 2^bw, bw <= 31 */
    uint32_t s_t;      /* TT to at most 2^30 by its largest entry: the right shift */
    uint32_t c2;
    int32_t qp;
    int64_t wq;
    uint32_t s_h;
    uint32_t s_g;
    if (bc > 30U) {
        q->chn = dolmpc_narrow(ch64, bc - 30U); /* bc - 30 <= 32 */
    } else {
        const uint32_t up = (uint32_t)1U << (30U - bc);
        q->chn = (int32_t)ch64 * (int32_t)up; /* exact */
    }
    q->qc = ((int32_t)DG_F_C + (int32_t)DG_F_T + 30) - (int32_t)bc;
    /* TT_00 is TT's largest entry (the Gram matrix of the band: TT_lk <= (TT_ll TT_kk)^(1/2) by
     * Cauchy-Schwarz, and TT_kk, a sum of the first P - k - delay squares, <= TT_00) */
    s_t = dolmpc_norm((uint64_t)q->h64[0][0]);
    /* ch^2 in Q(2 qc - 30), [2^28, 2^30]; times TT in Q(2 F_S - s_t) (<= 2^30): Q qp, <= 2^60 */
    c2 = (uint32_t)(((uint64_t)dg_mul32(q->chn, q->chn) + (1ULL << 29)) >> 30);
    qp = ((2 * q->qc) + (2 * (int32_t)DG_F_S)) - (30 + (int32_t)s_t);
    if ((qp - 20) <= (60 - bw)) {
        qm = qp; /* the usual case: w (Q20) moved to Q qp stays <= 2^60 */
    } else {
        qm = 80 - bw; /* C h so small that w dominates: the products are rounded down to w's 2^60 */
    }
    wq = dolmpc_scale((int64_t)w, qm - 20);
    for (k = 0U; k < DG_M; k++) {
        for (l = 0U; l <= k; l++) {
            const int32_t tt = dolmpc_narrow(q->h64[l][k], s_t); /* <= 2^30 */
            int64_t v = dg_mul32((int32_t)c2, tt);
            if (qm != qp) {
                const int32_t down = qp - qm; /* > 0 */
                v = dg_shr_round(v, (uint32_t)down);
            }
            if (l == k) {
                v += wq;
            }
            q->h64[l][k] = v; /* 0 <= v <= H_00 <= 2^61: TT'_lk <= TT'_00 (rounding keeps the order) */
        }
    }
    s_h = dolmpc_norm((uint64_t)q->h64[0][0]);
    s_g = dolmpc_norm(q->gtop);
    for (k = 0U; k < DG_M; k++) {
        for (l = 0U; l <= k; l++) {
            q->hm[l][k] = dolmpc_narrow(q->h64[l][k], s_h);
        }
        q->gm[k] = dolmpc_narrow(q->g64[k], s_g);
    }
    /* H = hm 2^-(qm - s_h), G = gm 2^-(F_S + F_X - s_g) */
    q->ex = (qm - (int32_t)s_h) - (((int32_t)DG_F_S + (int32_t)DG_F_X) - (int32_t)s_g);
}

/* Eliminate the moves from the last to the second on the upper half, without division (see
 * dolmpc_move): 1 when a pivot is not positive (q is then no system to solve), else 0. */
static uint32_t dolmpc_eliminate(dolmpc_sys_t *q)
{
    uint32_t k;
    uint32_t l;
    uint32_t n;
    for (n = DG_M - 1U; n > 0U; n--) {
        const int32_t p = q->hm[n][n];
        uint64_t top = 0U; /* the OR of the matrix's magnitudes (not assumed positive definite) */
        uint32_t s_h;
        uint32_t s_g;
        if (p <= 0) {
            return 1U;
        }
        q->gtop = 0U;
        for (k = 0U; k < n; k++) {
            for (l = 0U; l <= k; l++) {
                const int64_t v = dg_mul32(q->hm[l][k], p) - dg_mul32(q->hm[l][n], q->hm[k][n]); /* <= 2^61 */
                q->h64[l][k] = v;
                top |= dolmpc_mag(v);
            }
            q->g64[k] = dg_mul32(q->gm[k], p) - dg_mul32(q->hm[k][n], q->gm[n]); /* <= 2^61 */
            q->gtop |= dolmpc_mag(q->g64[k]);
        }
        s_h = dolmpc_norm(top);
        s_g = dolmpc_norm(q->gtop);
        for (k = 0U; k < n; k++) {
            for (l = 0U; l <= k; l++) {
                q->hm[l][k] = dolmpc_narrow(q->h64[l][k], s_h);
            }
            q->gm[k] = dolmpc_narrow(q->g64[k], s_g);
        }
        q->ex += (int32_t)s_g - (int32_t)s_h;
    }
    return 0U;
}

/* The first move du = chn gm_0 / hm_00 2^z in Q F_U, for hm_00 > 0 (see dolmpc_move): the one
 * division, saturated to +/-INT32_MAX. */
static int32_t dolmpc_divide(const dolmpc_sys_t *sy)
{
    const int64_t num = dg_mul32(sy->chn, sy->gm[0]); /* |.| <= 2^60 */
    const uint64_t mag = (num < 0) ? (uint64_t)(-num) : (uint64_t)num;
    const uint32_t d = (uint32_t)sy->hm[0][0];  /* 0 < d <= 2^30 */
    const uint64_t lim = (uint64_t)d << 31; /* the quotient 2^31 */
    const int32_t z = (sy->ex - sy->qc) + (int32_t)DG_F_U;
    uint64_t nn = 0U;
    uint32_t q;
    if (z >= 0) { /* mag 2^z, or lim when that is lim or more */
        if (mag != 0U) {
            nn = ((z >= 62) || (mag > (lim >> (uint32_t)z))) ? lim : (mag << (uint32_t)z);
        }
    } else {      /* floor(mag / 2^-z); the division below rounds */
        const int32_t down = -z; /* z > INT32_MIN: ex and qc are sums of small shifts */
        if (down < 62) {
            nn = mag >> (uint32_t)down;
        }
    }
    if (nn >= lim) {
        q = (uint32_t)INT32_MAX;
    } else {
        q = dg_udiv64_32(nn + (uint64_t)(d >> 1), d); /* nn + d/2 < 2^32 d: the quotient fits */
        q = (q > (uint32_t)INT32_MAX) ? (uint32_t)INT32_MAX : q;
    }
    return (num < 0) ? -(int32_t)q : (int32_t)q;
}

/* the first move, out of line (GCC): its registers are saved on its own path, not in the law's step
 * (as when the laws were one unit with the task; the tests' harness calls it by itself) */
static DG_OUT_OF_LINE int32_t dolmpc_move(int32_t b, int32_t c, int32_t h_q, const int32_t xr[DG_P], int32_t x,
                                          int32_t dx, int32_t dd, int32_t du_prev, uint32_t *fault);

/* DOLMPC first move: the prediction matrices of eq (44) rebuilt from h(k) and the scheduled B, C,
 * then the m x m normal equations of (47), (S_u' S_u + (gamma_u/gamma_y)^2 I) dU = S_u' E_p (only
 * the ratio of the weights matters, w = (gamma_u/gamma_y)^2), solved for the first move alone.
 *
 * S_u[i][l] = D_{i-l-delay+1} = C h cum_{i-l-delay} (0 outside its band), so S_u = C h T, T the band
 * of the horizon sums, and the normal equations are (ch^2 TT + w I) dU = ch G with TT = T'T and
 * G = T' E_p: exact integer sums of products of two int32. Only l <= k of the symmetric TT is built,
 * over the nonzero band, each diagonal k - l = t as the prefix sums of one product sequence.
 * The system is then solved in a block floating point: its matrix and its right-hand side are each
 * normalised by a power of two shared by their entries (the solution does not change when either is
 * scaled; the exponent ex tracks the difference), then the upper half is eliminated from the last move
 * to the second, without division (symmetric Gaussian elimination, fraction-free): the Schur complement
 * of pivot p = H_nn and the right-hand side are taken times p (H_lk p - H_ln H_kn, g_k p - H_kn g_n:
 * the factor p cancels in the solution) and normalised again. The first move is the last 1 x 1 system,
 * du = ch g_0 / H_00: the one division (dg_udiv64_32), into Q F_U. No 64-bit division routine, no
 * variable 64-bit shift (a libgcc call on PowerPC), every product one 32 x 32 -> 64 bit
 * multiplication (dg_mul32).
 *
 * Scaling and overflow: a = 1 + B h in Q30, 0 < a <= 2^30 (checked), so a^j <= 2^30 (products
 * <= 2^60) and cum_i summed exactly in Q30 (< 21 2^30 in uint64), then rounded to Q F_S; S_x, S_d,
 * D and E_p as stated at the formats above. TT_lk in Q 2F_S: each product cum_j cum_{j+t} <= P^2 2^46
 * (j + t < P), at most P of them, >= 0 and < 8000 2^46 < 2^59; G_k in Q(F_S + F_X): |G_k| <= (sum_j
 * cum_j) 2^31 <= 210 2^23 2^31 < 2^62. Normalising: c h_q (exact, 0 < |.| < 2^62) to 2^29 <= |chn|
 * <= 2^30 (Q qc); chn^2 to [2^28, 2^30] and TT (by its largest entry) to <= 2^30: their product
 * <= 2^60; w (0 < w < 2^bw <= 2^31, Q20) brought to the product's exponent when that keeps it <= 2^60,
 * else the products rounded down to w's exponent 80 - bw (w's term is then >= 2^59, the products
 * below it): each term <= 2^60, an entry <= 2^61. Then the matrix (by H_00, its largest entry) and G
 * (by its largest) to magnitudes <= 2^30 (dolmpc_norm, dolmpc_narrow).
 * In each elimination step the products of two such entries are <= 2^60 and their difference <= 2^61,
 * normalised again to <= 2^30; no bound on the condition of the matrix is needed for the ranges. The
 * division: |chn g_0| <= 2^60 moved to the exponent of Q F_U and compared with H_00 2^31 (<= 2^61)
 * first: a quotient of 2^31 or more saturates to +/-INT32_MAX, else it fits 32 bits (rounded to
 * nearest within one unit: the right shift truncates, the division rounds). A model outside 0 < a <= 1,
 * a weight w <= 0 or a pivot <= 0 (not positive definite, or lost to rounding) sets *fault and gives no
 * move; C h = 0 gives no move (S_u = 0). */
static int32_t dolmpc_move(int32_t b, int32_t c, int32_t h_q, const int32_t xr[DG_P], int32_t x, int32_t dx,
                           int32_t dd, int32_t du_prev, uint32_t *fault)
{
    int32_t cum[DG_P + 1U]; /* cum_i = sum_{j=0..i} a^j, Q F_S */
    int32_t ep[DG_P];       /* prediction error E_p, Q F_X */
    dolmpc_sys_t q;
    const int32_t w = dg_cal.gu2_q20;
    const int64_t a64 = DG_ONE_Q30 + dg_requant(dg_mul32(b, h_q), DG_F_B + DG_F_T, 30U);
    const int64_t ch64 = dg_mul32(c, h_q); /* C h, Q(F_C + F_T), exact */
    if ((a64 <= 0) || (a64 > DG_ONE_Q30) || (w <= 0)) {
        *fault = 1U; /* outside the stable models the design allows, or no weight on the move */
        return 0;
    }
    if ((ch64 == 0) || (h_q <= 0)) {
        return 0; /* S_u = 0: no move acts on the prediction (h_q >= 1 in closed loop) */
    }
    dolmpc_sums((int32_t)a64, cum);
    dolmpc_error(cum, ch64, h_q, xr, x, dx, dd, du_prev, ep);
    dolmpc_gram(&q, cum, ep);
    dolmpc_normalise(&q, ch64, w);
    if ((dolmpc_eliminate(&q) != 0U) || (q.hm[0][0] <= 0)) {
        *fault = 1U;
        return 0;
    }
    return dolmpc_divide(&q);
}

int32_t dg_law_dolmpc_step(dg_gov_t *g, const dg_law_in_t *s)
{
    int32_t bn;
    int32_t cn;
    uint32_t fault = 0U;
    int64_t delta;
    int32_t xr[DG_P];
    int32_t u_cmd;
    projected_reference(s->in, s->h_q, xr);
    interpolated_bc(s->x, &bn, &cn);
    /* the observer's model moves to the new B, C: its rate and estimate kept (bumpless) */
    delta = model_rate_bc(g->b_cur, g->c_cur, s->x, s->u_model) - model_rate_bc(bn, cn, s->x, s->u_model);
    g->z2 = dg_sat32((int64_t)g->z2 + delta);
    g->z2_prev = dg_sat32((int64_t)g->z2_prev + delta);
    g->b_cur = bn;
    g->c_cur = cn;
    u_cmd = sat_add(g->u_prev, dolmpc_move(bn, cn, s->h_q, xr, s->x, s->dx, s->dd, s->du_prev, &fault));
    if (fault != 0U) {
        g->status |= DG_FAULT_ARITH;
    }
    return u_cmd;
}
