/* dieselgov firmware: crank and cam decoder for a 60-2 crank wheel and a one-edge cam.
 *
 * See dg_crank.h for the angle and time conventions. The decoder classifies each crank edge by
 * the ratio of its period p to the period of the last normal tooth (last_period_us), comparing
 * 32-bit products of integers (no floating point; the only divisors are calibration constants
 * that cal_valid() has checked to be non-zero):
 *
 *   p / last_period <  0.75               noise (bounce, extra edge): rejected, not timed
 *   0.75 <= ratio   <  1.5                a normal tooth (one pitch)
 *   1.5  <= ratio   <  2.5                one tooth missing (two pitches), outside the gap
 *                                         (tested after the gap, so absent when m == 1)
 *   m + 0.5 <= ratio <= m + 1.5           the gap (m + 1 pitches; m = missing = 2: [2.5, 3.5])
 *   anything else                         implausible (TOOTH_TIME): the tooth count is lost;
 *                                         when synced this counts as a sync loss, and the
 *                                         edge starts a new search (as a first edge)
 *
 * The noise limit is 0.75 rather than 0.5 so that an extra edge halfway between two teeth (ratio
 * 0.5) is rejected with margin; a real tooth never comes 25 % early (tooth jitter is a few
 * microseconds against periods of hundreds). Period limits apply per pitch: a class of n pitches
 * is plausible while p <= n * max_period_us; a longer period means the engine stopped (sync is
 * dropped without counting a sync loss and the edge starts a new search, with its own time, see
 * below). The implausible class has no pitch count: only p > stop_us = (m + 2) max_period_us, longer
 * than any class allows, is a stop there. p < min_period_us, and p == 0 (a duplicate timestamp), is
 * rejected as noise.
 *
 * The search for the gap. While not synced, `tooth` is not an index: it is 0 while the period
 * reference is provisional and 1 once a normal tooth has confirmed it (two periods in a row within
 * [0.75, 1.5) of each other, the last one, which becomes the reference, within [min_period_us,
 * max_period_us]). A provisional reference is not used to reject edges: every edge that is not a
 * normal tooth is accepted and its period becomes the new provisional reference, so a start just
 * after the gap does not raise a fault. Once the reference is confirmed, noise is rejected as when
 * synced. The rules that keep a reference the wheel does not have (a multiple of the tooth period
 * after lost edges, a fraction of it after extra ones) from being confirmed, kept or synced on:
 *
 *   S1 provisional   the reference is provisional after: the first period of a search; an edge
 *                    after n edges known to be lost (dg_crank_lost): p / (n + 1), TOOTH_TIME (p
 *                    spans n + 1 pitches, more if the gap was among them); while provisional, any
 *                    edge that is not a normal tooth (its period, up to max_period_us for the
 *                    implausible class); S2, S3 and S4 below. A first period > max_period_us (also
 *                    when it is the gap at a speed where the gap is longer than max_period_us: a
 *                    search that starts at the tooth before the gap then), or p / (n + 1) >
 *                    max_period_us, is too slow: TOOTH_TIME, a new search.
 *   S2 sync          only on a confirmed reference (DG_CRANK_EV_SYNC with tooth 0). A period of the
 *                    gap's class against a provisional one is the next provisional reference, as any
 *                    other (p / (m + 1) when p > max_period_us: the gap at a low speed); the search
 *                    syncs on the next gap (a search whose first edges are teeth 56, 57, or 57 alone,
 *                    syncs one revolution later). A provisional reference is thus the last period
 *                    itself, per pitch only where the pitches are told (S1) or it is a gap longer
 *                    than max_period_us after a tooth that was not: clean edges confirm it within
 *                    two edges.
 *   S3 odd edges     against a confirmed reference, noise (rejected) and one tooth missing (accepted,
 *                    the reference kept) are odd edges, TOOTH_TIME. A second odd edge with at most
 *                    one edge between the two drops the reference, and its own period becomes the
 *                    provisional one (the edge is accepted, not counted as rejected). At k times the
 *                    tooth period every k-th tooth only is normal (k = 2: every other one is noise);
 *                    at half of it every tooth is one missing; a real wheel with one noise edge or
 *                    one lost tooth at a time does neither. (A third of the period reads every tooth
 *                    as the gap: a sync at a wrong tooth, dropped with SYNC_LOSS two edges later,
 *                    T9 in dg_crank_track.c.)
 *   S4 timeout       the search's time, search_left, is sync_limit = 2 (teeth - missing) + 4 edges
 *                    (120 for 60-2): every edge it classifies counts (accepted, rejected, or one
 *                    that restarts the reference), including the plain teeth of the short path. A
 *                    clean search syncs within 60 edges after its first one from any tooth (S2), so
 *                    the limit allows one missed gap and a margin. When the edge that uses the last
 *                    of it has not synced: DG_FAULT_SYNC_LOSS, counted in sync_losses, and the
 *                    search starts again by itself (reference measured anew from the last accepted
 *                    edge, time renewed); it syncs once clean edges come. A new search with its own
 *                    time starts when sync is dropped, at a stop or a too slow period (above), and at
 *                    a timeout; not at the other faults met while searching (an implausible period
 *                    measures the reference anew, S1, S3), so that no pattern of faults keeps the
 *                    decoder searching without SYNC_LOSS, other than the engine stopping.
 *
 * S7 cam first    a cam edge while searching is kept (its place in the edges, the losses told counted);
 *                    the gap the search then finds within a revolution of it tells which tooth it
 *                    followed: at the cam tooth, the phase comes with the sync (search_sync), as the
 *                    cam would give it a revolution later.
 * S6 losses told  edges told lost against a confirmed reference whose period over them is a plain one
 *                    (15/17 .. 17/15 of it) keep it confirmed: they were teeth of that period (a gap
 *                    among a few of them adds m pitches, far from plain; one among many is missed, as
 *                    the lost edges are, and the search goes on to the next). Else S1.
 * S5 hint         a search that starts where the synced count lost its place (the expected gap
 *                    missing, or a long loss told by the frame count) may know where the gap must
 *                    come and which revolution follows it (hint_on): a gap found there, within
 *                    DG_CRANK_HINT_TEETH edges, restores the phase with the sync (search_sync; the
 *                    rules that give hints are T7, T8 in dg_crank_track.c).
 *
 * A first sync is checked at the next gap. While synced, the decoder knows the wheel: every edge
 * takes the position its time fits, counting across edges told lost and teeth missing, or none
 * (noise); a gap at a wrong count, a tooth where the gap is due and clusters of odd edges are the
 * checks that drop or restore the sync. Those rules (T1..T9) are in dg_crank_track.c. Two edges lost
 * in a row (silently) while searching are a period of m + 1 pitches, as the gap is: a sync at a
 * wrong tooth that only the next gap can show (SYNC_LOSS there); told ones (dg_crank_lost) are
 * accounted, S1.
 *
 * Faults and reactions (status bits, dg_status.h; every reaction recovers by itself on clean edges):
 * the decoder's rows of the table in firmware/README.md, "Fault reactions".
 *
 * Events: every accepted edge returns DG_CRANK_EV_TOOTH, including the very first edge and an
 * edge that restarts the search after a stop (its index is unknown). DG_CRANK_EV_SYNC comes with
 * the gap tooth (tooth 0) whenever the index is (re)established by a gap: the first sync and a
 * resync after a gap at the wrong tooth count (with tooth 1 when the edge after the gap confirmed
 * it, dg_crank_track.c T9). A rejected edge (or one held, T9) returns DG_CRANK_EV_REJECTED only;
 * an edge that shows the last accepted one was noise returns the events of the position it takes
 * (T6).
 *
 * A control point inside a skipped position (a missing tooth, or the gap) cannot be timed, so
 * have_ctrl is cleared: the next control point only re-arms, h_us always spans one interval.
 *
 * Counters (edges, rejected, sync_losses, teeth_since_cam) saturate at UINT32_MAX; sync_losses
 * counts the search timeouts (S4) too.
 *
 * Cost: what needs a division is derived at init (dg_crank_init.c); the fast paths that keep plain
 * teeth off this classification are in dg_crank_fast.c.
 *
 * Scaling and overflow: every period product fits 32 bits, the search's clock does not wrap: see
 * firmware/README.md, Proofs, P1.
 */
