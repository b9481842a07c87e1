/* dieselgov firmware: the speed governor task (see dg_gov.h). */
#include <string.h>

#include "dg_fixed.h"
#include "dg_gov.h"
#include "dg_status.h"

/* 20e6 us r/min: x = 20e6 / h_us is the mean speed over 120 deg (six cylinders, four strokes). */
#define DG_SPEED_NUM_US 20000000LL
/* the shortest step whose speed still fits the speed format (x < 2^(31 - F_X) r/min) */
#define DG_H_MIN_US ((uint32_t)((uint64_t)DG_SPEED_NUM_US / ((1ULL << (31U - DG_F_X)) - 1ULL)) + 1U)
#define DG_ONE_Q30 0x40000000LL  /* 1.0 in Q30 */
#define DG_ONE_Q20 0x100000LL    /* 1.0 in Q20 */

/* x = floor(20e6 2^F_X / h_us) in Q DG_F_X r/min, for h_us >= DG_H_MIN_US (quotient < 2^31).
 * Cost: 20e6 2^k < 2^32 for k <= 7, so the first k bits are one 32-bit division; the other F_X - k
 * bits take one more while h_us < 2^(32 - (F_X - k)) (the remainder, below h_us, shifted by them
 * stays in 32 bits): every closed-loop step. Longer steps take the 64-bit long division. Exact. */
#define DG_X_K ((DG_F_X < 7U) ? DG_F_X : 7U)
#define DG_X_REST (DG_F_X - DG_X_K)
static int32_t speed_x(uint32_t h_us)
{
#if DG_X_REST == 0
    return dg_sat32((int64_t)(((uint32_t)DG_SPEED_NUM_US << DG_X_K) / h_us));
#else
    if (h_us < (1UL << (32U - DG_X_REST))) {
        const uint32_t a = (uint32_t)DG_SPEED_NUM_US << DG_X_K;
        const uint32_t q1 = a / h_us;
        const uint32_t r1 = a - (q1 * h_us);
        const uint64_t hi = (uint64_t)q1 << DG_X_REST; /* < 2^63 */
        const uint32_t lo = (r1 << DG_X_REST) / h_us;
        return dg_sat32((int64_t)hi + (int64_t)lo);
    }
    return dg_sat32((int64_t)dg_udiv64_32((uint64_t)DG_SPEED_NUM_US << DG_F_X, h_us));
#endif
}

static int32_t abs32(int32_t v)
{
    return (v == INT32_MIN) ? INT32_MAX : ((v < 0) ? -v : v);
}

static int32_t sat_add(int32_t a, int32_t b)
{
    return dg_sat32((int64_t)a + (int64_t)b);
}

/* Model rate B x + C u of eq (36) for one table.
 * Scaling and overflow: B (Q F_B) * x (Q F_X) and C (Q F_C) * u (Q F_U) in int64 (each < 2^62),
 * requantised to Q F_D (together when their formats agree), summed in int64; the caller narrows. */
static int64_t model_rate_bc(int32_t b, int32_t c, int32_t x, int32_t u)
{
#if (DG_F_B + DG_F_X) == (DG_F_C + DG_F_U)
    /* the two products share a format: one requantisation of their sum (< 2^63) */
    return dg_requant(dg_mul32(b, x) + dg_mul32(c, u), DG_F_B + DG_F_X, DG_F_D);
#else
    int64_t bx = dg_requant(dg_mul32(b, x), DG_F_B + DG_F_X, DG_F_D);
    int64_t cu = dg_requant(dg_mul32(c, u), DG_F_C + DG_F_U, DG_F_D);
    return bx + cu;
#endif
}

/* fhan of eq (24) with 1/h0 given (inv_h0, Q DG_F_IH) and r0 also in Q DG_F_V (r0v, the result's
 * limit): the two divisions of the law by h0 and d = r0 h0 become multiplications (y / h0, and
 * r0 a / d = a / h0).
 * Scaling and overflow: d = r0 h0 in Q F_D, d0 = h0 d and y = x1 + h0 x2 in Q F_X, the square
 * root argument d^2 + 8 r0 |y| in Q 2F_D (int64, both terms < 2^62 in the design envelope,
 * saturated otherwise), a in Q F_D; y inv_h0 and a inv_h0 are products of two int32 (< 2^62)
 * requantised to Q F_D and Q F_V; the result is clamped to +/-r0, in Q F_V. */
