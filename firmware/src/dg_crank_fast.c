/* dieselgov firmware: the crank decoder's cycle-budget fast paths (the rules are in dg_crank.c).
 *
 * Cost: dg_crank_init (dg_crank_init.c) derives from the calibration everything that needs a
 * division (pitch, angle offset, the control points per wheel position in pos_flags and ctrl_dist),
 * so the tooth handler divides only at a gap-like period and after lost teeth. A normal tooth while synced that
 * is not a control point takes a short path (dg_crank_tooth_fast in dg_crank.h) that applies the
 * same rules as the full classification to the one class it can be; the counter fast_left, kept by
 * refresh(), says when it may. While searching with a confirmed reference and no edge known lost,
 * the short path takes normal teeth too, at most search_left - 1 of them (the edge that would use
 * the last of the search's time is classified in full, S4); dg_crank_settle() counts them off
 * search_left. After an odd edge while synced (odd_edge) the next two edges are classified in full.
 *
 * Here: the run of plain teeth (fast_left, next_run), the period window (set_window; why a period
 * in it is normal: firmware/README.md, Proofs, P2), the control-point and gap lanes (ctrl_lane,
 * gap_expected: taken as the full classification would take them, so that a clean revolution
 * never reaches the rules) and the settled fields (settle, dg_crank_int.h). Every other edge goes
 * to the full classification (dg_crank_classify).
 */
#include <stddef.h>
#include <stdint.h>

#include "dg_crank.h"
#include "dg_crank_int.h"
#include "dg_status.h"

void dg_crank_settle(dg_crank_t *c)
{
    if (c != NULL) {
        settle(c);
    }
}

/* The short path's period window around c = last_period_us (see dg_crank_tooth_fast): [c - c/16,
 * c + c/16] within [min_period_us, max_period_us]; empty when c is outside those limits.
 * Any two periods in it are plain against each other: firmware/README.md, Proofs, P2.
 * Scaling and overflow: c <= max_period_us <= 2^20, so c + c/16 < 2^21. */
static inline void set_window(dg_crank_t *c)
{
    const uint32_t lp = c->last_period_us;
    c->win_lo = 0U;
    c->win_n = 0U;
    c->win_in_lo = 0U;
    c->win_in_n = 0U;
    if ((lp != 0U) && (lp >= c->cal.min_period_us) && (lp <= c->cal.max_period_us)) {
        uint32_t lo = lp - (lp >> 4);
        uint32_t hi = lp + (lp >> 4);
        uint32_t n;
        lo = (lo < c->cal.min_period_us) ? c->cal.min_period_us : lo;
        hi = (hi > c->cal.max_period_us) ? c->cal.max_period_us : hi;
        n = (hi - lo) + 1U; /* lo <= lp <= hi */
        c->win_lo = lo;
        c->win_n = n;
        c->win_in_lo = lo + (n >> 3);
        c->win_in_n = n - 2U * (n >> 3);
    }
}

/* The next run of the short path from a synced state with nothing lost or pending and the
 * settled fields up to date (see refresh). The cam watchdog limits the run only until it trips
 * (then, or while the phase is unknown, only its counter's saturation does), so a failed cam
 * sensor does not put every tooth on the full classification. gap_next: the run ends at the
 * tooth before the gap, with the cam watchdog and the edge counter below their limits when the
 * gap comes and no control point in it, so the gap is taken without the full classification. */
