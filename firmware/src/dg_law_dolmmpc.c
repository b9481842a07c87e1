/* dieselgov firmware: the DOLMMPC law (Fig. 6, eq 47 folded into one gain row per reference speed),
 * see dg_law_dolmmpc.h. */
#include <stdint.h>

#include "dg_fixed.h"
#include "dg_gov.h"
#include "dg_gov_int.h"
#include "dg_law.h"
#include "dg_law_dolmmpc.h"
#include "dg_status.h"

/* DOLMMPC first move (folded row), in Q F_U:
 * du = sum_i k_i (X_R(i) - x) - k_dx dx - k_dd dD - k_du du_prev.
 * The sum over the horizon in closed form from the table's exact sums of k (k_cum, w_cum): the same
 * integers as the loop over i, in O(1).
 * Scaling and overflow: the sum below 2^63, each term rounded to Q DG_F_MACC = F_U + 8 below 2^46,
 * no saturation before the one rounding narrow to Q F_U (the #error below holds the formats to it):
 * firmware/README.md, Proofs, P6. */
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

/* The table in force at speed x: the first whose switch_hi_x is above x (the last above them all). */
static uint32_t table_at(int32_t x)
{
    uint32_t idx = 0U;
    while (((idx + 1U) < DG_N_TABLES) && (x >= dg_tables[idx].switch_hi_x)) {
        idx++;
    }
    return idx;
}

#if defined(DG_DOLMMPC_SCHED)
/* The scheduled weights' transient share (controllers/predictive.py, WeightBlend): the speed error
 * e = max(|X_R(1) - x|, |X_R(p) - x|) held at its peak in g->held_e and released by DG_BLEND_RATE_X h
 * per step, w = min(1, held_e / blend_error_rpm) in Q DG_F_W.
 * Scaling and overflow: X_R(i) - x from int32 speeds and a ramp offset below 2^31 in int64; the
 * release DG_BLEND_RATE_X (Q F_X, < 2^31) x h (Q F_T, < 2^31) below 2^62, rounded to Q F_X; held_e
 * saturated into 0 .. INT32_MAX; held_e x DG_BLEND_INV_E below 2^62, rounded to Q F_W and clamped to
 * 1 (2^F_W): w in 0 .. 2^30. */
#if ((DG_F_X + DG_F_IBL) < DG_F_W) || (DG_F_W != 30U)
#error "blend_share needs Q30 shares and DG_F_X + DG_F_IBL >= 30"
#endif
static int64_t abs64(int64_t v)
{
    return (v < 0) ? -v : v;
}

static int32_t blend_share(dg_gov_t *g, const dg_law_in_t *s)
{
    int64_t first = 0; /* X_R(1) - ref and X_R(p) - ref, toward the target */
    int64_t last = 0;
    int64_t e;
    int64_t held;
    int64_t w;
    if (s->in->target_x != s->in->ref_x) {
        dg_ramp_t r;
        uint64_t span;
        ramp_of(s->in, s->h_q, &r);
        first = ((uint64_t)r.step < (uint64_t)r.mag) ? (int64_t)r.step : (int64_t)r.mag;
        span = (uint64_t)r.step * DG_P; /* below 2^38 */
        last = (span < (uint64_t)r.mag) ? (int64_t)span : (int64_t)r.mag;
        if (r.down != 0U) {
            first = -first;
            last = -last;
        }
    }
    e = abs64(((int64_t)s->in->ref_x + first) - (int64_t)s->x);
    {
        const int64_t e_last = abs64(((int64_t)s->in->ref_x + last) - (int64_t)s->x);
        e = (e_last > e) ? e_last : e;
    }
    held = (int64_t)g->held_e - dg_shr_round((int64_t)DG_BLEND_RATE_X * (int64_t)s->h_q, DG_F_T);
    held = (e > held) ? e : held;
    held = (held > (int64_t)INT32_MAX) ? (int64_t)INT32_MAX : held;
    g->held_e = (int32_t)held;
    w = dg_shr_round(held * (int64_t)DG_BLEND_INV_E, (DG_F_X + DG_F_IBL) - DG_F_W);
    return (w > DG_ONE_Q30) ? (int32_t)DG_ONE_Q30 : (int32_t)w; /* DG_F_W is 30 (the #error above) */
}
#endif