#include <stddef.h>
#include <stdint.h>
#include "dg_crank.h"
#include "dg_crank_int.h"
#include "dg_status.h"

/* Forget the tooth index (and with it phase and control timing); when synced, a search starts. */
void dg_crank_drop_sync(dg_crank_t *c)
{
    if (c->synced != 0U) {
        search_start(c);
    }
    c->synced = 0U;
    c->phase_known = 0U;
    c->rev = 0U;
    dg_crank_clear_tracking(c);
}

/* What the synced tracking keeps between edges (control timing, odd edges, losses told, doubt, holds),
 * cleared: at a sync loss and at a resync. */
void dg_crank_clear_tracking(dg_crank_t *c)
{
    c->have_ctrl = 0U;
    c->pending_ctrl = 0U;
    c->odd_edge = 0U;
    c->odd_quiet = 0U;
    c->lost_edges = 0U;
    c->doubt_p = 0U;
    c->gap_hold = 0U;
    c->hold_n = 0U;
}

/* Synced on the gap at t_us, p after the last accepted edge: tooth 0 (the phase and the revolution as
 * the caller left them), the reference the gap's per pitch. Returns the events (with DG_CRANK_EV_SYNC). */
uint32_t dg_crank_on_gap(dg_crank_t *c, uint32_t t_us, uint32_t p)
{
    set_ctrl_bit(c);
    note_multi(c, t_us, c->cal.missing + 1U);
    set_ref(c, p / (c->cal.missing + 1U));
    c->tooth = 0U;
    return DG_CRANK_EV_SYNC | dg_crank_synced_tooth(c, t_us);
}

