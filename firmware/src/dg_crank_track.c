/* dieselgov firmware: the crank decoder while synchronised: which wheel position an edge takes,
 * the edges that take none (noise), and the checks that drop or restore the sync. The search for
 * the gap and the entry points are in dg_crank.c, the fast paths in dg_crank_fast.c.
 *
 * While synced the decoder knows the wheel: from the last accepted tooth, the positions ahead are
 * one pitch apart, m + 1 pitches across the gap. An edge p after the last accepted one, against the
 * period reference lp (the last accepted period per pitch), takes the position of the first of
 * these it fits, or none:
 *
 *   T1 noise         p < 0.75 lp (or below min_period_us): rejected, not timed (T5, T6).
 *   T2 the gap       at the tooth before the gap, nothing told lost: p in [m + 0.5, m + 1.5] lp.
 *   T3 a tooth       nothing told lost: p in [0.75, 1.375) lp, the next tooth (where the gap is due
 *                    instead: the gap is missing, T7). Narrower than the search's normal class ([0.75,
 *                    1.5)): a tooth changes its period by a few per cent from the last (cranking
 *                    included), and an extra edge halfway after a missing tooth comes at 1.5 pitches:
 *                    [1.375, 1.625) lp is noise, between a tooth and two pitches.
 *   T4 positions     p spans P = round(p / lp) pitches, within P/8 + 1/8 of a pitch for P <= 3 and
 *                    half a pitch above (the gap's window for P = m + 1 = 3; P = 1 as T3, [0.75,
 *                    1.375)): the
 *                    position P pitches on, after j skipped ones, for j from n - 1 - n/32 (at least
 *                    0) to n + 1, n the edges told lost (dg_crank_lost, added up across rejected
 *                    edges). j < n: some of the lost frames were noise edges, not teeth (few: a long
 *                    loss is counted, not timed, T8); j = n: each lost frame a tooth; j = n + 1: one
 *                    tooth more missing than told (a sensor tooth missing, odd, T5). Skipped
 *                    control points are timed by interpolation (skip_positions); the gap among the
 *                    skipped positions turns the revolution. TOOTH_TIME when anything was skipped.
 *   T5 odd edges     noise and a tooth missing that no count told are odd: TOOTH_TIME. Odd edges with
 *                    at most one clean tooth between them make a cluster; the third in a cluster drops
 *                    the sync (SYNC_LOSS): a reference that is a multiple or a fraction of the tooth
 *                    period gives them on every other edge, or every one (at twice the period every
 *                    other tooth is noise, at half of it every tooth one missing); a wheel with single
 *                    faults, or two faults together (a noise edge next to a missing tooth), does not.
 *   T6 the reference a tooth of P pitches renews the reference with its period per pitch, unless its
 *                    time is doubtful: a single tooth (T3) outside [7/9, 9/7] of the reference, or a
 *                    span of P >= 2 pitches (T4) more than an eighth of a pitch off its position. No
 *                    tooth changes its period that much from the last (cranking included: about 10 %
 *                    in the engine model), but a noise edge that took a missing tooth's place does;
 *                    kept, the reference goes on placing the teeth after it (the gap, T2, renews it as
 *                    before: at a low speed the gap's time varies with the compression strokes). The
 *                    short paths take plain teeth only (within [7/9, 9/7], dg_crank_period_plain).
 *   T7 the count     an edge that fits no position: the gap's window (T2) at another tooth is the gap
 *                    at a wrong count: resync on it (SYNC_LOSS); a period of [0.75, 1.5) where the gap
 *                    is due is the gap missing: sync dropped (SYNC_LOSS), the search goes on. When the
 *                    count was within DG_CRANK_HINT_TEETH of the wheel's (the gap that many teeth early,
 *                    or the search finding it within as many edges), no gap was missed, so the
 *                    revolution is the one the count had: the phase is kept. An edge inside the span
 *                    of the positions (above 1.375 lp, below the last position's window) is noise (T1);
 *                    past it the count is lost (TOOTH_TIME, SYNC_LOSS) and the edge starts a search.
 *   T8 counted       the count lost (T7) on an edge after n > 0 edges told lost: a bus silence, the
 *                    speed changed too much meanwhile for the time to fit. The frames' count says
 *                    which position the edge is (n + 1 on), so where the search's gap must come and
 *                    the revolution after it: a gap found there (within DG_CRANK_HINT_TEETH edges)
 *                    restores the phase (count_hint); elsewhere the phase waits for the cam.
 *
 * Scaling and overflow: p <= stop_us < 2^29 (checked first), 1 <= lp <= 2 max_period_us <= 2^21, so 8 p,
 * 11 lp, (2 m + 3) lp < 2^32; P = round(p / lp) with P lp <= p + lp / 2 < 2^30; the walk of the positions
 * stops once its pitches pass P, so they stay at most P + teeth and (2 pitches + 1) lp is formed only for
 * pitches <= P; pitches x max_period_us in 64 bits.
 */