static int32_t fhan_inv(int32_t x1, int32_t x2, int32_t r0, int32_t r0v, int32_t h0, int32_t inv_h0, uint32_t *fault)
{
    int32_t d;
    int32_t d0;
    int32_t y;
    int32_t a;
    int32_t v;
    if ((r0 <= 0) || (r0v < 0) || (h0 <= 0) || (inv_h0 <= 0)) {
        *fault = 1U;
        return 0;
    }
    d = dg_sat32(dg_requant(dg_mul32(r0, h0), DG_F_R0 + DG_F_T, DG_F_D));
    d0 = dg_sat32(dg_requant(dg_mul32(h0, d), DG_F_T + DG_F_D, DG_F_X));
    y = dg_sat32((int64_t)x1 + dg_requant(dg_mul32(h0, x2), DG_F_T + DG_F_D, DG_F_X));
    if (abs32(y) > d0) {
        /* 8 r0 |y| in Q 2F_D is r0 |y| in Q (2F_D + 3); 0 <= d < 2^31 (r0, h0 > 0), so d^2 <
         * 2^62, and r0 |y| < 2^62 (requant saturates at 2^62): their sum fits uint64, its root
         * a0 < 2^32 is at least d, and (a0 - d) / 2 < 2^31 */
        const uint64_t arg = (uint64_t)dg_mul32(d, d) +
                             (uint64_t)dg_requant(dg_mul32(r0, abs32(y)), DG_F_R0 + DG_F_X, 2U * DG_F_D + 3U);
        const int32_t half = (int32_t)((dg_isqrt64(arg) - (uint32_t)d) >> 1);
        a = sat_add(x2, (y > 0) ? half : -half);
    } else {
        a = sat_add(x2, dg_sat32(dg_requant(dg_mul32(y, inv_h0), DG_F_X + DG_F_IH, DG_F_D)));
    }
    if (abs32(a) > d) {
        return (a > 0) ? -r0v : r0v;
    }
    if (d == 0) {
        *fault = 1U;
        return 0;
    }
    /* -r0 a / d = -a / h0, within +/-r0 up to rounding (|a| <= d) */
    v = dg_sat32(-dg_requant(dg_mul32(a, inv_h0), DG_F_D + DG_F_IH, DG_F_V));
    return dg_clamp32(v, -r0v, r0v);
}

/* fhan of eq (24) from h0 alone: 1/h0 by one division (the observer passes it from the speed). */
int32_t dg_fhan_q(int32_t x1, int32_t x2, int32_t r0, int32_t h0, uint32_t *fault)
{
    /* 1/h0 in Q F_IH = 2^(F_IH + F_T) / h0, saturated for h0 too short for the format */
    const uint64_t num = (uint64_t)1U << (DG_F_IH + DG_F_T);
    int32_t inv = INT32_MAX;
    if (h0 <= 0) {
        *fault = 1U;
        return 0;
    }
    if ((uint32_t)(num >> 32) < (uint32_t)h0) {
        const uint32_t q = dg_udiv64_32(num, (uint32_t)h0);
        inv = (q > (uint32_t)INT32_MAX) ? INT32_MAX : (int32_t)q;
    }
    return fhan_inv(x1, x2, r0, dg_sat32(dg_requant((int64_t)r0, DG_F_R0, DG_F_V)), h0, inv, fault);
}

void dg_gov_init(dg_gov_t *g, uint8_t select, int32_t u_init_q, uint8_t closed)
{
    (void)memset(g, 0, sizeof(*g));
    g->select = (select <= DG_GOV_DOLMPC) ? select : DG_GOV_DOLMMPC;
    g->u_prev = u_init_q;
    g->u_prev2 = u_init_q;
    g->closed = 0U;
    g->first = 1U;
    g->cut = 0U;
    if (closed != 0U) {
        g->closed = 2U; /* enter closed loop at the first step, whatever the speed */
    }
}