static inline void next_run(dg_crank_t *c)
{
    uint32_t left = 0U;
    uint8_t ctrl_next = 0U;
    uint8_t gap_next = 0U;
    uint32_t to_cam; /* teeth before the cam watchdog must look (or its counter saturates) */
    if (c->teeth_since_cam < c->cam_limit) {
        to_cam = c->cam_limit - c->teeth_since_cam;
    } else if ((c->phase_known == 0U) || ((c->status & DG_FAULT_CAM) != 0U)) {
        to_cam = UINT32_MAX - c->teeth_since_cam; /* nothing for the watchdog to add: it has tripped */
    } else {
        to_cam = 0U;
    }
    if ((c->tooth <= c->last_tooth) && (to_cam != 0U)) {
        const uint32_t to_gap = c->last_tooth - c->tooth;
        const uint32_t to_ctrl = (uint32_t)c->ctrl_dist[c->ctrl_bit - 1U][c->tooth]; /* >= 1 */
        const uint32_t to_sat = UINT32_MAX - c->edges;
        left = (to_cam < to_gap) ? to_cam : to_gap;
        left = (to_sat < left) ? to_sat : left;
        if ((to_ctrl != 255U) && (to_ctrl <= left)) {
            left = to_ctrl - 1U; /* the plain teeth before it */
            ctrl_next = 1U;
        } else if ((to_ctrl == 255U) && (left > 254U)) {
            /* 255: no control point within the 254 positions ctrl_dist counts; the run stops
             * short of where one could be, and the full classification takes the edge after it */
            left = 254U;
        } else if ((to_gap < to_cam) && (to_gap < to_sat) && (c->gap_ctrl == 0U)) {
            gap_next = 1U;
        } else {
            /* the run ends at a limit: the full classification takes the next edge */
        }
    }
    c->fast_left = left;
    c->run_base = left;
    c->ctrl_next = ctrl_next;
    c->gap_next = gap_next;
    if ((left != 0U) && ((c->last_period_us - c->win_in_lo) >= c->win_in_n)) {
        /* any window set_window made stays valid while it holds last_period_us; it is moved when
         * last_period_us has left its inner part (an eighth of its width off each edge), so that a
         * speed ramp rarely takes a plain tooth out of it */
        set_window(c);
    }
}

/* DG_CRANK_FULL_ONLY (a test build): no short path, every edge takes the full classification. */
#if defined(DG_CRANK_FULL_ONLY)
#define DG_CRANK_SHORT_PATHS 0
#else
#define DG_CRANK_SHORT_PATHS 1
#endif

/* Re-derive what follows from the state, the settled fields brought up to date first: the
 * pos_flags bit for the revolution angles use, and the run of the short path (see next_run, and
 * while searching for the gap with a confirmed reference: a normal tooth only renews it, anything
 * else — the gap, noise, a stop — leaves the short path). Called after every change of those
 * states outside the short path and its lanes. */
void dg_crank_refresh(dg_crank_t *c)
{
    settle(c);
    set_ctrl_bit(c);
    c->fast_left = 0U;
    c->run_base = 0U;
    c->ctrl_next = 0U;
    c->gap_next = 0U;
    if ((DG_CRANK_SHORT_PATHS != 0) && (c->ok != 0U)) {
        if ((c->synced != 0U) && (c->lost_edges == 0U) && (c->pending_ctrl == 0U) && (c->odd_edge == 0U) &&
            (c->doubt_p == 0U) && (c->gap_hold == 0U)) {
            next_run(c);
        } else if ((c->synced == 0U) && (c->have_edge != 0U) && (c->tooth == 1U) && (c->last_period_us != 0U) &&
                   (c->lost_edges == 0U) && (c->hint_on == 0U)) {
            /* the edge that uses the last of the search's time is classified in full (its timeout) */
            const uint32_t to_sat = UINT32_MAX - c->edges;
            const uint32_t to_timeout = (c->search_left != 0U) ? (c->search_left - 1U) : 0U;
            c->fast_left = (to_sat < to_timeout) ? to_sat : to_timeout;
            c->run_base = c->fast_left;
            set_window(c);
        } else {
            /* no short path until the state changes */
        }
    }
}

/* A control point after a run of the short path (ctrl_next), its period normal and its tooth
 * taken by ctrl_lane(): time it as synced_tooth would, and set up the next run. */
static uint32_t ctrl_point(dg_crank_t *c, uint32_t t_us)
{
    const uint32_t ev = DG_CRANK_EV_TOOTH | time_ctrl(c, t_us);
    next_run(c);
    return ev;
}

/* The control point that ends a run of the short path (fast_left == 0 with ctrl_next): a normal
 * tooth (dg_crank_period_plain) is taken as settle() and the full classification take it, the
 * run's teeth and this one added to the settled fields at once, and timed (returns its events,
 * never 0); any other edge changes nothing (returns 0). ctrl_next is set only while synced, for a
 * run that ends below the tooth before the gap with the counters below their limits (next_run):
 * n teeth of one revolution, so n * pitch < 3600 and the angle wraps at most once. */
