/* dieselgov firmware: the PI baseline law (PID) and its gain-scheduled form (PID-GS), two governor
 * laws (dg_law.h) that share the move. */
#include <stdint.h>

#include "dg_fixed.h"
#include "dg_gov.h"
#include "dg_gov_int.h"
#include "dg_law.h"
#include "dg_law_pid.h"
#include "dg_law_pid_gs.h"

/* The gain-scheduled PI's gains at the reference r (Q DG_F_X): K_p (Q DG_F_KP) and K_i (Q DG_F_KI)
 * interpolated linearly between the schedule's reference speeds, held outside (the float
 * ScheduledPidController's rule for K_p; K_i = K_p / T_i is interpolated itself, so no division:
 * exact at the schedule's speeds, but between two whose T_i differ not the float's K_p(r) / T_i(r),
 * which interpolates T_i: 10 % apart at most for the SIMC gains of the four models). A design
 * without pid_schedule has no dg_pid_sched: PID-GS
 * then runs the PID's gains (dg_cal), the plain PID bit for bit.
 * Scaling and overflow: 0 <= r - speed_x[j] < the segment's span (Q F_X, < 2^31), the slope below
 * 2^30 in Q F_KPS / F_KIS (codegen): the product is below 2^61, moved to the gain's format by a
 * rounding right shift; the sum lies between the segment's end gains within the slope's rounding,
 * and is saturated to int32 all the same. */
#if defined(DG_PID_SCHED_N) /* nested: the formats below exist only with a schedule (MISRA 20.9) */
#if (DG_F_KPS + DG_F_X < DG_F_KP) || (DG_F_KIS + DG_F_X < DG_F_KI)
#error "the PID-GS slope formats must hold at least the gains' fractional bits"
#endif
#endif
static void pid_gains_at(int32_t r, int32_t *kp, int32_t *ki)
{
#if defined(DG_PID_SCHED_N)
    uint32_t j = 0U;
    int32_t dr;
    if (r <= dg_pid_sched[0].speed_x) {
        *kp = dg_pid_sched[0].kp;
        *ki = dg_pid_sched[0].ki;
        return;
    }
    while (((j + 1U) < DG_PID_SCHED_N) && (r >= dg_pid_sched[j + 1U].speed_x)) {
        j++;
    }
    /* above the last speed its slopes are 0: the last set is held */
    dr = dg_sat32((int64_t)r - (int64_t)dg_pid_sched[j].speed_x);
    *kp = dg_sat32((int64_t)dg_pid_sched[j].kp +
                   dg_requant(dg_mul32(dg_pid_sched[j].kp_slope, dr), DG_F_KPS + DG_F_X, DG_F_KP));
    *ki = dg_sat32((int64_t)dg_pid_sched[j].ki +
                   dg_requant(dg_mul32(dg_pid_sched[j].ki_slope, dr), DG_F_KIS + DG_F_X, DG_F_KI));
#else
    (void)r; /* no schedule in this design: every reference speed has the PID's gains */
    *kp = dg_cal.pid_kp;
    *ki = dg_cal.pid_ki;
#endif
}

/* PI (the SIMC tuning has no D term; nor has the schedule, codegen refuses one): e = X_R(1) - x;
 * I += ki h e; back-calculation at the limits. kp, ki: dg_cal's (PID) or pid_gains_at's (PID-GS).
 * Scaling and overflow: ki e (Q F_KI * Q F_X -> Q F_U, mg/s), times h (Q F_T) -> Q F_U; kp e
 * (Q F_KP * Q F_X -> Q F_U); sums saturated to int32. */
static int32_t pid_move(dg_gov_t *g, int32_t e, int32_t h_q, int32_t u_lmt, int32_t kp, int32_t ki)
{
    /* ki e in mg/s kept in int64 (|ki e| < 2^34 in Q F_U), times h (< 2^28): below 2^62 */
    int64_t ki_e = dg_requant(dg_mul32(ki, e), DG_F_KI + DG_F_X, DG_F_U);
    int32_t integ = sat_add(g->integ, dg_sat32(dg_requant(ki_e * (int64_t)h_q, DG_F_U + DG_F_T, DG_F_U)));
    int32_t p = dg_sat32(dg_requant(dg_mul32(kp, e), DG_F_KP + DG_F_X, DG_F_U));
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

/* PID: the SIMC gains of the calibration, at the next step's reference. */
int32_t dg_law_pid_step(dg_gov_t *g, const dg_law_in_t *s)
{
    const int32_t r = next_reference(s->in, s->h_q);
    return pid_move(g, dg_sat32((int64_t)r - (int64_t)s->x), s->h_q, s->u_lmt, dg_cal.pid_kp, dg_cal.pid_ki);
}

/* PID-GS: the schedule's gains at the reference the error is taken against. */
int32_t dg_law_pid_gs_step(dg_gov_t *g, const dg_law_in_t *s)
{
    const int32_t r = next_reference(s->in, s->h_q);
    int32_t kp;
    int32_t ki;
    pid_gains_at(r, &kp, &ki);
    return pid_move(g, dg_sat32((int64_t)r - (int64_t)s->x), s->h_q, s->u_lmt, kp, ki);
}