/* Drop sync and restart the search at the edge t as if it were the first edge ever. */
uint32_t dg_crank_restart_at(dg_crank_t *c, uint32_t t_us)
{
    dg_crank_drop_sync(c);
    c->hint_on = 0U;
    c->cam_seen = 0U;
    c->tooth = 0U;
    c->last_period_us = 0U;
    c->prev_period_us = 0U;
    c->last_t_us = t_us;
    c->have_edge = 1U;
    c->edges = dg_sat_inc(c->edges);
    return DG_CRANK_EV_TOOTH;
}

/* The engine turns too slowly for the edge's class (or stopped): TOOTH_TIME, and a new search, with
 * its own time, starts at the edge. */
uint32_t dg_crank_too_slow(dg_crank_t *c, uint32_t t_us)
{
    c->status |= DG_FAULT_TOOTH_TIME;
    search_start(c);
    return dg_crank_restart_at(c, t_us);
}

/* While searching: accept the edge at t_us and make lp the provisional period reference (see the
 * file comment). lp <= 2 max_period_us at every call. */
static uint32_t provisional(dg_crank_t *c, uint32_t t_us, uint32_t lp)
{
    set_ref(c, lp);
    c->tooth = 0U;
    c->odd_at = UINT32_MAX;
    c->last_t_us = t_us;
    c->edges = dg_sat_inc(c->edges);
    return DG_CRANK_EV_TOOTH;
}

/* While searching with a confirmed reference, an edge of period p that does not fit it: noise
 * (noise != 0: rejected) or one tooth missing (accepted, the reference kept). Either sets TOOTH_TIME.
 * The second such edge with at most one edge between the two (the search's clock search_left
 * moved by 1 or 2 since odd_at) is what a reference of a multiple or a fraction of the tooth period
 * gives (at twice the period every other tooth is noise; at half of it every tooth is one missing),
 * and a real wheel does not: the reference is dropped, and the edge (its period p) starts a new
 * provisional one. Scaling and overflow: odd_at >= search_left within a search (the clock counts
 * down), or odd_at = UINT32_MAX with search_left <= sync_limit < 2^10: the difference does not wrap. */
static uint32_t search_odd(dg_crank_t *c, uint32_t t_us, uint32_t p, int noise)
{
    c->status |= DG_FAULT_TOOTH_TIME;
    if ((c->odd_at - c->search_left) <= 2U) {
        return provisional(c, t_us, p);
    }
    c->odd_at = c->search_left;
    if (noise != 0) {
        c->rejected = dg_sat_inc(c->rejected);
        return DG_CRANK_EV_REJECTED;
    }
    c->last_t_us = t_us;
    c->edges = dg_sat_inc(c->edges);
    return DG_CRANK_EV_TOOTH;
}