#include <stddef.h>
#include <stdint.h>

#include "dg_crank.h"
#include "dg_crank_int.h"
#include "dg_crank_track.h"
#include "dg_status.h"

/* The n wheel positions after `from` were skipped (a lost tooth or the gap) between the last
 * edge and the edge at t_us, p after it. A control point among them is timed by linear
 * interpolation across the skip (the speed hardly changes within a few degrees) and reported on
 * the edge at t_us (pending_ctrl), so one lost tooth does not cost a control step.
 * Scaling and overflow: p * i / (n + 1) in 64 bits, p < 2^30, i <= n < 2 teeth. */
static void skip_positions(dg_crank_t *c, uint32_t from, uint32_t n, uint32_t p)
{
    uint32_t i;
    for (i = 1U; i <= n; i++) {
        uint32_t pos = from + i;
        uint32_t bit = c->ctrl_bit;
        if (pos >= c->cal.teeth) {
            pos -= c->cal.teeth; /* past the gap: the other revolution (from + n < 2 teeth) */
            bit ^= 3U;
        }
        if (is_ctrl_pos(c, pos, bit) != 0) {
            uint32_t t_i = c->last_t_us + (uint32_t)(((uint64_t)p * (uint64_t)i) / ((uint64_t)n + 1U));
            if (c->have_ctrl != 0U) {
                c->h_us = t_i - c->last_ctrl_t_us;
                c->pending_ctrl = 1U;
            }
            c->last_ctrl_t_us = t_i;
            c->have_ctrl = 1U;
        }
    }
}

/* Book-keeping for an accepted tooth with a known index (c->tooth already set): angle, cam
 * watchdog and control point. Returns the events of this tooth. */
uint32_t dg_crank_synced_tooth(dg_crank_t *c, uint32_t t_us)
{
    uint32_t ev = DG_CRANK_EV_TOOTH;

    if (c->odd_edge != 0U) { /* a cluster of odd edges ends with two clean teeth (T5) */
        c->odd_quiet = (uint8_t)(c->odd_quiet + 1U);
        if (c->odd_quiet >= 2U) {
            c->odd_edge = 0U;
            c->odd_quiet = 0U;
        }
    }
    if (c->pending_ctrl != 0U) { /* a control point skipped just before this edge */
        c->pending_ctrl = 0U;
        ev |= DG_CRANK_EV_CONTROL;
    }
    c->last_t_us = t_us;
    c->edges = dg_sat_inc(c->edges);
    c->angle_deg10 = tooth_angle(c, c->tooth);
    c->teeth_since_cam = dg_sat_inc(c->teeth_since_cam);
    if ((c->phase_known != 0U) && (c->teeth_since_cam > c->cam_limit)) {
        c->status |= DG_FAULT_CAM; /* cam edge missing: the phase is kept by counting */
    }
    /* Control points are found from the angle as if rev 0 while the phase is unknown. */
    if (is_ctrl_pos(c, c->tooth, c->ctrl_bit) != 0) {
        ev |= time_ctrl(c, t_us);
    }
    return ev;
}

