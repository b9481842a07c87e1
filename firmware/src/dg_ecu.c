/* dieselgov firmware: the ECU's speed-governor application (see dg_ecu.h). */
#include <string.h>

#include "dg_cal.h"
#include "dg_ecu.h"
#include "dg_fixed.h"
#include "dg_status.h"

#define DG_BOOST_MAX_AGE 12U     /* control steps (two cycles) a boost reading stays valid */
#define DG_AMBIENT_PA 101325U    /* the smoke limit's fallback when boost is stale */
/* plausible absolute boost readings: DG_BOOST_MIN_PA .. DG_BOOST_MAX_PA (dg_formats.h, from codegen) */

/* The overspeed trip's tooth period for the interval after a control point that commanded u_q (Q
 * DG_F_U): the period of overspeed_x grown by the speed one firing of u_q adds (the fuel already out
 * burns whatever the trip does), so that the speed the firing leaves stays at or below overspeed_x.
 * trip_us_per_mg is the first-order growth; the + 1 us covers its rounding and the second order
 * (below 0.3 us at a 40 r/min margin at 1650 r/min).
 * Scaling and overflow: 0 <= trip_us_per_mg < 2^31 (Q20) and 0 < u_q < 2^31: the product is below
 * 2^62; shifted by 20 + F_U it is below 2^22 us. */
static void arm_trip(dg_ecu_t *e, int32_t u_q)
{
    uint32_t t = dg_cal.trip_period_us;
    if ((u_q > 0) && (dg_cal.trip_us_per_mg > 0)) {
        const uint64_t m = (uint64_t)dg_mul32(dg_cal.trip_us_per_mg, u_q) >> (20U + DG_F_U);
        t += (uint32_t)m + 1U;
    }
    e->trip_us = t;
}

void dg_ecu_trip(dg_ecu_t *e)
{
    if ((e->gov.cut == 0U) && (e->trips < UINT32_MAX)) {
        e->trips++;
    }
    e->gov.cut = 1U;
    e->gov.status |= DG_FAULT_OVERSPEED;
    e->status |= DG_FAULT_OVERSPEED;
    e->last.mode = DG_MODE_OVERSPEED;
}

/* The underspeed (stall) diagnosis at a control point, in closed loop only: the speed x below the
 * reference by a quarter (x < ref - ref / 4, ref the telegraph's ramped reference before droop, at
 * most resume_x: the speed the overspeed protection lets the engine hold) and not
 * gaining (x no higher than at the last control point) for DG_UNDERSPEED_STEPS control points: the
 * engine is losing its speed whatever the fuel limits say. Armed once the speed has been at or above
 * that limit since closed loop began (the start's run-up is none); a control point at or above it
 * ends the episode; gaining holds the count (an engine recovering, e.g. after a sync loss, is none).
 * Reaction: DG_FAULT_UNDERSPEED (sticky), counted in underspeeds, and the released calibration in
 * force again (dg_cal_reset: a live calibration that starves, over-fuels or detunes the engine is
 * undone; with the release already in force nothing changes: an overload is reported). The loop goes
 * on (Mode CLOSED). Scaling: ref >= 0 (dg_ecu_set_reference refuses less; resume_x >= 0, its range),
 * so 0 <= ref - ref / 4 <= ref. */
static void watch_underspeed(dg_ecu_t *e)
{
    const int32_t x = e->last.x;
    const int32_t ref = (e->in.ref_x < dg_cal.resume_x) ? e->in.ref_x : dg_cal.resume_x;
    const int32_t lim = ref - (ref / DG_UNDERSPEED_DIV);
    if (e->gov.loop != DG_GOV_CLOSED_LOOP) {
        e->under_armed = 0U;
        e->under_n = 0U;
    } else if (x >= lim) {
        e->under_armed = 1U;
        e->under_n = 0U;
    } else if ((e->under_armed != 0U) && (x <= e->under_x_prev) && (e->under_n < DG_UNDERSPEED_STEPS)) {
        e->under_n++;
        if (e->under_n == DG_UNDERSPEED_STEPS) {
            e->status |= DG_FAULT_UNDERSPEED;
            if (e->underspeeds < UINT32_MAX) {
                e->underspeeds++;
            }
            dg_cal_reset();
        }
    } else {
        /* below the limit but gaining, not armed, or already diagnosed: the count holds */
    }
    e->under_x_prev = x;
}