#if defined(DG_DOLMMPC_OSC)
/* The wave oscillator (controllers/predictive.py, HarmonicPredictor; option a without the ramp): the
 * one-step disturbance d = dx / h - (B x(k-1) + C u_model) of the table in force over the step, the
 * estimator xi <- F xi + K (d - mean - (F xi)_c) with F the turn by theta of (c, s) in the table's and
 * the period bin's constants, then the zero-crossing period tracker (upward crossings of c with the
 * hysteresis mag / 4; an interval in range and within a quarter of the last one makes a wave, the
 * period their running mean, rounded to the grid's bin). The first closed-loop step only arms it, the
 * second takes d as the mean (as the float law).
 * Scaling and overflow (firmware/README.md, Proofs, P6b): dx (Q F_X) times 1/h = x / 5 (Q F_X + 2) is an
 * int32 product below 2^62, requantised to Q F_D, less the model rate (int64), saturated into
 * +/-DG_OSC_D_LIM (D's proven range; DG_FAULT_ARITH when it had to) and requantised to Q F_OSC; the
 * turn's products (Q F_TURN x Q F_OSC, each below 2^61) summed below 2^62 and rounded to Q F_OSC; the
 * innovation and each corrected state formed in int64 and saturated to int32 (DG_FAULT_ARITH when
 * they had to: for a fixed bin the states stay within l1 x DG_OSC_D_LIM, codegen's format bound);
 * gain (Q F_KO, |K| < 1) x innovation (int32) below 2^62; |c| - mag of two non-negative int32 fits
 * int32, times DG_OSC_MAG_RATE (Q30) below 2^62; 4 c and mag compared in int64; the time since the
 * last crossing in whole us saturated at UINT32_MAX; the period's running mean of two values below
 * 2^32 (DG_OSC_PERIOD_MAX_US << DG_F_P < 2^32, codegen) in uint64, halved. */
#if ((DG_F_D < DG_F_OSC) || (DG_F_TURN != 30U) || (DG_F_KO > 30U))
#error "the wave oscillator needs DG_F_OSC <= DG_F_D, Q30 turns and gains"
#endif
static int32_t sat_flag(dg_gov_t *g, int64_t v)
{
    const int32_t r = dg_sat32(v);
    if ((int64_t)r != v) {
        g->status |= DG_FAULT_ARITH;
    }
    return r;
}

static void osc_track(dg_osc_t *o, int32_t c)
{
    const int32_t ac = abs32(c);
    o->mag = dg_sat32((int64_t)o->mag + dg_shr_round(dg_mul32(ac - o->mag, DG_OSC_MAG_RATE), DG_F_TURN));
    if (((int64_t)c * 4) < -(int64_t)o->mag) {
        o->armed = 1U;
    } else if ((((int64_t)c * 4) > (int64_t)o->mag) && (o->armed != 0U)) {
        o->armed = 0U;
        if (o->have_up != 0U) {
            const uint32_t iv = o->since_up_us;
            if ((iv >= DG_OSC_PERIOD_MIN_US) && (iv <= DG_OSC_PERIOD_MAX_US)) {
                const uint32_t prev = o->last_interval_us;
                const uint32_t gap = (iv > prev) ? (iv - prev) : (prev - iv);
                o->last_interval_us = iv;
                if ((prev != 0U) && (((uint64_t)gap * 4U) <= (uint64_t)prev)) {
                    const uint64_t base = (o->valid != 0U) ? (uint64_t)o->period_q : ((uint64_t)prev << DG_F_P);
                    uint32_t b = 0U;
                    o->period_q = (uint32_t)((base + ((uint64_t)iv << DG_F_P)) >> 1U);
                    o->valid = 1U;
                    while ((b < (DG_OSC_BINS - 1U)) && (o->period_q >= dg_osc_edges[b])) {
                        b++;
                    }
                    o->bin = (uint8_t)b;
                } else {
                    o->valid = 0U;
                }
            } else {
                o->last_interval_us = 0U;
                o->valid = 0U;
            }
        }
        o->have_up = 1U;
        o->since_up_us = 0U;
    } else {
        /* within the hysteresis, or above it without having been below: no crossing */
    }
}