/* B and C of eq (36) interpolated linearly in speed between the tables (held outside), Q F_B / F_C. */
static void interpolated_bc(int32_t x, int32_t *b, int32_t *c)
{
    uint32_t i = 0U;
    const dg_table_t *lo;
    const dg_table_t *hi;
    int64_t span;
    int64_t frac;
    if (x <= dg_tables[0].speed_x) {
        *b = dg_tables[0].b;
        *c = dg_tables[0].c;
        return;
    }
    while (((i + 1U) < DG_N_TABLES) && (x >= dg_tables[i + 1U].speed_x)) {
        i++;
    }
    if ((i + 1U) >= DG_N_TABLES) {
        *b = dg_tables[DG_N_TABLES - 1U].b;
        *c = dg_tables[DG_N_TABLES - 1U].c;
        return;
    }
    lo = &dg_tables[i];
    hi = &dg_tables[i + 1U];
    span = (int64_t)hi->speed_x - (int64_t)lo->speed_x;
    frac = (span > 0) ? ((((int64_t)x - (int64_t)lo->speed_x) * DG_ONE_Q30) / span) : 0; /* Q30, 0..1 */
    *b = dg_sat32((int64_t)lo->b + dg_shr_round(frac * ((int64_t)hi->b - (int64_t)lo->b), 30U));
    *c = dg_sat32((int64_t)lo->c + dg_shr_round(frac * ((int64_t)hi->c - (int64_t)lo->c), 30U));
}

/* Enter closed loop at speed x: the observer starts with z1 = x, z2 = 0 (paper IV-A). */
static void enter_closed_loop(dg_gov_t *g, int32_t x)
{
    uint32_t i;
    g->closed = 1U;
    g->first = 1U;
    g->z1 = x;
    g->z2 = 0;
    g->z2_prev = 0;
    g->e1 = 0;
    g->e1_prev = 0;
    g->h_prev = 0;
    g->x_prev = x;
    g->u_prev2 = g->u_prev;
    g->integ = g->u_prev; /* PID: bumpless, the integrator takes over the fuel so far */
    interpolated_bc(x, &g->b_cur, &g->c_cur);
    g->active = 0U;
    for (i = 0U; (i + 1U) < DG_N_TABLES; i++) {
        if (x >= dg_tables[i].switch_hi_x) {
            g->active = (uint8_t)(i + 1U);
        }
    }
}

/* The reference over the horizon, X_R(i) = ref + sign * min(i step, mag), i = 1..P: the present
 * ramp toward the target, step = |ramp| h per control step.
 * Scaling and overflow: ref and target are in 0 .. 2 x overspeed (checked), so mag < 2^31 and
 * every X_R(i) lies between them; ramp (Q F_X per s, >= 0: checked) * h (Q F_T) -> Q F_X in
 * int64, then capped at INT32_MAX (>= mag: every use of a longer step takes mag instead). */
typedef struct {
    uint32_t step;  /* ramp per control step, Q DG_F_X, <= INT32_MAX */
    uint32_t mag;   /* |target - ref|, Q DG_F_X */
    uint8_t down;   /* the target is below ref */
} dg_ramp_t;

static inline void ramp_of(const dg_gov_in_t *in, int32_t h_q, dg_ramp_t *r)
{
    const int32_t gap = in->target_x - in->ref_x; /* both in 0 .. ref_max (checked): fits int32 */
    r->down = (uint8_t)((gap < 0) ? 1U : 0U);
    r->mag = (gap < 0) ? (0U - (uint32_t)gap) : (uint32_t)gap;
    r->step = 0U; /* at the target every X_R(i) is the target, whatever the step */
    if (gap != 0) {
        r->step = dg_gov_ramp_step(in->ramp_x, h_q);
    }
}

/* X_R(i), i = 1..P (for DOLMPC, which rebuilds its matrices anyway). */
static void projected_reference(const dg_gov_in_t *in, int32_t h_q, int32_t xr[DG_P])
{
    uint32_t i;
    dg_ramp_t r;
    ramp_of(in, h_q, &r);
    for (i = 0U; i < DG_P; i++) {
        int64_t move = (int64_t)r.step * ((int64_t)i + 1);
        if (move > (int64_t)r.mag) {
            move = (int64_t)r.mag;
        }
        xr[i] = dg_sat32((int64_t)in->ref_x + ((r.down != 0U) ? -move : move));
    }
}

