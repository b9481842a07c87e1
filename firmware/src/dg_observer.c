/* dieselgov firmware: the governor's linear disturbance observer (eq 42) with fhan (eq 24), see
 * dg_observer.h. */
#include <stdint.h>

#include "dg_fixed.h"
#include "dg_gov.h"
#include "dg_gov_int.h"
#include "dg_fhan.h"
#include "dg_law.h"
#include "dg_observer.h"
#include "dg_status.h"

/* Linear DO (eq 42): advance from k-1 to k with the fuel u that drove the model over the step,
 * the step h (Q F_T) and its reciprocal inv_h (1/s in Q (F_X + 2): x / 5, since x = 20 / h in
 * r/min for h in s), using the table active during that step. No division: 1/h(k-1) comes from
 * x(k-1) the same way, 1/h0 = inv_h / k_h.
 * Scaling and overflow: e2 = de1 * inv_h(k-1) (< 2^31 * 2^29) requantised to Q F_D and saturated;
 * c e2 and k_h h requantised in int64; v from fhan in Q F_V with the lambda term subtracted in
 * int64; z1 += h rate (Q F_T * Q F_D -> Q F_X) and z2 += h v (-> Q F_D), each narrowed with
 * saturation. */
void dg_observer_predict(dg_gov_t *g, uint8_t model, int32_t u, int32_t h_q, int32_t inv_h)
{
    /* the model under the observer: the active table (DOLMMPC) or the scheduled B, C (DOLMPC) */
    int32_t mb = (model == DG_LAW_OBSERVER_SCHEDULED) ? g->b_cur : dg_tables[g->active].b;
    int32_t mc = (model == DG_LAW_OBSERVER_SCHEDULED) ? g->c_cur : dg_tables[g->active].c;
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