void dg_ecu_init(dg_ecu_t *e, uint8_t select)
{
    (void)memset(e, 0, sizeof(*e));
    dg_cal_reset(); /* power-up: the released calibration */
    dg_crank_init(&e->crank, &dg_cal.crank);
    dg_gov_init(&e->gov, select, 0, 0U);
    arm_trip(e, 0);
    e->boost_age = DG_BOOST_MAX_AGE; /* no reading yet: the fallback applies until one arrives */
    /* no reference yet: the default governs (target = reference, so no ramp is needed); one that
     * is not a plausible running speed is refused for the lowest table's speed */
    e->in.target_x = dg_cal.default_ref_x;
    if ((e->in.target_x <= 0) || (e->in.target_x > dg_cal.overspeed_x)) {
        e->status |= DG_FAULT_BAD_INPUT;
        e->in.target_x = dg_tables[0].speed_x;
    }
    e->in.ref_x = e->in.target_x;
    e->last.mode = DG_MODE_STOPPED; /* nothing injected before the first step */
}

void dg_ecu_warm_start(dg_ecu_t *e, int32_t u_q)
{
    dg_gov_init(&e->gov, e->gov.select, u_q, 1U);
    arm_trip(e, u_q);
}

void dg_ecu_set_reference(dg_ecu_t *e, int32_t target_x, int32_t ramp_x)
{
    if ((target_x < 0) || (ramp_x < 0) || ((ramp_x == 0) && (target_x != 0))) {
        e->status |= DG_FAULT_BAD_INPUT; /* refused: the reference in force is kept (and ages) */
        return;
    }
    /* the reference starts at the target: before the first step, after a stop (the engine comes
     * back through the start mode), and for the first frame while only the default has governed
     * and it has not timed out yet (a takeover: the telegraph's standing command, not a change) */
    if ((e->steps == 0U) || (e->in.target_x == 0) ||
        ((e->have_ref == 0U) && ((e->status & DG_FAULT_REF_TIMEOUT) == 0U))) {
        e->in.ref_x = target_x;
    }
    if ((target_x != e->in.target_x) && (e->in.ref_x != target_x)) {
        /* the ramp starts now, not at the last step: the first step moves by the time since */
        e->ramp_started = 1U;
        e->move_t_us = e->crank.last_t_us;
    }
    e->in.target_x = target_x;
    e->in.ramp_x = ramp_x;
    e->have_ref = 1U;
    e->ref_fresh = 1U; /* the next check restarts its age */
    e->status &= ~(uint32_t)DG_FAULT_REF_TIMEOUT;
}

void dg_ecu_set_boost(dg_ecu_t *e, uint32_t boost_pa)
{
    if ((boost_pa < DG_BOOST_MIN_PA) || (boost_pa > DG_BOOST_MAX_PA)) {
        e->status |= DG_FAULT_BAD_INPUT; /* an implausible reading is not used */
        return;
    }
    e->in.boost_pa = boost_pa;
    e->boost_age = 0U;
}

/* Move the ramped reference toward the target by ramp * h, or by ramp * (the time since the target
 * moved) on the first step after a move (at most h: the frame came within the last interval).
 * Scaling and overflow: the target is >= 0 (set_reference refuses less) and the reference starts
 * at the target (or at the default, > 0) and only moves toward it, so both lie in 0 .. INT32_MAX
 * and their gap fits int32; the step as the governor takes it (dg_gov_ramp_step, <= INT32_MAX). */