static inline uint32_t ctrl_lane(dg_crank_t *c, uint32_t t_us)
{
    const uint32_t p = t_us - c->last_t_us;
    const uint32_t n = c->run_base + 1U; /* run_base - fast_left teeth unsettled, and this one */
    uint32_t a;
    if (dg_crank_period_plain(c, p) == 0) {
        return 0U;
    }
    a = c->angle_deg10 + (n * c->pitch_deg10); /* < 7200 + 3600 */
    set_ref(c, p);
    c->last_t_us = t_us;
    c->tooth += n;
    c->edges += n;
    c->teeth_since_cam += n;
    c->angle_deg10 = (a >= DG_CRANK_CYCLE_DEG10) ? (a - DG_CRANK_CYCLE_DEG10) : a;
    c->run_base = 0U;
    return ctrl_point(c, t_us);
}

/* The gap where it is expected (gap_next, see next_run): what the full classification does with
 * it, without the classification. Returns 0, changing nothing, when the edge's period is not that
 * of the gap. Scaling and overflow: p <= (missing + 1) max_period_us < 2^29 before 2 p is formed;
 * last_period <= 2^21, (2 missing + 3) <= 719. */
static uint32_t gap_expected(dg_crank_t *c, uint32_t t_us)
{
    const uint32_t p = t_us - c->last_t_us;
    const uint32_t lp = c->last_period_us;
    const uint32_t m = c->cal.missing;
    uint32_t ev;
    if ((lp == 0U) || (p == 0U) || (p < c->cal.min_period_us) || (p > c->gap_max_us) ||
        ((2U * p) < ((2U * m + 1U) * lp)) || ((2U * p) > ((2U * m + 3U) * lp)) || (dg_crank_gap_snug(c, p) == 0)) {
        return 0U;
    }
    if (c->phase_known != 0U) {
        c->rev = (uint8_t)(c->rev ^ 1U);
        set_ctrl_bit(c);
    }
    note_multi(c, t_us, m + 1U);
    set_ref(c, dg_crank_gap_ref(c, p));
    c->tooth = 0U;
    /* synced_tooth without its limits: no control point is pending and the counters are below
     * theirs when the gap is next (next_run) */
    ev = DG_CRANK_EV_TOOTH;
    c->last_t_us = t_us;
    c->edges += 1U;
    c->angle_deg10 = tooth_angle(c, 0U);
    c->teeth_since_cam += 1U;
    if ((c->phase_known != 0U) && (c->teeth_since_cam > c->cam_limit)) {
        c->status |= DG_FAULT_CAM; /* cam edge missing: the phase is kept by counting */
    }
    if (is_ctrl_pos(c, 0U, c->ctrl_bit) != 0) {
        ev |= time_ctrl(c, t_us);
    }
    next_run(c);
    return ev;
}

/* A crank tooth edge at t_us: classify it by its period, track the tooth index, rev and angle,
 * and time the control points. Returns DG_CRANK_EV_* bits (see the file comment). */
uint32_t dg_crank_tooth(dg_crank_t *c, uint32_t t_us)
{
    uint32_t ev;
    if (c == NULL) {
        return 0U;
    }
    ev = dg_crank_tooth_fast(c, t_us);
    if (ev != 0U) {
        return ev;
    }
    return dg_crank_tooth_full(c, t_us);
}

uint32_t dg_crank_tooth_full(dg_crank_t *c, uint32_t t_us)
{
    uint32_t ev;
    if (c == NULL) {
        return 0U;
    }
    if (c->fast_left != 0U) {
        if (dg_crank_period_plain(c, t_us - c->last_t_us) != 0) {
            /* a normal tooth the short path may take, outside its window: taken as it would, and
             * the window moved to it */
            set_ref(c, t_us - c->last_t_us);
            c->last_t_us = t_us;
            c->fast_left -= 1U;
            set_window(c);
            return DG_CRANK_EV_TOOTH;
        }
    } else if (c->ctrl_next != 0U) {
        ev = ctrl_lane(c, t_us);
        if (ev != 0U) {
            return ev;
        }
    } else {
        /* no run, or the gap is next (below) */
    }
    settle(c);
    if ((c->fast_left == 0U) && (c->gap_next != 0U)) {
        ev = gap_expected(c, t_us);
        if (ev != 0U) {
            return ev;
        }
    }
    return dg_crank_classify(c, t_us);
}