/* X_R(1), the next step's reference (PID). */
static int32_t next_reference(const dg_gov_in_t *in, int32_t h_q)
{
    dg_ramp_t r;
    int64_t move;
    ramp_of(in, h_q, &r);
    move = (int64_t)((r.step < r.mag) ? r.step : r.mag);
    return dg_sat32((int64_t)in->ref_x + ((r.down != 0U) ? -move : move));
}

/* Linear DO (eq 42): advance from k-1 to k with the fuel u that drove the model over the step,
 * the step h (Q F_T) and its reciprocal inv_h (1/s in Q (F_X + 2): x / 5, since x = 20 / h in
 * r/min for h in s), using the table active during that step. No division: 1/h(k-1) comes from
 * x(k-1) the same way, 1/h0 = inv_h / k_h.
 * Scaling and overflow: e2 = de1 * inv_h(k-1) (< 2^31 * 2^29) requantised to Q F_D and saturated;
 * c e2 and k_h h requantised in int64; v from fhan in Q F_V with the lambda term subtracted in
 * int64; z1 += h rate (Q F_T * Q F_D -> Q F_X) and z2 += h v (-> Q F_D), each narrowed with
 * saturation. */
static void observer_predict(dg_gov_t *g, int32_t u, int32_t h_q, int32_t inv_h)
{
    /* the model under the observer: the active table (DOLMMPC) or the scheduled B, C (DOLMPC) */
    int32_t mb = (g->select == DG_GOV_DOLMPC) ? g->b_cur : dg_tables[g->active].b;
    int32_t mc = (g->select == DG_GOV_DOLMPC) ? g->c_cur : dg_tables[g->active].c;
    int32_t e2 = 0;
    int32_t x2;
    int32_t h0;
    int32_t v;
    int64_t rate;
    uint32_t fault = 0U;
    if (g->h_prev > 0) { /* e2 ~ (e1(k) - e1(k-1)) / h(k-1), 1/h(k-1) = x(k-1) / 20 */
        const int32_t inv_h_prev = g->x_prev / 5; /* 1/s, Q (F_X + 2) */
        e2 = dg_sat32(dg_requant(dg_mul32(dg_sat32((int64_t)g->e1 - (int64_t)g->e1_prev), inv_h_prev),
                                 2U * DG_F_X + 2U, DG_F_D));
    }
    x2 = dg_sat32(dg_requant(dg_mul32(dg_cal.c, e2), DG_F_CD + DG_F_D, DG_F_D));
    h0 = dg_sat32(dg_requant(dg_mul32(dg_cal.k_h, h_q), DG_F_CD + DG_F_T, DG_F_T));
    /* 1/h0 = (1/h) / k_h */
    v = fhan_inv(g->e1, x2, dg_cal.r0, dg_cal.r0_v, h0,
                 dg_sat32(dg_requant(dg_mul32(inv_h, dg_cal.inv_k_h), DG_F_X + 2U + DG_F_IKH, DG_F_IH)), &fault);
    v = dg_sat32((int64_t)v - dg_requant(dg_mul32(dg_cal.lambda, e2), DG_F_LAM + DG_F_D, DG_F_V));
    rate = model_rate_bc(mb, mc, g->x_prev, u) + (int64_t)g->z2;
    g->z2_prev = g->z2;
    g->z1 = dg_sat32((int64_t)g->z1 + dg_requant(dg_mul32(h_q, dg_sat32(rate)), DG_F_T + DG_F_D, DG_F_X));
    g->z2 = dg_sat32((int64_t)g->z2 + dg_requant(dg_mul32(h_q, v), DG_F_T + DG_F_V, DG_F_D));
    g->h_prev = h_q;
    if (fault != 0U) {
        g->status |= DG_FAULT_ARITH;
    }
}

