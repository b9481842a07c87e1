/* dieselgov firmware: what the crank decoder's rules (dg_crank.c) and its cycle-budget fast paths
 * (dg_crank_fast.c) share. Internal: included by those two files only. */
#ifndef DG_CRANK_INT_H
#define DG_CRANK_INT_H

#include <stdint.h>

#include "dg_crank.h"

#define DG_CRANK_REV_DEG10   3600U  /* one revolution in tenths of a degree */
#define DG_CRANK_CYCLE_DEG10 7200U  /* one four-stroke cycle */
/* A count this many teeth off the wheel's (the gap that many teeth early, or late) missed no gap:
 * the phase is kept across the resync (dg_crank_track.c, T7). */
#define DG_CRANK_HINT_TEETH 2U
/* The most aliases of a frame count (n + 256 k edges) a count's hint checks (dg_crank_track.c, T8). */
#define DG_CRANK_ALIAS_MAX 64U
/* Edges told lost from which the count, not the time, places the next edge (dg_crank_track.c, T4). */
#define DG_CRANK_LONG_LOSS 8U

/* Add one to a counter, saturating at UINT32_MAX. */
static inline uint32_t dg_sat_inc(uint32_t v)
{
    return (v == UINT32_MAX) ? v : (v + 1U);
}

/* The period reference becomes ref; the one before is kept for T6 (dg_crank_track.c). */
static inline void set_ref(dg_crank_t *c, uint32_t ref)
{
    c->prev_period_us = c->last_period_us;
    c->last_period_us = ref;
}

/* The edge at t_us was accepted `pitches` pitches after the last accepted one (the gap, skipped
 * teeth): recorded for T6 (dg_crank_track.c). Call before last_t_us moves to t_us. */
static inline void note_multi(dg_crank_t *c, uint32_t t_us, uint32_t pitches)
{
    c->multi_at_us = t_us;
    c->multi_from_us = c->last_t_us;
    c->multi_pitches = pitches;
    c->multi_edges = dg_sat_inc(c->edges); /* the count once the edge is booked */
}


/* The revolution used for angles: the counted one when the phase is known, else 0. */
static inline uint32_t angle_rev(const dg_crank_t *c)
{
    return (c->phase_known != 0U) ? (uint32_t)c->rev : 0U;
}

/* Cycle angle of wheel position pos (< teeth) in the revolution angles use now, from the derived
 * constants (no division). Scaling and overflow: angle0 < 7200, pos * pitch < 3600, plus at
 * most 3600: below 14 400, one subtraction reduces it mod 7200. */
static inline uint32_t tooth_angle(const dg_crank_t *c, uint32_t pos)
{
    uint32_t a = c->angle0_deg10 + (pos * c->pitch_deg10) + ((angle_rev(c) != 0U) ? DG_CRANK_REV_DEG10 : 0U);
    return (a >= DG_CRANK_CYCLE_DEG10) ? (a - DG_CRANK_CYCLE_DEG10) : a;
}

/* True when wheel position pos (< teeth) is a control point in the revolution of flag bit `bit`
 * (1: rev 0, 2: rev 1). */
static inline int is_ctrl_pos(const dg_crank_t *c, uint32_t pos, uint32_t bit)
{
    return ((pos < DG_CRANK_MAX_TEETH) && (((uint32_t)c->pos_flags[pos] & bit) != 0U)) ? 1 : 0;
}

/* The pos_flags bit of the revolution angles use now: rev 1 only when the phase is known. */
static inline void set_ctrl_bit(dg_crank_t *c)
{
    c->ctrl_bit = (uint8_t)(((c->phase_known != 0U) && (c->rev != 0U)) ? 2U : 1U);
}

/* A control point at t_us: h_us is the time since the last one (DG_CRANK_EV_CONTROL, once there
 * was one since sync), and it becomes the last. Returns the event bit or 0. */