/* The search has taken sync_limit edges without finding the gap: SYNC_LOSS, counted, and the
 * search starts again (the reference measured anew from the last accepted edge, the time renewed). */
static void search_timeout(dg_crank_t *c)
{
    c->status |= DG_FAULT_SYNC_LOSS;
    c->sync_losses = dg_sat_inc(c->sync_losses);
    c->last_period_us = 0U;
    c->prev_period_us = 0U;
    c->tooth = 0U;
    c->hint_on = 0U;
    search_start(c);
}

/* Reject the edge as noise while searching: no timing update, counted, TOOTH_TIME. */
static uint32_t reject(dg_crank_t *c)
{
    c->rejected = dg_sat_inc(c->rejected);
    c->status |= DG_FAULT_TOOTH_TIME;
    return DG_CRANK_EV_REJECTED;
}

/* The search finds the gap on a confirmed reference at t_us, p after the last edge: synced on tooth
 * 0 (S2). The phase is unknown, unless the gap comes within the hint's edges after an expected gap
 * that was missing (the count was a tooth or two ahead: the revolution after the gap is the one the
 * count expected, S7). */
static uint32_t search_sync(dg_crank_t *c, uint32_t t_us, uint32_t p)
{
    c->synced = 1U;
    c->have_ctrl = 0U;
    c->phase_known = 0U;
    c->rev = 0U;
    if ((c->hint_on == 1U) && (((uint32_t)c->hint_seen + DG_CRANK_HINT_TEETH) >= (uint32_t)c->hint_due)) {
        c->phase_known = 1U; /* (hint_seen <= hint_due + DG_CRANK_HINT_TEETH: classify drops a later hint) */
        c->rev = c->hint_rev;
    } else if (c->hint_on == 2U) {
        uint8_t rev = 0U;
        if (dg_crank_count_phase(c, &rev) != 0) { /* before the reference moves: it needs the search's */
            c->phase_known = 1U;
            c->rev = rev;
        }
    } else {
        /* no hint, or the gap elsewhere than it says */
    }
    if (c->cam_seen != 0U) {
        /* S7: a cam edge while searching, a edges before this one (those told lost among them): it came
         * after tooth last + 1 - a of the revolution this gap ends; at the cam tooth (or one short, as
         * dg_crank_cam takes it) that was revolution 1. Scaling and overflow: the counts saturate; a is
         * used only when at most a revolution. */
        const uint32_t a = (c->edges - c->cam_edges) + (c->lost_total - c->cam_lost) + 1U;
        const uint32_t e = c->last_tooth + 1U;
        if ((a <= e) && (((e - a) == c->cal.cam_tooth) || (((e - a) + 1U) == c->cal.cam_tooth))) {
            if ((c->phase_known != 0U) && (c->rev != 0U)) {
                c->status |= DG_FAULT_CAM; /* the count's hint disagreed with the cam: the cam's */
            }
            c->phase_known = 1U;
            c->rev = 0U;
        }
        c->cam_seen = 0U;
    }
    c->hint_on = 0U;
    return dg_crank_on_gap(c, t_us, p);
}

/* The search's clocks at an edge while not synced: every edge it sees (tooth_slow times it out), and
 * the edges within which a gap may restore the phase (dg_crank_track.c, T7, T8). */
static void search_clock(dg_crank_t *c)
{
    if (c->search_left != 0U) {
        c->search_left -= 1U;
    }
    if (c->hint_on != 0U) {
        const uint32_t seen = (uint32_t)c->hint_seen + 1U + c->lost_edges; /* the edges told lost count too */
        c->hint_seen = (uint16_t)((seen > 0xFFFFU) ? 0xFFFFU : seen);
        if ((uint32_t)c->hint_seen > ((uint32_t)c->hint_due + DG_CRANK_HINT_TEETH)) {
            c->hint_on = 0U;
        }
    }
}