/* Sync lost with a usable edge at t: counted, SYNC_LOSS; the search goes on with a confirmed
 * period reference (tooth = 1, see dg_crank.c). */
uint32_t dg_crank_lose_sync(dg_crank_t *c, uint32_t t_us)
{
    dg_crank_drop_sync(c);
    c->status |= DG_FAULT_SYNC_LOSS;
    c->sync_losses = dg_sat_inc(c->sync_losses);
    c->tooth = 1U;
    c->last_t_us = t_us;
    c->edges = dg_sat_inc(c->edges);
    return DG_CRANK_EV_TOOTH;
}

/* One more odd edge (T5): TOOTH_TIME; returns 1 when it is the third of its cluster (the caller
 * drops the sync). */
int dg_crank_count_odd(dg_crank_t *c)
{
    c->status |= DG_FAULT_TOOTH_TIME;
    c->odd_quiet = 0U;
    if (c->odd_edge >= 2U) {
        return 1;
    }
    c->odd_edge = (uint8_t)(c->odd_edge + 1U);
    return 0;
}

/* The reference after the gap of period p (T6): p / (m + 1) when p lies within an eighth of a pitch of
 * m + 1 pitches of the reference, else the reference kept. Scaling and overflow: as dg_crank_gap_snug. */
uint32_t dg_crank_gap_ref(const dg_crank_t *c, uint32_t p)
{
    const uint32_t lp = c->last_period_us;
    const uint32_t w = (c->cal.missing + 1U) * lp;
    const uint32_t d = (p >= w) ? (p - w) : (w - p);
    return ((8U * d) <= lp) ? (p / (c->cal.missing + 1U)) : lp;
}

/* True when the gap's period p lies within 3/8 of a pitch of m + 1 pitches of the reference: the gap
 * taken at once (T2); a looser one (the gap's window is half a pitch either way) is held for the next
 * edge (T9). Scaling and overflow: p <= gap_max_us < 2^29, (m + 1) lp < 2^31, 8 d < 2^32. */
int dg_crank_gap_snug(const dg_crank_t *c, uint32_t p)
{
    const uint32_t lp = c->last_period_us;
    const uint32_t w = (c->cal.missing + 1U) * lp;
    const uint32_t d = (p >= w) ? (p - w) : (w - p);
    return ((8U * d) <= (3U * lp)) ? 1 : 0;
}

/* A fit of the position kind. */
fit_t dg_crank_position(uint32_t tooth, uint32_t pitches, uint32_t crossed, uint32_t odd, uint32_t told,
                      uint32_t ref, uint32_t doubt)
{
    fit_t f;
    f.kind = FIT_POSITION;
    f.tooth = tooth;
    f.pitches = pitches;
    f.crossed = crossed;
    f.odd = odd;
    f.told = told;
    f.ref = ref;
    f.doubt = doubt;
    return f;
}

/* A fit of another kind. */
static fit_t other(fit_kind_t kind)
{
    return (fit_t){kind, 0U, 0U, 0U, 0U, 0U, 0U, 0U};
}

/* T4 for a long loss (DG_CRANK_LONG_LOSS edges told or more): the count places the edge, n + 1 on;
 * its time only has to be one the engine can take for those pitches (a period of 7/8 .. 2 of the
 * reference: it slows without fuel, it does not race); else the count is lost (T8). */