static void ramp_reference(dg_ecu_t *e, uint32_t h_us, uint32_t t_us)
{
    const int32_t gap = e->in.target_x - e->in.ref_x;
    int32_t step;
    uint32_t dt_us = h_us;
    if (e->ramp_started != 0U) {
        e->ramp_started = 0U;
        if ((t_us - e->move_t_us) < h_us) { /* modulo 2^32: the timer wraps */
            dt_us = t_us - e->move_t_us;
        }
    }
    if (gap == 0) {
        return; /* at the target: nothing to ramp */
    }
    step = (int32_t)dg_gov_ramp_step(e->in.ramp_x, dg_gov_time_q(dt_us));
    if (gap > step) {
        e->in.ref_x += step;
    } else if (gap < -step) {
        e->in.ref_x -= step;
    } else {
        e->in.ref_x = e->in.target_x; /* within one step of the target */
    }
}

/* A control point that schedules no fuel: the phase is unknown (no cylinder can be named: fuel might
 * go into the wrong stroke) or a stop was commanded (target 0). Reported as STOPPED with no fuel.
 * After dg_cal.cam_wait_steps control points without the phase (two engine cycles: a healthy cam
 * shows within one) the cam is diagnosed dead (DG_FAULT_CAM) and the engine is stopped
 * deliberately; while stopped (that, or commanded), the governor is held in its start mode (no
 * fuel, nothing wound up), so that it starts over (cranking fuel or closed loop, as it decides)
 * once it may fuel again. Before the bound the governor runs on as if fuelled, so that a phase
 * found within it (the first cycle of every start) resumes without a bump. */
static DG_NOINLINE uint32_t no_fuel(dg_ecu_t *e, dg_injection_t *out);
static uint32_t no_fuel(dg_ecu_t *e, dg_injection_t *out)
{
    /* cam_wait is reset by a cam edge that gives the phase (dg_ecu_cam) and by a stall
     * (dg_ecu_check), and counts only here, so the fuelled path keeps no count: it counts the
     * control points without the phase since init, the last stall or the last cam edge that gave
     * the phase. (A sync loss with the phase known restarts from 0, the phase having been known;
     * sync losses before the phase was ever known add up, the engine having had no fuel
     * throughout: they show as SYNC_LOSS beside CAM.) */
    if (e->crank.phase_known == 0U) {
        if (e->cam_wait < dg_cal.cam_wait_steps) {
            e->cam_wait++;
        }
        if (e->cam_wait >= dg_cal.cam_wait_steps) {
            e->status |= DG_FAULT_CAM;
        }
    }
    if (((e->crank.phase_known == 0U) && (e->cam_wait >= dg_cal.cam_wait_steps)) || (e->in.target_x == 0)) {
        /* stopped: the start mode, no fuel */
        dg_gov_init(&e->gov, e->gov.select, 0, 0U);
    }
    e->last.u = 0;
    e->last.mode = DG_MODE_STOPPED;
    arm_trip(e, 0);
    out->cylinder = 0U;
    out->soi_deg10 = 0;
    out->pulse_us = 0U;
    out->fuel_q = 0;
    out->tdc_deg10 = 0U;
    return 1U;
}

/* The governor step with speed droop: the setting (reference and target) lowered by the droop on
 * the last fuel command, u x droop_k >> DG_DROOP_SHIFT (Q DG_F_X), the ramp's own state untouched.
 * Scaling: u <= u_max < 2^31 (Q DG_F_U) and droop_k < 2^31 (codegen), so the product fits int64; a
 * stop (target 0) stays a stop, and the setting never goes below 0. */