static inline uint32_t time_ctrl(dg_crank_t *c, uint32_t t_us)
{
    uint32_t ev = 0U;
    if (c->have_ctrl != 0U) {
        c->h_us = t_us - c->last_ctrl_t_us;
        ev = DG_CRANK_EV_CONTROL;
    }
    c->last_ctrl_t_us = t_us;
    c->have_ctrl = 1U;
    return ev;
}

/* The teeth the short path took since the last settling, added to the settled fields (while
 * searching for the gap only the edge counter moves). Scaling and overflow: taken <= the run
 * refresh() allowed: below the gap (angle steps < 3600, one reduction mod 7200), the cam limit
 * and the edge counter's saturation. */
static inline void settle(dg_crank_t *c)
{
    const uint32_t taken = c->run_base - c->fast_left;
    if (taken != 0U) {
        c->edges += taken;
        if (c->synced != 0U) {
            const uint32_t a = c->angle_deg10 + (taken * c->pitch_deg10);
            c->tooth += taken;
            c->teeth_since_cam += taken;
            c->angle_deg10 = (a >= DG_CRANK_CYCLE_DEG10) ? (a - DG_CRANK_CYCLE_DEG10) : a;
        } else {
            c->search_left -= taken; /* taken < search_left (refresh) */
        }
        c->run_base = c->fast_left;
    }
}

/* A search for the gap starts: its time (search_left) is sync_limit edges, nothing odd seen yet. */
static inline void search_start(dg_crank_t *c)
{
    c->search_left = c->sync_limit;
    c->odd_at = UINT32_MAX;
}

/* Forget the tooth index (and with it phase and control timing); when synced, a search starts. */
void dg_crank_drop_sync(dg_crank_t *c);
/* What the synced tracking keeps between edges, cleared (a sync loss, a resync). */
void dg_crank_clear_tracking(dg_crank_t *c);
/* Synced on the gap at t_us, p after the last accepted edge: tooth 0, the gap's reference; the events. */
uint32_t dg_crank_on_gap(dg_crank_t *c, uint32_t t_us, uint32_t p);
/* Drop sync and restart the search at the edge t_us as if it were the first edge ever. */
uint32_t dg_crank_restart_at(dg_crank_t *c, uint32_t t_us);
/* TOOTH_TIME and a new search, with its own time, at the edge t_us (too slow, or a stop). */
uint32_t dg_crank_too_slow(dg_crank_t *c, uint32_t t_us);
/* An accepted tooth with a known index (c->tooth set): angle, cam watchdog, control point. */
uint32_t dg_crank_synced_tooth(dg_crank_t *c, uint32_t t_us);
/* True when the gap's period p is within 3/8 of a pitch of its time (dg_crank_track.c, T2, T9). */
int dg_crank_gap_snug(const dg_crank_t *c, uint32_t p);
/* The reference after the gap of period p (dg_crank_track.c, T6). */
uint32_t dg_crank_gap_ref(const dg_crank_t *c, uint32_t p);
/* T8: does exactly one count of the edges lost across the silence before the search (modulo 256) fit
 * the gap the search has just found and the time it took? Then 1 and *rev the revolution after that
 * gap (dg_crank_check.c). */
int dg_crank_count_phase(const dg_crank_t *c, uint8_t *rev);
/* The full classification of an edge while synced, p after the last accepted one (dg_crank_track.c). */
uint32_t dg_crank_classify_synced(dg_crank_t *c, uint32_t t_us, uint32_t p);

/* Re-derive the short path's run from the state, the settled fields brought up to date first
 * (dg_crank_fast.c): called after every change of those states outside the short path and its lanes. */
void dg_crank_refresh(dg_crank_t *c);
/* Every edge the short path and its lanes do not take: the full classification, then the derived
 * state (dg_crank.c). */
uint32_t dg_crank_classify(dg_crank_t *c, uint32_t t_us);

#endif /* DG_CRANK_INT_H */