static fit_t fit_long_loss(const dg_crank_t *c, uint32_t p)
{
    const uint32_t lp = c->last_period_us;
    const uint32_t m = c->cal.missing;
    const uint32_t last = c->last_tooth;
    const uint32_t lost = c->lost_edges;
    const uint32_t maxp = c->cal.max_period_us;
    const uint32_t tooth = c->tooth;
    const uint32_t idx = tooth + lost + 1U;      /* from tooth 0 of this revolution, < 2^10 */
    const uint32_t e = last + 1U;                /* edges per revolution */
    const uint32_t crossings = idx / e;
    const uint32_t span = (lost + 1U) + (crossings * m); /* pitches: < 2^10 + 2^9 x 360 */
    if (((uint64_t)p * 8U >= (uint64_t)span * 7U * lp) && ((uint64_t)p <= (uint64_t)span * 2U * lp)) {
        if ((uint64_t)p > ((uint64_t)span * maxp)) {
            return other(FIT_TOO_SLOW);
        }
        /* the reference: the mean period over the loss (the speed changed meanwhile: the next tooth,
         * doubtful against it, is confirmed by the one after, T6) */
        return dg_crank_position(idx % e, span, (crossings & 1U), 0U, 1U, p / span, 0U);
    }
    return other(FIT_LOST);
}

/* T4 (fewer edges told lost than DG_CRANK_LONG_LOSS): the nearest whole number of pitches and the
 * position that many pitches on; T7 when none fits. */
static fit_t fit_pitches(const dg_crank_t *c, uint32_t p)
{
    const uint32_t lp = c->last_period_us;
    const uint32_t m = c->cal.missing;
    const uint32_t last = c->last_tooth;
    const uint32_t lost = c->lost_edges;
    const uint32_t maxp = c->cal.max_period_us;
    uint32_t pstar;
    uint32_t d;
    uint32_t fits;
    uint32_t j;
    uint32_t pitches = 0U;
    uint32_t tooth = c->tooth;
    uint32_t crossed = 0U;

    /* T4: the nearest whole number of pitches, and the position that many pitches on */
    pstar = ((2U * p) + lp) / (2U * lp); /* >= 1: p >= 0.75 lp */
    d = dg_absdiff(p, pstar * lp);
    fits = 0U;
    if (pstar == 1U) {
        if ((8U * p) < (11U * lp)) {
            fits = 1U;
        }
    } else if (pstar <= 3U) {
        if ((8U * d) <= ((pstar + 1U) * lp)) {
            fits = 1U;
        }
    } else if ((2U * d) <= lp) {
        fits = 1U;
    } else {
        /* more than half a pitch off */
    }
    for (j = 0U; (j <= (lost + 1U)) && (pitches <= pstar); j++) {
        if (tooth >= last) {
            pitches += m + 1U;
            tooth = 0U;
            crossed = 1U;
        } else {
            pitches += 1U;
            tooth += 1U;
        }
        if ((fits != 0U) && (pitches == pstar) && ((j + 1U + (lost / 32U)) >= lost) &&
            ((j >= lost) || ((8U * d) <= lp))) {
            if ((uint64_t)p > ((uint64_t)pitches * (uint64_t)maxp)) {
                return other(FIT_TOO_SLOW);
            }
            return dg_crank_position(tooth, pitches, crossed, (j > lost) ? 1U : 0U, ((j != 0U) || (lost != 0U)) ? 1U : 0U,
                            ((8U * d) <= lp) ? (p / pitches) : lp, 0U);
        }
    }
    /* T7: no position fits. The walk stopped past p (pitches > pstar: the edge lies inside the span of
     * the positions) or at the last position, n + 2 steps on (pitches <= pstar <= p / lp + 1). */
    if (((2U * p) >= ((2U * m + 1U) * lp)) && ((2U * p) <= ((2U * m + 3U) * lp))) {
        return (p > c->gap_max_us) ? other(FIT_TOO_SLOW) : other(FIT_WRONG_GAP);
    }
    if (((8U * p) < (11U * lp)) && (c->tooth == last)) {
        return other(FIT_GAP_MISSING);
    }
    if ((pitches > pstar) || ((2U * p) < (((2U * pitches) + 1U) * lp))) {
        return other(FIT_NOISE); /* inside the span of the positions: above 1.375 lp, between windows */
    }
    return other(FIT_LOST);
}

/* The edge p after the last accepted one, against the state (see the file comment); changes
 * nothing. */