static void droop_step(dg_ecu_t *e)
{
    dg_gov_in_t in = e->in;
    const uint64_t u = (e->last.u > 0) ? (uint64_t)(uint32_t)e->last.u : 0U;
    const uint64_t prod = (u * (uint64_t)(uint32_t)dg_cal.droop_k) >> DG_DROOP_SHIFT;
    const int32_t off = (prod > (uint64_t)INT32_MAX) ? INT32_MAX : (int32_t)prod;
    if (in.target_x != 0) {
        in.ref_x = (in.ref_x > off) ? (in.ref_x - off) : 0;
        in.target_x = (in.target_x > off) ? (in.target_x - off) : 0;
    }
    dg_gov_step(&e->gov, &in, &e->last);
}

/* Edges in order, each through dg_ecu_tooth (see dg_ecu.h); each runs at most one step, so the count
 * is at most n. */
uint32_t dg_ecu_teeth(dg_ecu_t *e, const uint32_t *t_us, uint32_t n, dg_injection_t *out)
{
    uint32_t steps = 0U;
    uint32_t k;
    for (k = 0U; k < n; k++) {
        steps += dg_ecu_tooth(e, t_us[k], out);
    }
    return steps;
}

/* The rest of the tooth interrupt (dg_ecu_tooth in dg_ecu.h): the decoder's full path, the overspeed
 * trip's check and, at a control point, the governor step, the underspeed diagnosis and the trip's
 * period for the interval that follows. */
uint32_t dg_ecu_tooth_full(dg_ecu_t *e, uint32_t t_us, dg_injection_t *out)
{
    uint32_t pos;
    const uint32_t ev = dg_crank_tooth_full(&e->crank, t_us);
    /* the overspeed trip on every accepted tooth, synced or searching: the decoder's period reference
     * once it is one (synced, or confirmed by two periods in a row while searching: not the first
     * edge's 0, nor a provisional reference of one period or of edges told lost) */
    if (((ev & DG_CRANK_EV_TOOTH) != 0U) && ((e->crank.synced != 0U) || (e->crank.tooth != 0U)) &&
        ((e->crank.last_period_us - 1U) < (e->trip_us - 1U))) {
        dg_ecu_trip(e);
    }
    if ((ev & DG_CRANK_EV_CONTROL) == 0U) {
        return 0U;
    }
    ramp_reference(e, e->crank.h_us, t_us);
    e->in.h_us = e->crank.h_us;
    if (e->boost_age < DG_BOOST_MAX_AGE) {
        e->boost_age++;
    } else {
        /* no (plausible) boost reading for two cycles: flag it and limit smoke as at ambient (the
         * stale reading is not used again: the next one replaces it) */
        e->status |= DG_FAULT_STALE_INPUT;
        e->in.boost_pa = DG_AMBIENT_PA;
    }
    if (DG_LIKELY(dg_cal.droop_k == 0) != 0L) {
        dg_gov_step(&e->gov, &e->in, &e->last); /* isochronous */
    } else {
        droop_step(e);
    }
    /* the command about to go out: the trip with its own fuel's margin, checked at this control
     * tooth (after a cut released by the hysteresis, the fuel comes back only where it leaves the
     * speed at or below overspeed_x) */
    arm_trip(e, e->last.u);
    if ((e->last.u > 0) && ((e->crank.last_period_us - 1U) < (e->trip_us - 1U))) {
        dg_ecu_trip(e);
        e->last.u = 0;
        e->gov.u_prev = 0; /* the fuel applied: none */
        arm_trip(e, 0);
    }
    e->steps++;
    e->status |= e->gov.status | e->crank.status;
    watch_underspeed(e);
    /* (two tests, each with the fuelled case as the fall-through path) */
    if (DG_LIKELY(e->crank.phase_known != 0U) == 0L) {
        return no_fuel(e, out);
    }
    if (DG_LIKELY(e->in.target_x != 0) == 0L) {
        return no_fuel(e, out);
    }
    /* the next TDC is DG_TDC_AHEAD_DEG10 ahead of the control point (the event may come one tooth
     * late, after a lost control tooth: round down to that TDC): the q-th TDC from 0 deg, q mod
     * DG_CYLINDERS the position in the firing order (the cycle angle is below 7200, so q <= the
     * number of cylinders) */
    pos = ((e->crank.angle_deg10 + DG_TDC_AHEAD_DEG10) / DG_CTRL_INTERVAL_DEG10) % DG_CYLINDERS;
    out->tdc_deg10 = pos * DG_CTRL_INTERVAL_DEG10;
    out->cylinder = dg_cal.firing_order[pos];
    out->soi_deg10 = dg_cal.soi_deg10;
    out->fuel_q = e->last.u;
    out->pulse_us = 0U;
    if (e->last.u > 0) {
        int64_t pulse = (int64_t)dg_cal.dead_us +
                dg_requant(dg_mul32(dg_cal.us_per_mg, e->last.u), DG_F_INJ + DG_F_U, 0U);
        out->pulse_us = (pulse > (int64_t)dg_cal.pulse_max_us) ? dg_cal.pulse_max_us : (uint32_t)pulse;
    }
    return 1U;
}