static void osc_hold(dg_osc_t *o)
{
    o->valid = 0U;
    o->have_up = 0U;
    o->last_interval_us = 0U;
    o->armed = 0U;
}

static void osc_update(dg_gov_t *g, const dg_law_in_t *s)
{
    dg_osc_t *o = &g->osc;
    const dg_table_t *t = &dg_tables[g->active];
    const dg_osc_bin_t *bn;
    int64_t d;
    int64_t c1;
    int64_t s1;
    int32_t innov;
    if (o->phase == 0U) { /* the first closed-loop step: the float law's estimator starts at the next */
        o->phase = 1U;
        return;
    }
    d = dg_requant(dg_mul32(s->dx, s->x / 5), (2U * DG_F_X) + 2U, DG_F_D) -
        model_rate_bc(t->b, t->c, g->x_prev, s->u_model);
    if ((d > DG_OSC_D_LIM) || (d < -(int64_t)DG_OSC_D_LIM)) {
        d = (d > 0) ? DG_OSC_D_LIM : -(int64_t)DG_OSC_D_LIM;
        g->status |= DG_FAULT_ARITH;
    }
    d = dg_shr_round(d, DG_F_D - DG_F_OSC);
    if (o->phase == 1U) {
        o->xi[0] = (int32_t)d; /* |d| <= DG_OSC_D_LIM: within the state's bound */
        o->phase = 2U;
        return;
    }
    if (o->bin >= DG_OSC_BINS) { /* a corrupted state */
        o->bin = (uint8_t)(DG_OSC_BINS / 2U);
        g->status |= DG_FAULT_ARITH;
    }
    bn = &dg_osc_bins[g->active][o->bin];
    c1 = dg_shr_round(dg_mul32(bn->cos_t, o->xi[1]) - dg_mul32(bn->sin_t, o->xi[2]), DG_F_TURN);
    s1 = dg_shr_round(dg_mul32(bn->sin_t, o->xi[1]) + dg_mul32(bn->cos_t, o->xi[2]), DG_F_TURN);
    innov = sat_flag(g, (d - (int64_t)o->xi[0]) - c1);
    o->xi[0] = sat_flag(g, (int64_t)o->xi[0] + dg_shr_round(dg_mul32(bn->gain[0], innov), DG_F_KO));
    o->xi[1] = sat_flag(g, c1 + dg_shr_round(dg_mul32(bn->gain[1], innov), DG_F_KO));
    o->xi[2] = sat_flag(g, s1 + dg_shr_round(dg_mul32(bn->gain[2], innov), DG_F_KO));
    o->since_up_us = ((UINT32_MAX - o->since_up_us) < s->in->h_us) ? UINT32_MAX : (o->since_up_us + s->in->h_us);
    osc_track(o, o->xi[1]);
}

/* The wave's share of row r's first move, w_c c + w_s s of table idx at the tracked bin, Q F_U.
 * Scaling and overflow: each product of two int32 below 2^62, their sum below 2^63, rounded from
 * Q (F_KW + F_OSC) to Q F_U (the #error below) and saturated. */
