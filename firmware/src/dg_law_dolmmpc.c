/* dieselgov firmware: the DOLMMPC law (Fig. 6, eq 47 folded into one gain row per reference speed),
 * see dg_law_dolmmpc.h. */
#include <stdint.h>

#include "dg_fixed.h"
#include "dg_gov.h"
#include "dg_gov_int.h"
#include "dg_law.h"
#include "dg_law_dolmmpc.h"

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
        ramp_of(s->in, s->h_q, &r);
        first = ((uint64_t)r.step < (uint64_t)r.mag) ? (int64_t)r.step : (int64_t)r.mag;
        last = (((uint64_t)r.step * DG_P) < (uint64_t)r.mag) ? ((int64_t)r.step * DG_P) : (int64_t)r.mag;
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
    return (w > ((int64_t)1 << DG_F_W)) ? (int32_t)((int64_t)1 << DG_F_W) : (int32_t)w;
}
#endif

int32_t dg_law_dolmmpc_step(dg_gov_t *g, const dg_law_in_t *s)
{
    const uint32_t idx = table_at(s->x);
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
         * (<= 2^30) below 2^62, rounded from Q (F_U + 30) to Q F_U */
        const int32_t w = blend_share(g, s);
        const int64_t du_s = dolmmpc_move(&dg_tables_steady[idx], s->in, s->h_q, s->x, s->dx, s->dd, s->du_prev);
        const int64_t du_t = dolmmpc_move(&dg_tables_transient[idx], s->in, s->h_q, s->x, s->dx, s->dd, s->du_prev);
        return sat_add(g->u_prev, dg_sat32(du_s + dg_shr_round((int64_t)w * (du_t - du_s), DG_F_W)));
    }
#else
    return sat_add(g->u_prev, dolmmpc_move(&dg_tables[idx], s->in, s->h_q, s->x, s->dx, s->dd, s->du_prev));
#endif
}