void dg_ecu_cam(dg_ecu_t *e, uint32_t t_us)
{
    dg_crank_cam(&e->crank, t_us);
    e->status |= e->crank.status;
    if (e->crank.phase_known != 0U) {
        e->cam_wait = 0U; /* the phase is known: the cam works (a later loss counts from here) */
    }
}

/* The reference's watchdog. Its age counts from the first check after the frame that brought it
 * (before any frame, from the first check after init), so the timeout is seen up to one check
 * period late. The bit is live: set here, cleared by the next valid frame (dg_ecu_set_reference);
 * while it is set, target and ramp stay as the last valid frame (or the default) left them. */
static void watch_reference(dg_ecu_t *e, uint32_t now_us)
{
    const uint32_t age = now_us - e->ref_t_us;
    if ((e->ref_fresh != 0U) || (e->ref_clock == 0U)) {
        e->ref_fresh = 0U;
        e->ref_clock = 1U;
        e->ref_t_us = now_us;
    } else if (((e->status & DG_FAULT_REF_TIMEOUT) == 0U) && (age < 0x80000000UL) &&
               (age > dg_cal.ref_timeout_us)) {
        /* (an age above 2^31 us means now_us is before the refresh: not late) */
        e->status |= DG_FAULT_REF_TIMEOUT;
        if (e->ref_timeouts < UINT32_MAX) {
            e->ref_timeouts++;
        }
    } else {
        /* fresh enough, or already reported */
    }
}

uint32_t dg_ecu_check(dg_ecu_t *e, uint32_t now_us)
{
    uint32_t age = dg_crank_age_us(&e->crank, now_us);
    if ((e->stalled != 0U) && (e->crank.last_t_us != e->stall_t_us)) {
        e->stalled = 0U; /* an edge was accepted since the stall: the engine turns again */
    }
    /* an age above 2^31 us means now_us is (just) before the last edge: no stall */
    if ((e->crank.have_edge != 0U) && (age < 0x80000000UL) && (age > dg_cal.stall_us)) {
        if (e->stalled == 0U) {
            e->stalled = 1U;
            e->stall_t_us = e->crank.last_t_us;
            if (e->in.target_x != 0) {
                e->status |= DG_FAULT_STALL; /* (after a commanded stop the engine was meant to stop) */
            }
            dg_gov_init(&e->gov, e->gov.select, 0, 0U); /* back to the start mode, no fuel */
            e->cam_wait = 0U; /* the next start has the cam's whole window again */
            e->last.u = 0;
            e->last.mode = DG_MODE_STOPPED;
        }
    }
    /* the decoder searching for the gap, or synced without the phase: nothing is injected until
     * sync and phase, and the mode says so (the background EcuMode frame carries it) */
    if ((e->crank.synced == 0U) || (e->crank.phase_known == 0U)) {
        e->last.mode = DG_MODE_STOPPED;
    }
    e->status |= e->crank.status; /* the decoder's faults, also while no control point comes */
    watch_reference(e, now_us);
    return e->status;
}