/* DOLMMPC first move (folded row), in Q F_U:
 * du = sum_i k_i (X_R(i) - x) - k_dx dx - k_dd dD - k_du du_prev.
 * The sum over the horizon is taken in closed form from the table's exact sums of k: with
 * D = ref - x and m_i = min(i step, mag), sum_i k_i (X_R(i) - x) = K_P D + sign sum_i k_i m_i,
 * and m_i = i step for the n first i (i step < mag), mag after, so sum_i k_i m_i =
 * step w_cum[n] + mag (k_cum[P] - k_cum[n]): the same integers as the loop over i, in O(1).
 * Scaling and overflow: sum |k| < 2^32 (codegen refuses more), |D| < 2^31, m_i <= mag < 2^31:
 * K_P D, step w_cum[n] (= sum_{i<=n} k_i i step, each i step < mag), mag (k_cum[P] - k_cum[n])
 * and the whole sum are below 2^63 in magnitude (two in-range int64 whose true sum is in range
 * do not overflow). That sum (Q F_K + F_X) and the three products of two int32 (each below
 * 2^62) are rounded to Q DG_F_MACC = F_U + 8, at least 17 bits below each of their formats (the
 * #error below), so each is below 2^46 and their sum below 2^48: no saturation before the one
 * rounding narrow to Q F_U. */
#define DG_F_MACC (DG_F_U + 8U)
#if ((DG_F_K + DG_F_X) < (DG_F_MACC + 17U)) || ((DG_F_KX + DG_F_X) < (DG_F_MACC + 17U)) || \
    ((DG_F_KDD + DG_F_D) < (DG_F_MACC + 17U)) || ((DG_F_KDU + DG_F_U) < (DG_F_MACC + 17U))
#error "dolmmpc_move needs the gain formats at least 17 bits above DG_F_U + 8"
#endif
static int32_t dolmmpc_move(const dg_table_t *t, const dg_gov_in_t *in, int32_t h_q, int32_t x, int32_t dx,
                            int32_t dd, int32_t du_prev)
{
    const int64_t k_p = t->k_cum[DG_P];
    int64_t ramp_sum = 0; /* sum_i k_i m_i, signed toward the target; 0 at the target */
    int64_t acc;
    if (in->target_x != in->ref_x) {
        dg_ramp_t r;
        ramp_of(in, h_q, &r);
        if (r.step != 0U) {
            uint32_t n = 0U;
            if (r.step < r.mag) {
                n = (r.mag - 1U) / r.step; /* 0 < step < mag < 2^31 */
                n = (n < DG_P) ? n : DG_P;
            }
            ramp_sum = ((int64_t)r.step * t->w_cum[n]) + ((int64_t)r.mag * (k_p - t->k_cum[n]));
            ramp_sum = (r.down != 0U) ? -ramp_sum : ramp_sum;
        }
    }
    acc = dg_shr_round((k_p * ((int64_t)in->ref_x - (int64_t)x)) + ramp_sum, (DG_F_K + DG_F_X) - DG_F_MACC);
    acc -= dg_shr_round(dg_mul32(t->k_dx, dx), (DG_F_KX + DG_F_X) - DG_F_MACC);
    acc -= dg_shr_round(dg_mul32(t->k_dd, dd), (DG_F_KDD + DG_F_D) - DG_F_MACC);
    acc -= dg_shr_round(dg_mul32(t->k_du, du_prev), (DG_F_KDU + DG_F_U) - DG_F_MACC);
    return dg_sat32(dg_shr_round(acc, DG_F_MACC - DG_F_U));
}

/* DOLMPC first move: the prediction matrices of eq (44) rebuilt from h(k) and the scheduled
 * B, C, then the m x m normal equations of (47) solved by Gaussian elimination. Only the ratio
 * of the weights matters: (S_u' S_u + (gamma_u/gamma_y)^2 I) du = S_u' E_p.
 * Scaling and overflow: a = 1 + B h and the power sums in Q30 (a in (0, 1], sums <= p + 1);
 * S_x, S_d, S_u in Q20 (< 2^25); the prediction error in Q F_X, saturated to int32; the Hessian
 * and the gradient in Q20 (products < 2^57, sums < 2^61); elimination and back substitution in
 * int64 with one division per row; the move in Q F_U. */