fit_t dg_crank_fit(const dg_crank_t *c, uint32_t p)
{
    const uint32_t lp = c->last_period_us;
    const uint32_t m = c->cal.missing;
    const uint32_t last = c->last_tooth;
    const uint32_t lost = c->lost_edges;
    const uint32_t maxp = c->cal.max_period_us;

    if ((p == 0U) || (p < c->cal.min_period_us)) {
        return other(FIT_NOISE); /* T1 */
    }
    if (p > c->stop_us) {
        return other(FIT_TOO_SLOW); /* longer than any class allows: the engine stopped */
    }
    if (lp == 0U) {
        return other(FIT_NO_REF); /* (accepted periods of less than a microsecond per pitch) */
    }
    if ((4U * p) < (3U * lp)) {
        return other(FIT_NOISE); /* T1 */
    }
    /* T2: the gap where it is due */
    if ((c->tooth == last) && (lost == 0U) && ((2U * p) >= ((2U * m + 1U) * lp)) &&
        ((2U * p) <= ((2U * m + 3U) * lp))) {
        if (p > c->gap_max_us) {
            return other(FIT_TOO_SLOW);
        }
        return (dg_crank_gap_snug(c, p) != 0) ? dg_crank_position(0U, m + 1U, 1U, 0U, 0U, dg_crank_gap_ref(c, p), 0U)
                                              : other(FIT_GAP_LOOSE);
    }
    /* T3: the next tooth */
    if ((lost == 0U) && ((8U * p) < (11U * lp))) {
        if (p > maxp) {
            return other(FIT_TOO_SLOW);
        }
        if (c->tooth >= last) {
            return other(FIT_GAP_MISSING);
        }
        if ((dg_crank_period_plain(c, p) != 0) || ((c->doubt_p != 0U) && (dg_plain_pair(p, c->doubt_p) != 0))) {
            return dg_crank_position(c->tooth + 1U, 1U, 0U, 0U, 0U, p, 0U); /* plain, or a change the last tooth began */
        }
        return dg_crank_position(c->tooth + 1U, 1U, 0U, 0U, 0U, lp, p); /* doubtful: the reference kept */
    }
    if (lost >= DG_CRANK_LONG_LOSS) {
        return fit_long_loss(c, p); /* T4 for a long loss */
    }
    return fit_pitches(c, p); /* T4, else T7 */
}

/* The edge at t_us, p after the last accepted one, takes the position of the fit f. */
uint32_t dg_crank_take_position(dg_crank_t *c, uint32_t t_us, uint32_t p, const fit_t *f)
{
    uint32_t ev;
    if ((f->odd != 0U) && (dg_crank_count_odd(c) != 0)) {
        return dg_crank_lose_sync(c, t_us);
    }
    if (f->told != 0U) {
        c->status |= DG_FAULT_TOOTH_TIME;
    }
    if (f->pitches > c->cal.teeth) {
        /* more than a revolution went by (a long loss, T4): its control points are not timed; the next
         * one only arms (h spans one interval) */
        c->have_ctrl = 0U;
        c->pending_ctrl = 0U;
    } else if (f->pitches > 1U) {
        skip_positions(c, c->tooth, f->pitches - 1U, p);
    } else {
        /* the next tooth */
    }
    if ((f->crossed != 0U) && (c->phase_known != 0U)) {
        c->rev = (uint8_t)(c->rev ^ 1U);
        set_ctrl_bit(c);
    }
    if (f->pitches > 1U) {
        note_multi(c, t_us, f->pitches);
    }
    c->lost_taken = c->lost_edges; /* (for T6: the losses this edge accounted for) */
    c->lost_at_us = t_us;
    c->tooth = f->tooth;
    c->lost_edges = 0U;
    set_ref(c, f->ref);
    c->doubt_p = f->doubt;
    ev = dg_crank_synced_tooth(c, t_us);
    if (f->odd != 0U) {
        c->odd_quiet = 0U; /* the odd edge itself is not one of the cluster's clean teeth */
    }
    return ev;
}
