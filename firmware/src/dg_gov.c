/* dieselgov firmware: the speed governor task (see dg_gov.h): the step time and speed, the start
 * mode, the limiter and the smoke limit, overspeed protection, and around the law the observer's
 * correction. The laws are units of their own behind one interface (dg_law.h): the observer
 * (dg_observer.c), DOLMMPC (dg_law_dolmmpc.c), DOLMPC (dg_law_dolmpc.c), PID and PID-GS (dg_law_pid.c),
 * called through the generated dispatch table dg_laws[] (dg_laws.c, from controllers/registry.py). */
#include <string.h>

#include "dg_fixed.h"
#include "dg_gov.h"
#include "dg_gov_int.h"
#include "dg_law.h"
#include "dg_observer.h"
#include "dg_status.h"

/* DG_SPEED_NUM_US (dg_formats.h, from the design's control interval): x = DG_SPEED_NUM_US / h_us
 * is the mean speed over the interval (20e6 us r/min for 120 deg). */
/* the shortest step whose speed still fits the speed format (x < 2^(31 - F_X) r/min) */
#define DG_H_MIN_US ((uint32_t)((uint64_t)DG_SPEED_NUM_US / ((1ULL << (31U - DG_F_X)) - 1ULL)) + 1U)

/* x = floor(20e6 2^F_X / h_us) in Q DG_F_X r/min, for h_us >= DG_H_MIN_US (quotient < 2^31).
 * Cost: two 32-bit divisions for every closed-loop step, the 64-bit long division for longer ones;
 * exact (firmware/README.md, Proofs, P4). */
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

void dg_gov_init(dg_gov_t *g, uint8_t select, int32_t u_init_q, uint8_t closed)
{
    (void)memset(g, 0, sizeof(*g));
    g->select = (select < DG_GOV_N_LAWS) ? select : DG_GOV_DEFAULT;
    g->u_prev = u_init_q;
    g->u_prev2 = u_init_q;
    g->loop = (closed != 0U) ? DG_GOV_ENTER_CLOSED : DG_GOV_OPEN_LOOP;
    g->first = 1U;
    g->cut = 0U;
}

/* Enter closed loop at speed x: the observer starts with z1 = x, z2 = 0 (paper IV-A). */
static void enter_closed_loop(dg_gov_t *g, int32_t x)
{
    uint32_t i;
    g->loop = DG_GOV_CLOSED_LOOP;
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
    g->held_e = 0;        /* DOLMMPC's scheduled weights start at steady running */
    (void)memset(&g->osc, 0, sizeof(g->osc)); /* the wave oscillator forgets its estimate and its wave */
#if defined(DG_DOLMMPC_OSC)
    g->osc.bin = (uint8_t)(DG_OSC_BINS / 2U); /* the grid's middle period until a wave is tracked */
#endif
    interpolated_bc(x, &g->b_cur, &g->c_cur);
    g->active = 0U;
    for (i = 0U; (i + 1U) < DG_N_TABLES; i++) {
        if (x >= dg_tables[i].switch_hi_x) {
            g->active = (uint8_t)(i + 1U);
        }
    }
}

/* References outside 0 .. 2 x the overspeed limit, or a negative ramp, are implausible: flagged
 * (DG_FAULT_BAD_INPUT), and a clamped copy (*inp) is used. Returns the inputs to use. */
static const dg_gov_in_t *checked_inputs(dg_gov_t *g, const dg_gov_in_t *in, dg_gov_in_t *inp)
{
    const int32_t ref_max = dg_sat32(2 * (int64_t)dg_cal.overspeed_x);
    if ((in->ref_x < 0) || (in->ref_x > ref_max) || (in->target_x < 0) || (in->target_x > ref_max) ||
        (in->ramp_x < 0) || (in->ramp_x > ref_max)) {
        g->status |= DG_FAULT_BAD_INPUT;
        *inp = *in;
        inp->ref_x = dg_clamp32(inp->ref_x, 0, ref_max);
        inp->target_x = dg_clamp32(inp->target_x, 0, ref_max);
        inp->ramp_x = dg_clamp32(inp->ramp_x, 0, ref_max);
        return inp;
    }
    return in;
}

/* A corrupted state back to a valid one (DG_FAULT_ARITH): the table index, and the law's code (the
 * dispatch table is indexed by it). */
static void repair_state(dg_gov_t *g)
{
    if (g->active >= DG_N_TABLES) {
        g->active = 0U;
        g->status |= DG_FAULT_ARITH;
    }
    if (g->select >= DG_GOV_N_LAWS) {
        g->select = DG_GOV_DEFAULT;
        g->status |= DG_FAULT_ARITH;
    }
}