/* Searching, after n edges known to be lost: p spans at least n + 1 pitches (more if the gap was
 * among them), so p / (n + 1) is only a provisional reference (S1) -- unless it is a plain period
 * against a confirmed one: the edges told lost were teeth of that period, the gap not among them,
 * and the reference stays confirmed (S6). n + 1 <= 256. */
static uint32_t after_lost(dg_crank_t *c, uint32_t t_us, uint32_t p)
{
    const uint32_t q = p / (c->lost_edges + 1U);
    c->lost_edges = 0U;
    if (q > c->cal.max_period_us) {
        return dg_crank_too_slow(c, t_us);
    }
    c->status |= DG_FAULT_TOOTH_TIME;
    if ((c->tooth == 1U) && (c->last_period_us != 0U) && (dg_crank_period_plain(c, q) != 0)) {
        set_ref(c, q);
        c->last_t_us = t_us;
        c->edges = dg_sat_inc(c->edges);
        return DG_CRANK_EV_TOOTH;
    }
    return provisional(c, t_us, q);
}

/* A searching edge's period p against the last normal period lp (> 0): the gap, noise, a normal
 * tooth, one tooth missing, or implausible.
 * Scaling and overflow: see the file comment; every product below is of bounded uint32 periods. */
static uint32_t search_period(dg_crank_t *c, uint32_t t_us, uint32_t p)
{
    const uint32_t lp = c->last_period_us;    /* last normal period, <= 2 max_period_us */
    const uint32_t maxp = c->cal.max_period_us;
    const uint32_t m = c->cal.missing;        /* missing teeth */

    /* Longer than any class allows (the gap with a lost tooth, m + 2 pitches, is the longest):
     * the engine stopped; every class below would restart the search on it the same way. */
    if (p > c->stop_us) {
        return dg_crank_too_slow(c, t_us);
    }

    /* The gap: m + 1 pitches. */
    if (((2U * p) >= ((2U * m + 1U) * lp)) && ((2U * p) <= ((2U * m + 3U) * lp))) {
        if (p > ((m + 1U) * maxp)) {
            return dg_crank_too_slow(c, t_us);
        }
        if (c->tooth == 0U) {
            /* a provisional reference is not trusted with a sync: p is the next provisional one (or
             * p / (m + 1) when p itself is too long for a reference: the gap at a low speed) */
            return provisional(c, t_us, (p <= maxp) ? p : (p / (m + 1U)));
        }
        return search_sync(c, t_us, p);
    }

    /* Noise: much shorter than the last normal period. A provisional reference: accept and
     * re-measure; a confirmed one: see search_odd. */
    if ((4U * p) < (3U * lp)) {
        return (c->tooth == 0U) ? provisional(c, t_us, p) : search_odd(c, t_us, p, 1);
    }

    /* A normal tooth: the reference is confirmed. */
    if ((2U * p) < (3U * lp)) {
        if (p > maxp) {
            return dg_crank_too_slow(c, t_us);
        }
        set_ref(c, p);
        c->tooth = 1U;
        c->last_t_us = t_us;
        c->edges = dg_sat_inc(c->edges);
        return DG_CRANK_EV_TOOTH;
    }

    /* One tooth missing (two pitches). */
    if ((2U * p) < (5U * lp)) {
        if (p > (2U * maxp)) {
            return dg_crank_too_slow(c, t_us);
        }
        return (c->tooth == 0U) ? provisional(c, t_us, p) : search_odd(c, t_us, p, 0);
    }

    /* Implausible (several teeth missing, or the engine stopped): with a provisional reference,
     * accept and re-measure; else the reference is measured anew, the search's time runs on. */
    if ((c->tooth == 0U) && (p <= maxp)) {
        return provisional(c, t_us, p);
    }
    c->status |= DG_FAULT_TOOTH_TIME;
    return dg_crank_restart_at(c, t_us);
}

/* Every edge the short path does not take: the full classification (see the file comment): synced
 * (dg_crank_track.c), or a step of the search (search_clock, after_lost, search_period). */