static int32_t dolmpc_move(int32_t b, int32_t c, int32_t h_q, const int32_t xr[DG_P], int32_t x, int32_t dx,
                           int32_t dd, int32_t du_prev, uint32_t *fault)
{
    int64_t cum[DG_P + 1U]; /* sum_{j=0..i} a^j, Q30 */
    int64_t d[DG_P];        /* D_1 .. D_p, Q20 */
    int64_t ep[DG_P];       /* prediction error, Q F_X */
    int64_t hs[DG_M][DG_M]; /* Hessian, Q20 */
    int64_t gr[DG_M];       /* gradient, then the solution, Q20 */
    int64_t a = DG_ONE_Q30 + dg_requant(dg_mul32(b, h_q), DG_F_B + DG_F_T, 30U);
    int64_t ch = dg_requant(dg_mul32(c, h_q), DG_F_C + DG_F_T, 30U);
    int64_t h20 = dg_requant((int64_t)h_q, DG_F_T, 20U);
    int64_t pw = DG_ONE_Q30;
    uint32_t i;
    uint32_t l;
    uint32_t k;
    if ((a <= 0) || (a > DG_ONE_Q30)) {
        *fault = 1U; /* outside the stable models the design allows */
        return 0;
    }
    cum[0] = pw;
    for (i = 1U; i <= DG_P; i++) {
        pw = dg_shr_round(pw * a, 30U);
        cum[i] = cum[i - 1U] + pw;
    }
    for (i = 0U; i < DG_P; i++) {
        int64_t s_x = dg_shr_round(cum[i + 1U] - DG_ONE_Q30, 10U); /* Q20 */
        int64_t s_d = dg_shr_round(h20 * cum[i], 30U);                        /* Q20 */
        int64_t e = (int64_t)xr[i] - (int64_t)x;
        d[i] = dg_shr_round(dg_shr_round(ch * cum[i], 30U), 10U);             /* Q20 */
        e -= dg_shr_round(s_x * (int64_t)dx, 20U);
        e -= dg_requant(s_d * (int64_t)dd, 20U + DG_F_D, DG_F_X);
        if (dg_cal.delay != 0U) {
            e -= dg_requant(d[i] * (int64_t)du_prev, 20U + DG_F_U, DG_F_X);
        }
        ep[i] = (int64_t)dg_sat32(e);
    }
    for (l = 0U; l < DG_M; l++) {
        gr[l] = 0;
        for (k = 0U; k < DG_M; k++) {
            hs[l][k] = (l == k) ? (int64_t)dg_cal.gu2_q20 : 0;
        }
    }
    for (i = 0U; i < DG_P; i++) {
        int64_t su[DG_M];
        for (l = 0U; l < DG_M; l++) {
            uint32_t lag = l + (uint32_t)dg_cal.delay;
            su[l] = (i >= lag) ? d[i - lag] : 0; /* S_u[i][l], Q20 */
        }
        for (l = 0U; l < DG_M; l++) {
            gr[l] += dg_shr_round(su[l] * ep[i], DG_F_X);
            for (k = 0U; k < DG_M; k++) {
                hs[l][k] += dg_shr_round(su[l] * su[k], 20U);
            }
        }
    }
    /* Gaussian elimination (symmetric positive definite: no pivoting needed) */
    for (k = 0U; k < DG_M; k++) {
        if (hs[k][k] <= 0) {
            *fault = 1U;
            return 0;
        }
        for (l = k + 1U; l < DG_M; l++) {
            int64_t f = (hs[l][k] * DG_ONE_Q20) / hs[k][k]; /* Q20 */
            for (i = k; i < DG_M; i++) {
                hs[l][i] -= dg_shr_round(f * hs[k][i], 20U);
            }
            gr[l] -= dg_shr_round(f * gr[k], 20U);
        }
    }
    for (i = 0U; i < DG_M; i++) { /* back substitution, from the last row up */
        int64_t s;
        l = (DG_M - 1U) - i;
        s = gr[l];
        for (k = l + 1U; k < DG_M; k++) {
            s -= dg_shr_round(hs[l][k] * gr[k], 20U);
        }
        if (hs[l][l] <= 0) {
            *fault = 1U;
            return 0;
        }
        gr[l] = dg_shl_sat(s, 20U) / hs[l][l]; /* the move, Q20 */
    }
    return dg_sat32(dg_requant(gr[0], 20U, DG_F_U));
}

