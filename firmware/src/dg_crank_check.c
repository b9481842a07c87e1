/* dieselgov firmware: the synced crank decoder's checks of its count: the noise edge that shows the
 * last accepted edge was the noise (T6), the gap at a wrong count and the gap missing (T7), the hint a
 * lost count leaves the search (T8), the edges held for the next one to tell (T9), and the full
 * classification of an edge while synced that dispatches to them. The rules T1..T9 are described in
 * dg_crank_track.c, which finds the positions.
 */
#include <stddef.h>
#include <stdint.h>

#include "dg_crank.h"
#include "dg_crank_int.h"
#include "dg_crank_track.h"
#include "dg_status.h"

/* The search's gap should be its `due`-th edge (0: this one, already past), the revolution after it
 * `rev_after` (within DG_CRANK_HINT_TEETH edges: dg_crank.c, search_sync). */
static void set_hint(dg_crank_t *c, uint32_t due, uint8_t rev_after)
{
    c->hint_on = 1U;
    c->hint_due = (uint16_t)due; /* <= teeth */
    c->hint_seen = 0U;
    c->hint_rev = rev_after;
}

/* T6, noise first: a noise edge at t_us right after the last accepted edge may show that edge was the
 * noise (an extra edge late in the pitch, or where a tooth went missing, taken as a tooth; the tooth
 * after it then reads as noise). When the last edge was a single pitch, the
 * noise edge is fitted from the edge before it (its tooth, the reference before it, the losses told
 * since): a position it fits more closely than the last edge fitted its own is taken, the last edge
 * dropped as the noise (returns that position's events; a control point it was timed as is not reported
 * twice). Otherwise the noise edge takes the last
 * edge's place when its time fits that edge's pitches (one, or the gap's, a skip's) of the reference
 * before it better: the position stays, the time, the control point's when that edge was one, and the
 * reference (renewed as T6 renews it) move to it (returns 0, as when nothing changes).
 * Scaling and overflow: pitches x prev_period_us < 722 x 2^21; the times since the edge before are
 * below 2^30 (two edges, each within stop_us). */
static uint32_t revise(dg_crank_t *c, uint32_t t_us)
{
    const uint32_t prev = c->prev_period_us;
    int multi = 0;
    uint32_t from;
    uint32_t pitches = 1U;
    uint32_t want;
    uint32_t now;
    uint32_t was;
    if (prev == 0U) {
        return 0U;
    }
    if ((c->multi_at_us == c->last_t_us) && (c->multi_edges == c->edges)) {
        multi = 1;
    }
    if (multi != 0) {
        from = c->multi_from_us;
        pitches = c->multi_pitches;
    } else {
        from = c->last_t_us - ((c->doubt_p != 0U) ? c->doubt_p : c->last_period_us);
    }
    want = pitches * prev;
    now = t_us - from;
    was = c->last_t_us - from;
    if ((multi == 0) && (c->tooth != 0U)) {
        int was_ctrl = 0;
        const uint32_t tooth = c->tooth;
        const uint32_t lp = c->last_period_us;
        const uint32_t doubt = c->doubt_p;
        const uint32_t lost = c->lost_edges;
        fit_t g;
        if ((c->have_ctrl != 0U) && (c->last_ctrl_t_us == c->last_t_us)) {
            was_ctrl = 1;
        }
        c->tooth = tooth - 1U;
        c->last_period_us = prev;
        c->doubt_p = 0U;
        c->lost_edges = lost + ((c->lost_at_us == c->last_t_us) ? c->lost_taken : 0U); /* <= 2 x 255 */
        g = dg_crank_fit(c, now);
        if ((g.kind == FIT_POSITION) && (dg_absdiff(now, g.pitches * prev) < dg_absdiff(was, prev))) {
            uint32_t ev;
            if (was_ctrl != 0) {
                /* the control point the dropped edge was timed as (reported then) is timed anew where
                 * it is, from the one before it (the next h spans from there), not reported again */
                c->last_ctrl_t_us = c->last_t_us - c->h_us;
            }
            c->last_t_us = from;
            ev = dg_crank_take_position(c, t_us, now, &g);
            if (was_ctrl != 0) {
                ev &= ~DG_CRANK_EV_CONTROL;
                c->pending_ctrl = 0U;
            }
            return ev;
        }
        c->tooth = tooth;
        c->last_period_us = lp;
        c->doubt_p = doubt;
        c->lost_edges = lost;
    }
    if (dg_absdiff(now, want) >= dg_absdiff(was, want)) {
        return 0U;
    }
    if ((c->have_ctrl != 0U) && (c->last_ctrl_t_us == c->last_t_us)) {
        c->last_ctrl_t_us = t_us; /* it was timed as the control point: the next h spans from here */
    }
    if (multi != 0) {
        c->multi_at_us = t_us; /* (the edge count stays: this edge takes the place of that one) */
        c->last_period_us = ((8U * dg_absdiff(now, want)) <= prev) ? (now / pitches) : prev;
    } else {
        const int plain = dg_plain_pair(now, prev);
        c->last_period_us = (plain != 0) ? now : prev;
        c->doubt_p = (plain != 0) ? 0U : now;
    }
    c->last_t_us = t_us;
    return 0U;
}

