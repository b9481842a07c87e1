/* dieselgov firmware: the PID with a gain window (PID-W), a governor law (dg_law.h).
 *
 * PID-GS's rule (dg_law_pid.c) on its own gain sets dg_pidw_sched[] (generated from the design's
 * pid_window_schedule, formats DG_F_KPW, DG_F_KIW and slopes DG_F_KPWS, DG_F_KIWS), acting on the shaped
 * error e_w of controllers/pid_window.py: e_w = e inside the window |e| <= w, e + sign(e) (g - 1)(|e| - w)
 * outside it (= sign(e) (w + g (|e| - w)); continuous at |e| = w). The P and I actions act on e_w (the
 * firmware's PIs have no D term: codegen refuses a schedule with one). */
#include <stdint.h>

#include "dg_fixed.h"
#include "dg_gov.h"
#include "dg_gov_int.h"
#include "dg_law.h"
#include "dg_law_pid_w.h"

#if (DG_F_EW > DG_F_X)
#error "the PID-W shaped error's format must not be finer than the speed's (codegen chooses it from g x its bound)"
#endif
#if (DG_F_KPWS + DG_F_X < DG_F_KPW) || (DG_F_KIWS + DG_F_X < DG_F_KIW)
#error "the PID-W slope formats must hold at least the gains' fractional bits"
#endif

/* The shaped error.
 * Scaling and overflow: e in Q F_X, |e| <= the speed format's bound B_X = 3600 r/min (r and x both in
 * 0 .. B_X: the task checks them), moved to Q F_EW by a rounding right shift of F_X - F_EW >= 0 bits
 * (none at g = 1, where codegen makes EW the speed's format: e_w = e bit for bit inside and outside).
 * Inside the window (|e| <= w, w = DG_PIDW_WINDOW_X > 0 in Q F_EW) e_w = e. Outside, excess = |e| - w
 * in 0 .. 2^31 (int32), (g - 1) excess with g - 1 = DG_PIDW_GAIN_M1 <= 7 in Q F_GW: the product is below
 * 7 x 2^31 x 2^F_GW < 2^62, requantised to Q F_EW; e_w = e +/- that in int64. The bound:
 * |e_w| = w + g (|e| - w) <= g |e| <= g B_X, which is the bound codegen chose F_EW from with a guard
 * bit (|e_w| < 2^30 LSB: 7 200 r/min at g = 2 in Q17), so the final dg_sat32 never acts on a checked
 * input; an e beyond B_X (not possible from the task) would saturate, never wrap. */
static int32_t shaped_error(int32_t e)
{
    const int64_t e_q = dg_requant((int64_t)e, DG_F_X, DG_F_EW);
    const int64_t mag = (e_q < 0) ? -e_q : e_q;
    int64_t add;
    if (mag <= (int64_t)DG_PIDW_WINDOW_X) {
        return dg_sat32(e_q);
    }
    add = dg_requant(dg_mul32(DG_PIDW_GAIN_M1, dg_sat32(mag - (int64_t)DG_PIDW_WINDOW_X)), DG_F_GW + DG_F_EW, DG_F_EW);
    return dg_sat32((e_q < 0) ? (e_q - add) : (e_q + add));
}

/* The schedule's gains at the reference r (Q DG_F_X): K_p (Q DG_F_KPW), K_i (Q DG_F_KIW), interpolated
 * linearly between the schedule's speeds, held outside (PID-GS's pid_gains_at on dg_pidw_sched).
 * Scaling and overflow: 0 <= r - speed_x[j] < the segment's span (Q F_X, < 2^31), the slope below 2^30
 * in Q F_KPWS / F_KIWS (codegen): the product is below 2^61, moved to the gain's format by a rounding
 * right shift; the sum lies between the segment's end gains within the slope's rounding, saturated to
 * int32 all the same. */
static void pidw_gains_at(int32_t r, int32_t *kp, int32_t *ki)
{
    uint32_t j = 0U;
    int32_t dr;
    if (r <= dg_pidw_sched[0].speed_x) {
        *kp = dg_pidw_sched[0].kp;
        *ki = dg_pidw_sched[0].ki;
        return;
    }
    while (((j + 1U) < DG_PIDW_SCHED_N) && (r >= dg_pidw_sched[j + 1U].speed_x)) {
        j++;
    }
    /* above the last speed its slopes are 0: the last set is held */
    dr = dg_sat32((int64_t)r - (int64_t)dg_pidw_sched[j].speed_x);
    *kp = dg_sat32((int64_t)dg_pidw_sched[j].kp +
                   dg_requant(dg_mul32(dg_pidw_sched[j].kp_slope, dr), DG_F_KPWS + DG_F_X, DG_F_KPW));
    *ki = dg_sat32((int64_t)dg_pidw_sched[j].ki +
                   dg_requant(dg_mul32(dg_pidw_sched[j].ki_slope, dr), DG_F_KIWS + DG_F_X, DG_F_KIW));
}

/* PID-W: the PI move of dg_law_pid.c on e_w.
 * Scaling and overflow: ki e_w (Q F_KIW * Q F_EW -> Q F_U, mg/s; |ki e_w| < 2^34 in Q F_U) kept in int64,
 * times h (Q F_T, < 2^28) below 2^62 -> Q F_U; kp e_w (Q F_KPW * Q F_EW -> Q F_U); sums saturated to
 * int32; back-calculation at 0 and u_lmt as the PID's. */
int32_t dg_law_pid_w_step(dg_gov_t *g, const dg_law_in_t *s)
{
    const int32_t r = next_reference(s->in, s->h_q);
    const int32_t e_w = shaped_error(dg_sat32((int64_t)r - (int64_t)s->x));
    int32_t kp;
    int32_t ki;
    int64_t ki_e;
    int32_t integ;
    int32_t u;
    pidw_gains_at(r, &kp, &ki);
    ki_e = dg_requant(dg_mul32(ki, e_w), DG_F_KIW + DG_F_EW, DG_F_U);
    integ = sat_add(g->integ, dg_sat32(dg_requant(ki_e * (int64_t)s->h_q, DG_F_U + DG_F_T, DG_F_U)));
    u = sat_add(dg_sat32(dg_requant(dg_mul32(kp, e_w), DG_F_KPW + DG_F_EW, DG_F_U)), integ);
    if (u > s->u_lmt) {
        integ = dg_sat32((int64_t)integ - ((int64_t)u - (int64_t)s->u_lmt));
    } else if (u < 0) {
        integ = dg_sat32((int64_t)integ - (int64_t)u);
    } else {
        /* inside the limits: the integrator keeps its value */
    }
    g->integ = integ;
    return u;
}