/* PI baseline (the SIMC tuning has no D term): e = X_R(1) - x; I += kp/Ti h e; back-calculation
 * at the limits.
 * Scaling and overflow: ki e (Q F_KI * Q F_X -> Q F_U, mg/s), times h (Q F_T) -> Q F_U; kp e
 * (Q F_KP * Q F_X -> Q F_U); sums saturated to int32. */
static int32_t pid_move(dg_gov_t *g, int32_t e, int32_t h_q, int32_t u_lmt)
{
    /* ki e in mg/s kept in int64 (|ki e| < 2^34 in Q F_U), times h (< 2^28): below 2^62 */
    int64_t ki_e = dg_requant(dg_mul32(dg_cal.pid_ki, e), DG_F_KI + DG_F_X, DG_F_U);
    int32_t integ = sat_add(g->integ, dg_sat32(dg_requant(ki_e * (int64_t)h_q, DG_F_U + DG_F_T, DG_F_U)));
    int32_t p = dg_sat32(dg_requant(dg_mul32(dg_cal.pid_kp, e), DG_F_KP + DG_F_X, DG_F_U));
    int32_t u = sat_add(p, integ);
    if (u > u_lmt) {
        integ = dg_sat32((int64_t)integ - ((int64_t)u - (int64_t)u_lmt));
    } else if (u < 0) {
        integ = dg_sat32((int64_t)integ - (int64_t)u);
    } else {
        /* inside the limits: the integrator keeps its value */
    }
    g->integ = integ;
    return u;
}