/* A noise edge at t_us while synced (T1): rejected, an odd edge (after T6 has looked at it: it may be
 * the tooth, the last accepted edge the noise); the told-lost count is kept for the next edge. */
static uint32_t synced_noise(dg_crank_t *c, uint32_t t_us)
{
    uint32_t ev = 0U;
    c->rejected = dg_sat_inc(c->rejected);
    if (c->gap_hold == 0U) {
        ev = revise(c, t_us);
    }
    if ((dg_crank_count_odd(c) != 0) && (ev == 0U)) {
        /* the third odd edge: sync dropped, the search goes on with the confirmed reference */
        dg_crank_drop_sync(c);
        c->status |= DG_FAULT_SYNC_LOSS;
        c->sync_losses = dg_sat_inc(c->sync_losses);
        c->tooth = 1U;
    }
    return (ev != 0U) ? ev : DG_CRANK_EV_REJECTED;
}

/* Resynchronise on the gap at t_us, p after the last edge: SYNC_LOSS (the count was wrong), tooth 0;
 * the phase kept when keep (the revolution the count had ends here), else lost. */
static uint32_t resync(dg_crank_t *c, uint32_t t_us, uint32_t p, int keep)
{
    c->status |= DG_FAULT_SYNC_LOSS;
    c->sync_losses = dg_sat_inc(c->sync_losses);
    if ((keep != 0) && (c->phase_known != 0U)) {
        c->rev = (uint8_t)(c->rev ^ 1U);
    } else {
        c->phase_known = 0U;
        c->rev = 0U;
    }
    dg_crank_clear_tracking(c);
    return dg_crank_on_gap(c, t_us, p);
}

/* A tooth where the gap is due (T7): sync dropped with SYNC_LOSS, the search goes on with the
 * confirmed reference p; a gap within DG_CRANK_HINT_TEETH + 1 edges restores the phase (the
 * revolution after the gap the count expected). */
static uint32_t gap_missing(dg_crank_t *c, uint32_t t_us, uint32_t p)
{
    c->gap_hold = 0U;
    c->hold_n = 0U;
    const uint8_t known = c->phase_known;
    const uint8_t rev_after = (uint8_t)(c->rev ^ 1U);
    const uint32_t ev = dg_crank_lose_sync(c, t_us);
    set_ref(c, p);
    if (known != 0U) {
        set_hint(c, 0U, rev_after); /* the gap was due at this edge: it comes 1 .. HINT edges late */
    }
    return ev;
}

/* T8: the count is lost on an edge that came after n edges told lost, none of the positions
 * fitting its time (a bus silence: the frames' count tells how many edges went by, modulo 256, while the
 * speed changed too much meanwhile for the time to fit). The search that starts at the edge keeps the
 * count (cnt_*, hint_on = 2); when it finds the gap, dg_crank_count_phase decides the phase. */