#if ((DG_F_KW + DG_F_OSC) < DG_F_U)
#error "the wave's move needs DG_F_KW + DG_F_OSC >= DG_F_U"
#endif
static int64_t osc_move(const dg_osc_t *o, uint32_t idx, uint32_t r)
{
    const int32_t *w = dg_osc_bins[idx][o->bin].wave[r];
    return (int64_t)dg_sat32(dg_shr_round(dg_mul32(w[0], o->xi[1]) + dg_mul32(w[1], o->xi[2]),
                                          (DG_F_KW + DG_F_OSC) - DG_F_U));
}

/* X_R(1) != X_R(p): the reference moves over the horizon (a ramp that does not reach the target in
 * one step), as the float law's x_ref[-1] != x_ref[0] */
static uint8_t reference_moves(const dg_law_in_t *s)
{
    dg_ramp_t r;
    if (s->in->target_x == s->in->ref_x) {
        return 0U;
    }
    ramp_of(s->in, s->h_q, &r);
    return ((r.step != 0U) && (r.step < r.mag)) ? 1U : 0U;
}
#endif

int32_t dg_law_dolmmpc_step(dg_gov_t *g, const dg_law_in_t *s)
{
    const uint32_t idx = table_at(s->x);
#if defined(DG_DOLMMPC_OSC)
    /* the wave oscillator on the step just finished (the table in force over it), forgetting the wave
     * while the reference moves */
    osc_update(g, s);
    if (reference_moves(s) != 0U) {
        osc_hold(&g->osc);
    }
#endif
    if (idx != (uint32_t)g->active) {
        /* bumpless switch: keep model rate + estimate across the tables; B and C enter the rate
         * linearly, so one rate of their differences (int32: codegen keeps every |B|, |C| below 2^30
         * in its format) */
        const int64_t delta = model_rate_bc(dg_tables[g->active].b - dg_tables[idx].b,
                                            dg_tables[g->active].c - dg_tables[idx].c, s->x, s->u_model);
        g->z2 = dg_sat32((int64_t)g->z2 + delta);
        g->z2_prev = dg_sat32((int64_t)g->z2_prev + delta);
        g->active = (uint8_t)idx;
    }
#if defined(DG_DOLMMPC_SCHED)
    {
        /* the two rows' moves blended: du_s + w (du_t - du_s), the difference below 2^32, times w
         * (<= 2^30) below 2^62, rounded from Q (F_U + 30) to Q F_U; with a wave each move less its
         * wave term (each below 2^31: their difference below 2^33) and w at least DG_OSC_WAVE_SHARE */
        int32_t w = blend_share(g, s);
        int64_t du_s = dolmmpc_move(&dg_tables_steady[idx], s->in, s->h_q, s->x, s->dx, s->dd, s->du_prev);
        int64_t du_t = dolmmpc_move(&dg_tables_transient[idx], s->in, s->h_q, s->x, s->dx, s->dd, s->du_prev);
#if defined(DG_DOLMMPC_OSC)
        if (g->osc.valid != 0U) {
            w = (w < DG_OSC_WAVE_SHARE) ? DG_OSC_WAVE_SHARE : w;
            du_s -= osc_move(&g->osc, idx, 0U);
            du_t -= osc_move(&g->osc, idx, 1U);
        }
#endif
        return sat_add(g->u_prev, dg_sat32(du_s + dg_shr_round((int64_t)w * (du_t - du_s), DG_F_W)));
    }
#elif defined(DG_DOLMMPC_OSC)
    {
        int64_t du = dolmmpc_move(&dg_tables[idx], s->in, s->h_q, s->x, s->dx, s->dd, s->du_prev);
        if (g->osc.valid != 0U) {
            du -= osc_move(&g->osc, idx, 0U); /* both int32: below 2^32 */
        }
        return sat_add(g->u_prev, dg_sat32(du));
    }
#else
    return sat_add(g->u_prev, dolmmpc_move(&dg_tables[idx], s->in, s->h_q, s->x, s->dx, s->dd, s->du_prev));
#endif
}