void dg_gov_step(dg_gov_t *g, const dg_gov_in_t *in_raw, dg_gov_out_t *out)
{
    const dg_gov_in_t *in = in_raw; /* the inputs used: in_raw, or a clamped copy of it */
    int32_t x;
    int32_t h_q;
    int32_t u_lmt;
    int32_t u_cmd;
    int64_t smoke;

    dg_gov_in_t inp;
    const int32_t ref_max = dg_sat32(2 * (int64_t)dg_cal.overspeed_x);

    /* references outside 0 .. 2 x the overspeed limit, or a negative ramp, are implausible:
     * flagged, and a clamped copy is used */
    if ((in->ref_x < 0) || (in->ref_x > ref_max) || (in->target_x < 0) || (in->target_x > ref_max) ||
        (in->ramp_x < 0) || (in->ramp_x > ref_max)) {
        g->status |= DG_FAULT_BAD_INPUT;
        inp = *in;
        inp.ref_x = dg_clamp32(inp.ref_x, 0, ref_max);
        inp.target_x = dg_clamp32(inp.target_x, 0, ref_max);
        inp.ramp_x = dg_clamp32(inp.ramp_x, 0, ref_max);
        in = &inp;
    }
    if (g->active >= DG_N_TABLES) {
        g->active = 0U; /* corrupted state: back to a valid table */
        g->status |= DG_FAULT_ARITH;
    }
    if ((in->h_us < DG_H_MIN_US) || ((g->closed != 0U) && (in->h_us > dg_cal.h_max_us))) {
        /* no valid step time: faster than the speed format holds, or (in closed loop, or about
         * to enter it on a warm start) slower than the slowest step the observer's and the PI
         * integrator's time formats hold: no fuel */
        g->status |= DG_FAULT_BAD_INPUT;
        out->x = 0;
        out->u_cmd = 0;
        out->u = 0;
        out->u_lmt = 0;
        out->z1 = 0;
        out->z2 = 0;
        out->mode = DG_MODE_STOPPED;
        out->table = g->active;
        g->u_prev2 = g->u_prev;
        g->u_prev = 0;
        return;
    }
    x = speed_x(in->h_us);
    h_q = dg_gov_time_q(in->h_us);
    /* u_lmt: the smoke limit from boost (mg per Pa * Pa) and u_max; smoke_pa < 2^31 and boost <
     * 2^32 keep the product below 2^63 */
    smoke = dg_requant((int64_t)dg_cal.smoke_pa * (int64_t)in->boost_pa, DG_F_SMP, DG_F_U);
    u_lmt = (smoke < (int64_t)dg_cal.u_max) ? (int32_t)smoke : dg_cal.u_max;
    out->x = x;
    out->u_lmt = u_lmt;

    if (g->closed == 2U) {
        enter_closed_loop(g, x);
    } else if ((g->closed == 0U) && (x >= dg_cal.closed_loop_x)) {
        enter_closed_loop(g, x);
    } else {
        /* cranking or already closed */
    }
    if (g->closed == 0U) {
        u_cmd = dg_cal.cranking_u;
        out->mode = DG_MODE_CRANKING;
    } else {
        int32_t dx;
        int32_t dd;
        int32_t du_prev;
        int32_t u_model = (dg_cal.delay != 0U) ? g->u_prev2 : g->u_prev;
        if ((g->first == 0U) && (g->select != DG_GOV_PID)) {
            observer_predict(g, u_model, h_q, x / 5); /* 1/h(k) = x(k) / 20: in 1/s, Q (F_X + 2) */
        }
        g->first = 0U;
        /* correct: e1 = z1 - x; the disturbance increment since the last step */
        g->e1_prev = g->e1;
        g->e1 = dg_sat32((int64_t)g->z1 - (int64_t)x);
        dd = dg_sat32((int64_t)g->z2 - (int64_t)g->z2_prev);
        dd = dg_sat32(dg_requant(dg_mul32(dg_cal.eta, dd), DG_F_ETA + DG_F_D, DG_F_D));
        dx = dg_sat32((int64_t)x - (int64_t)g->x_prev);
        du_prev = dg_sat32((int64_t)g->u_prev - (int64_t)g->u_prev2);
        if (g->select == DG_GOV_DOLMMPC) {
            uint32_t idx = 0U;
            while (((idx + 1U) < DG_N_TABLES) && (x >= dg_tables[idx].switch_hi_x)) {
                idx++;
            }
            if (idx != (uint32_t)g->active) {
                /* bumpless switch: keep model rate + estimate across the tables; B and C enter
                 * the rate linearly, so one rate of their differences (int32: codegen keeps every
                 * |B|, |C| below 2^30 in its format) */
                const int64_t delta = model_rate_bc(dg_tables[g->active].b - dg_tables[idx].b,
                                                    dg_tables[g->active].c - dg_tables[idx].c, x, u_model);
                g->z2 = dg_sat32((int64_t)g->z2 + delta);
                g->z2_prev = dg_sat32((int64_t)g->z2_prev + delta);
                g->active = (uint8_t)idx;
            }
            u_cmd = sat_add(g->u_prev, dolmmpc_move(&dg_tables[idx], in, h_q, x, dx, dd, du_prev));
        } else if (g->select == DG_GOV_DOLMPC) {
            int32_t bn;
            int32_t cn;
            uint32_t fault = 0U;
            int64_t delta;
            int32_t xr[DG_P];
            projected_reference(in, h_q, xr);
            interpolated_bc(x, &bn, &cn);
            delta = model_rate_bc(g->b_cur, g->c_cur, x, u_model) - model_rate_bc(bn, cn, x, u_model);
            g->z2 = dg_sat32((int64_t)g->z2 + delta);
            g->z2_prev = dg_sat32((int64_t)g->z2_prev + delta);
            g->b_cur = bn;
            g->c_cur = cn;
            u_cmd = sat_add(g->u_prev, dolmpc_move(bn, cn, h_q, xr, x, dx, dd, du_prev, &fault));
            if (fault != 0U) {
                g->status |= DG_FAULT_ARITH;
            }
        } else {
            u_cmd = pid_move(g, dg_sat32((int64_t)next_reference(in, h_q) - (int64_t)x), h_q, u_lmt);
        }
        out->mode = DG_MODE_CLOSED;
    }
    /* overspeed protection with hysteresis */
    if (x > dg_cal.overspeed_x) {
        g->cut = 1U;
        g->status |= DG_FAULT_OVERSPEED;
    } else if (x < dg_cal.resume_x) {
        g->cut = 0U;
    } else {
        /* in the hysteresis band: keep the state */
    }
    out->u_cmd = u_cmd;
    out->u = (g->cut != 0U) ? 0 : dg_clamp32(u_cmd, 0, u_lmt);
    if (g->cut != 0U) {
        out->mode = DG_MODE_OVERSPEED;
    }
    g->x_prev = x;
    g->u_prev2 = g->u_prev;
    g->u_prev = out->u;
    out->z1 = g->z1;
    out->z2 = g->z2;
    out->table = g->active;
}