static void keep_count(dg_crank_t *c, uint32_t p, uint32_t n, uint32_t tooth, uint8_t rev, uint32_t lp)
{
    c->hint_on = 2U;
    c->hint_rev = rev;
    c->hint_due = (uint16_t)(2U * (c->last_tooth + 1U)); /* <= 720 */
    c->hint_seen = 0U;
    c->cnt_n = (uint16_t)n; /* <= DG_CRANK_MAX_LOST */
    c->cnt_tooth = (uint16_t)tooth;
    c->cnt_p_us = p;
    c->cnt_lp_us = lp;
}

/* T8 at the search's gap: n + 256 k edges went by for some k >= 0 (the count modulo 256). A k fits when
 * the gap the search found lies where that count puts it (within DG_CRANK_HINT_TEETH edges: a tooth
 * missing or an extra edge in the silence) and the time over its pitches is a period between the
 * references before and after the silence (within an eighth: without fuel the engine slows, it does not
 * race). Exactly one k: the revolution follows from its count (returns 1); none or several: 0. k runs to
 * the most the time allows at min_period_us per edge, at most DG_CRANK_ALIAS_MAX.
 * Scaling and overflow: n + 256 k + tooth + 1 + seen < 2^15 + 2^16; pitches x m < 2^31 (pitches < 2^15,
 * m < 360, per revolution); the mean period <= stop_us < 2^29, so 8 mean < 2^32; 9 x the reference <
 * 2^25. */
int dg_crank_count_phase(const dg_crank_t *c, uint8_t *rev)
{
    const uint32_t e = c->last_tooth + 1U; /* edges per revolution */
    const uint32_t per = (c->cal.min_period_us != 0U) ? c->cal.min_period_us : 1U;
    const uint32_t kmax = (c->cnt_p_us / per) / (DG_CRANK_MAX_LOST + 1U);
    const uint32_t now = c->last_period_us; /* the search's confirmed reference: after the silence */
    const uint32_t lo = (now < c->cnt_lp_us) ? now : c->cnt_lp_us;
    const uint32_t hi = (now < c->cnt_lp_us) ? c->cnt_lp_us : now;
    uint32_t k;
    int found = 0;
    if ((kmax > DG_CRANK_ALIAS_MAX) || (lo == 0U)) {
        return 0;
    }
    for (k = 0U; k <= kmax; k++) {
        const uint32_t idx = (uint32_t)c->cnt_tooth + (uint32_t)c->cnt_n + ((DG_CRANK_MAX_LOST + 1U) * k) + 1U;
        const uint32_t pitches = (idx - (uint32_t)c->cnt_tooth) + ((idx / e) * c->cal.missing);
        const uint32_t mean = c->cnt_p_us / pitches;
        const uint32_t g = idx + (uint32_t)c->hint_seen; /* the gap edge's index from tooth 0 of hint_rev */
        const uint32_t r = g % e;
        if (((8U * mean) >= (7U * lo)) && ((8U * mean) <= (9U * hi)) &&
            ((r <= DG_CRANK_HINT_TEETH) || (r >= (e - DG_CRANK_HINT_TEETH)))) {
            if (found != 0) {
                return 0; /* two counts fit: the count cannot tell */
            }
            found = 1;
            *rev = (uint8_t)(c->hint_rev ^ (((g + DG_CRANK_HINT_TEETH) / e) & 1U));
        }
    }
    return found;
}

/* T9: an edge that fits no position where the gap is due (a tooth's period: a tooth the count did not
 * expect, or noise inside the gap), or that looks like the gap at another tooth (the gap early, or
 * noise after a tooth that went missing or lost): held (provisionally rejected, an odd edge) for the
 * edges after it to tell (resolve_hold). kind: 1 the gap due, 2 the gap early. */
static uint32_t hold(dg_crank_t *c, uint32_t t_us, uint8_t kind)
{
    c->gap_hold = kind;
    c->hold_n = 1U;
    c->hold_t_us = t_us;
    return DG_CRANK_EV_REJECTED;
}

/* The held edges were noise: counted as rejected, and an odd edge (the cluster's count saturates:
 * the decision is made, the edge after them is taken). */
