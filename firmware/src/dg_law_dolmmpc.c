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
    return sat_add(g->u_prev, dolmmpc_move(&dg_tables[idx], s->in, s->h_q, s->x, s->dx, s->dd, s->du_prev));
}