/* No valid step time: no fuel, the governor stopped (the outputs say so). */
static void no_fuel_step(dg_gov_t *g, dg_gov_out_t *out)
{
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
}

/* The closed-loop step at speed x: the observer advanced to k (for the laws whose dg_laws[] entry runs
 * it, not at the first closed-loop step), its correction (e1 = z1 - x, the disturbance increment), then
 * the selected law. Returns the law's fuel command, Q DG_F_U.
 * Scaling and overflow: the differences of two int32 are formed in int64 and saturated to int32; eta dD
 * is an int32 product requantised to Q F_D and saturated. */
static int32_t closed_loop_step(dg_gov_t *g, const dg_gov_in_t *in, int32_t x, int32_t h_q, int32_t u_lmt)
{
    const dg_law_t *law = &dg_laws[g->select];
    dg_law_in_t s;
    int32_t dd;
    s.u_model = (dg_cal.delay != 0U) ? g->u_prev2 : g->u_prev;
    if ((g->first == 0U) && (law->observer != DG_LAW_OBSERVER_NONE)) {
        dg_observer_predict(g, law->observer, s.u_model, h_q, x / 5); /* 1/h(k) = x(k) / 20: in 1/s, Q (F_X + 2) */
    }
    g->first = 0U;
    /* correct: e1 = z1 - x; the disturbance increment since the last step */
    g->e1_prev = g->e1;
    g->e1 = dg_sat32((int64_t)g->z1 - (int64_t)x);
    dd = dg_sat32((int64_t)g->z2 - (int64_t)g->z2_prev);
    s.dd = dg_sat32(dg_requant(dg_mul32(dg_cal.eta, dd), DG_F_ETA + DG_F_D, DG_F_D));
    s.dx = dg_sat32((int64_t)x - (int64_t)g->x_prev);
    s.du_prev = dg_sat32((int64_t)g->u_prev - (int64_t)g->u_prev2);
    s.in = in;
    s.x = x;
    s.h_q = h_q;
    s.u_lmt = u_lmt;
    return law->step(g, &s);
}

/* Overspeed protection with hysteresis (the ECU's tooth trip latches the cut between steps, its
 * margin for the fuel already out, dg_ecu.c): released below resume_x, and no nearer overspeed_x
 * than one firing's rise at u_max (trip_margin_x), so that the fuel that comes back cannot carry
 * the speed past the limit whatever resume_x is calibrated to; then the limiter 0 <= u <= u_lmt and
 * the outputs. Scaling: overspeed_x and trip_margin_x are both in 0 .. 2^31 (their ranges,
 * dg_cal_derive): the difference fits int32. */
static void protect_and_apply(dg_gov_t *g, int32_t x, int32_t u_cmd, int32_t u_lmt, dg_gov_out_t *out)
{
    if (x > dg_cal.overspeed_x) {
        g->cut = 1U;
        g->status |= DG_FAULT_OVERSPEED;
    } else if ((x < dg_cal.resume_x) && (x < (dg_cal.overspeed_x - dg_cal.trip_margin_x))) {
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

void dg_gov_step(dg_gov_t *g, const dg_gov_in_t *in_raw, dg_gov_out_t *out)
{
    dg_gov_in_t inp;
    const dg_gov_in_t *in = checked_inputs(g, in_raw, &inp); /* in_raw, or a clamped copy of it */
    int32_t x;
    int32_t h_q;
    int32_t u_lmt;
    int32_t u_cmd;
    int64_t smoke;

    repair_state(g);
    if ((in->h_us < DG_H_MIN_US) || ((g->loop != DG_GOV_OPEN_LOOP) && (in->h_us > dg_cal.h_max_us))) {
        /* no valid step time: faster than the speed format holds, or (in closed loop, or about
         * to enter it on a warm start) slower than the slowest step the observer's and the PI
         * integrator's time formats hold: no fuel */
        no_fuel_step(g, out);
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

    if (g->loop == DG_GOV_ENTER_CLOSED) {
        enter_closed_loop(g, x);
    } else if ((g->loop == DG_GOV_OPEN_LOOP) && (x >= dg_cal.closed_loop_x)) {
        enter_closed_loop(g, x);
    } else {
        /* cranking or already closed */
    }
    if (g->loop == DG_GOV_OPEN_LOOP) {
        u_cmd = dg_cal.cranking_u;
        out->mode = DG_MODE_CRANKING;
    } else {
        u_cmd = closed_loop_step(g, in, x, h_q, u_lmt);
        out->mode = DG_MODE_CLOSED;
    }
    protect_and_apply(g, x, u_cmd, u_lmt, out);
}