static void held_noise(dg_crank_t *c)
{
    uint32_t i;
    for (i = 0U; i < c->hold_n; i++) {
        c->rejected = dg_sat_inc(c->rejected);
    }
    (void)dg_crank_count_odd(c);
    c->gap_hold = 0U;
    c->hold_n = 0U;
}

/* True when p is the gap's period against the reference lp (m + 0.5 .. m + 1.5 pitches) and
 * plausible. Scaling and overflow: p <= stop_us < 2^29, (2 m + 3) lp < 2^32. */
static int gap_like(const dg_crank_t *c, uint32_t p, uint32_t lp)
{
    const uint32_t m = c->cal.missing;
    return ((p <= c->gap_max_us) && ((2U * p) >= ((2U * m + 1U) * lp)) && ((2U * p) <= ((2U * m + 3U) * lp)))
           ? 1 : 0;
}

/* True when p is a tooth's period against lp (T3's [0.75, 1.375)). */
static int tooth_like(uint32_t p, uint32_t lp)
{
    return (((4U * p) >= (3U * lp)) && ((8U * p) < (11U * lp))) ? 1 : 0;
}

/* An edge after held ones (T9), p after the last accepted tooth and q after the last held edge. A
 * count that is wrong is told first, since kept it would be wrong again at every gap: where the gap
 * was due (kind 1), the gap after the held edges makes them teeth the count did not expect (it ran
 * ahead: resync here, the phase kept within DG_CRANK_HINT_TEETH of them); a gap-like edge held
 * (kind 2) followed a tooth's period later by this edge was the gap (the count ran behind: resync on
 * it, this edge is tooth 1). Then the count: the gap where it is due (kind 1), or a position from the
 * last accepted tooth, makes the held edges noise. Where the gap is due, an edge before the gap's
 * window a tooth's period after the held one is held too (up to DG_CRANK_HINT_TEETH), one more tooth
 * after them drops the sync (gap_missing, as many edges of its hint used). Anything else: the held
 * edges were noise and this edge is classified as usual.
 * Scaling and overflow: q < p <= stop_us < 2^29; the held gap's period over m + 1. */
static uint32_t resolve_hold(dg_crank_t *c, uint32_t t_us, uint32_t p, uint32_t *rest)
{
    const uint32_t q = t_us - c->hold_t_us;
    const uint32_t lp = c->last_period_us;
    const uint32_t m = c->cal.missing;
    fit_t f;
    if (c->gap_hold == 3U) {
        /* the gap where it was due, loose: a tooth after it (its period per pitch) makes it the gap */
        const uint32_t qp = c->hold_t_us - c->last_t_us;
        const uint32_t gp = qp / (m + 1U);
        if ((tooth_like(q, gp) != 0) && (q <= c->cal.max_period_us)) {
            c->gap_hold = 0U;
            c->hold_n = 0U;
            f = dg_crank_position(0U, m + 1U, 1U, 0U, 0U, lp, 0U); /* the reference kept (T6) */
            *rest = 1U; /* this edge, from the gap */
            return dg_crank_take_position(c, c->hold_t_us, qp, &f);
        }
    } else if (c->gap_hold == 2U) {
        const uint32_t qp = c->hold_t_us - c->last_t_us;
        const uint32_t gp = qp / (m + 1U); /* the held gap's period per pitch */
        if ((tooth_like(q, gp) != 0) && (q <= c->cal.max_period_us)) {
            const uint32_t early = c->last_tooth - c->tooth;
            c->gap_hold = 0U;
            c->hold_n = 0U;
            /* (its SYNC event comes with this edge, tooth 1: the edge that confirmed the gap) */
            *rest = 1U; /* this edge, from the gap */
            return resync(c, c->hold_t_us, qp, (early <= DG_CRANK_HINT_TEETH) ? 1 : 0);
        }
    } else {
        if (gap_like(c, q, lp) != 0) {
            c->gap_hold = 0U;
            c->hold_n = 0U;
            c->last_t_us = c->hold_t_us; /* the last held edge was the tooth before the gap */
            return resync(c, t_us, q, 1); /* the count ran ahead by the held edges, at most HINT */
        }
        if ((c->hold_n == 1U) && (c->lost_edges == 0U) && (gap_like(c, p, lp) != 0)) {
            /* T2: the gap where it is due (snug or loose: the held edge makes it likelier, not less);
             * two held edges a tooth apart are teeth, not noise */
            held_noise(c);
            f = dg_crank_position(0U, m + 1U, 1U, 0U, 0U, dg_crank_gap_ref(c, p), 0U);
            return dg_crank_take_position(c, t_us, p, &f);
        }
        if ((2U * p) < ((2U * m + 1U) * lp)) {
            if ((4U * q) < (3U * lp)) {
                return synced_noise(c, t_us); /* noise after a held edge: the hold stays */
            }
            if ((c->hold_n < DG_CRANK_HINT_TEETH) && (tooth_like(q, lp) != 0)) {
                c->hold_n = (uint8_t)(c->hold_n + 1U);
                c->hold_t_us = t_us;
                return DG_CRANK_EV_REJECTED;
            }
        }
    }
    f = dg_crank_fit(c, p);
    if ((f.kind == FIT_POSITION) && ((c->gap_hold != 1U) || (c->hold_n == 1U))) {
        held_noise(c);
        return dg_crank_take_position(c, t_us, p, &f);
    }
    if ((c->gap_hold == 1U) && ((tooth_like(q, lp) != 0) || (c->hold_n > 1U))) {
        const uint8_t n = c->hold_n;
        uint32_t ev;
        c->gap_hold = 0U;
        c->hold_n = 0U;
        ev = gap_missing(c, t_us, q);
        c->hint_seen = n;
        return ev;
    }
    held_noise(c);
    *rest = 1U; /* this edge, as usual */
    return 0U;
}