static uint32_t classify(dg_crank_t *c, uint32_t t_us)
{
    uint32_t p;

    if (c->ok == 0U) {
        c->status |= DG_FAULT_BAD_INPUT;
        return 0U;
    }
    if (c->have_edge == 0U) {
        return dg_crank_restart_at(c, t_us); /* first edge ever: only its time is recorded */
    }
    p = t_us - c->last_t_us;
    if (c->synced != 0U) {
        return dg_crank_classify_synced(c, t_us, p); /* dg_crank_track.c */
    }
    search_clock(c);
    if ((p == 0U) || (p < c->cal.min_period_us)) {
        return reject(c);
    }
    if (c->lost_edges != 0U) {
        return after_lost(c, t_us, p);
    }
    if (c->last_period_us == 0U) {
        /* Second edge of a search: a first, provisional period. */
        if (p > c->cal.max_period_us) {
            return dg_crank_too_slow(c, t_us);
        }
        return provisional(c, t_us, p);
    }
    return search_period(c, t_us, p);
}

/* Every edge the short path does not take: the full classification, then the derived state. */
uint32_t dg_crank_classify(dg_crank_t *c, uint32_t t_us)
{
    const uint32_t ev = classify(c, t_us);
    if ((c->ok != 0U) && (c->synced == 0U) && (c->search_left == 0U)) {
        search_timeout(c);
    }
    dg_crank_refresh(c);
    return ev;
}

/* The next edge comes after n lost edges (a frame counter or a capture count says so). */
void dg_crank_lost(dg_crank_t *c, uint32_t n)
{
    if ((c != NULL) && (n <= DG_CRANK_MAX_LOST)) {
        /* added to those told before, across rejected edges (their frames were counted) */
        c->lost_edges = ((DG_CRANK_MAX_LOST - c->lost_edges) < n) ? DG_CRANK_MAX_LOST : (c->lost_edges + n);
        c->lost_total = ((UINT32_MAX - c->lost_total) < n) ? UINT32_MAX : (c->lost_total + n);
        dg_crank_refresh(c);
    }
}

/* A cam edge at t_us: at the cam tooth it fixes the revolution (rev 1); at any other tooth it is
 * a fault (DG_FAULT_CAM) that changes no phase (a known one is kept, see below). The decision is
 * by tooth count only; t_us is not used. */
void dg_crank_cam(dg_crank_t *c, uint32_t t_us)
{
    (void)t_us;
    if (c == NULL) {
        return;
    }
    settle(c);
    if (c->ok == 0U) {
        c->status |= DG_FAULT_BAD_INPUT;
        return;
    }
    if (c->synced != 0U) {
        /* at the cam tooth, or one tooth short of it when the cam tooth's own edge was lost and
         * is not yet known to be missing (the next edge shows it as a missing tooth) */
        if ((c->tooth == c->cal.cam_tooth) || ((c->tooth + 1U) == c->cal.cam_tooth)) {
            if ((c->phase_known != 0U) && (c->rev != 1U)) {
                c->status |= DG_FAULT_CAM; /* the counted phase disagreed with the cam */
            }
            c->rev = 1U;
            c->phase_known = 1U;
        } else {
            /* not at the cam tooth: a fault. A phase known (from an earlier cam edge, kept by
             * counting the gaps since) is kept: the edge more likely follows teeth lost just before
             * it and not yet told (the next frame's count tells), or a faulty cam sensor, than a
             * wrong count of revolutions (a wrong tooth count drops the sync, and the phase with
             * it). No phase yet: the edge gives none. */
            c->status |= DG_FAULT_CAM;
        }
        c->angle_deg10 = tooth_angle(c, c->tooth);
    } else {
        /* searching: kept, so that the gap the search finds can tell where this edge came (S7); not
         * with edges told lost before the next one: they may be before it or after it */
        c->cam_seen = (c->lost_edges == 0U) ? 1U : 0U;
        c->cam_edges = c->edges;
        c->cam_lost = c->lost_total;
    }
    c->teeth_since_cam = 0U;
    dg_crank_refresh(c);
}

/* Microseconds since the last accepted edge (modulo 2^32); 0 before the first edge. */
uint32_t dg_crank_age_us(const dg_crank_t *c, uint32_t now_us)
{
    if ((c == NULL) || (c->have_edge == 0U)) {
        return 0U;
    }
    return now_us - c->last_t_us;
}