/* An edge while synced with no edge held: its fit acted on (see dg_crank_track.c, T1..T9). */
static uint32_t classify_fresh(dg_crank_t *c, uint32_t t_us, uint32_t p)
{
    const fit_t f = dg_crank_fit(c, p);
    uint32_t ev;
    switch (f.kind) {
    case FIT_POSITION:
        ev = dg_crank_take_position(c, t_us, p, &f);
        break;
    case FIT_NOISE:
        ev = synced_noise(c, t_us);
        break;
    case FIT_GAP_MISSING:
        ev = hold(c, t_us, 1U);
        break;
    case FIT_WRONG_GAP:
        ev = hold(c, t_us, 2U);
        break;
    case FIT_GAP_LOOSE:
        ev = hold(c, t_us, 3U);
        break;
    case FIT_TOO_SLOW:
        ev = dg_crank_too_slow(c, t_us);
        break;
    default: {
        /* FIT_LOST, FIT_NO_REF: the count is lost, the edge starts a new search (with the count's
         * hint, T8) */
        const uint32_t n = c->lost_edges;
        const uint32_t tooth = c->tooth;
        const uint8_t rev = c->rev;
        const uint32_t lp = c->last_period_us;
        const uint8_t known = c->phase_known;
        ev = dg_crank_restart_at(c, t_us);
        c->status |= DG_FAULT_TOOTH_TIME | DG_FAULT_SYNC_LOSS;
        c->sync_losses = dg_sat_inc(c->sync_losses);
        if ((f.kind == FIT_LOST) && (known != 0U)) {
            /* (n may be 0: 256 edges lost tell a step of 0 modulo 256; the time says they went by) */
            keep_count(c, p, n, tooth, rev, lp);
        }
        break;
    }
    }
    return ev;
}

uint32_t dg_crank_classify_synced(dg_crank_t *c, uint32_t t_us, uint32_t p)
{
    uint32_t ev = 0U;
    uint32_t rest = 1U;
    if (c->gap_hold != 0U) {
        rest = 0U;
        ev = resolve_hold(c, t_us, p, &rest);
    }
    if (rest != 0U) {
        /* (still synced: resolve_hold left this edge to be classified from the state it made) */
        ev |= classify_fresh(c, t_us, t_us - c->last_t_us);
    }
    return ev;
}
