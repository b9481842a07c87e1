/* dieselgov firmware: crank and cam decoder for a 60-2 crank wheel and a one-edge cam.
 *
 * Angles are tenths of a degree of the 720 deg cycle, 0 = firing TDC of cylinder 1. Tooth k
 * (0 = first tooth after the gap) sits at first_tooth_deg10 + k * pitch in each revolution;
 * the cam edge tells the revolution. Times are a free-running 32-bit microsecond timer that
 * wraps at 2^32 (differences are taken modulo 2^32).
 *
 * Sync: the decoder syncs on the gap only with a period reference that two periods in a row have
 * confirmed, drops a reference that edges show not to be the wheel's, accounts the edges told lost,
 * and checks a sync at the next gap (SYNC_LOSS when it comes at the wrong count). A search that has
 * not found the gap within sync_limit = 2 (teeth - missing) + 4 edges sets DG_FAULT_SYNC_LOSS,
 * counts it in sync_losses and starts again by itself. The rules, and every fault with its status
 * bit and reaction, are in the comment at the top of dg_crank.c.
 */
#ifndef DG_CRANK_H
#define DG_CRANK_H

#include <stdint.h>

/* Limits of a usable calibration (dg_crank_init refuses others with DG_FAULT_BAD_INPUT): with
 * them every period product in the decoder fits 32 bits (see firmware/README.md, Proofs, P1). */
#define DG_CRANK_MAX_TEETH 360U              /* teeth of the full wheel, at most */
#define DG_CRANK_MAX_PERIOD_US 0x100000UL    /* max_period_us at most 2^20 us (1.05 s per tooth) */
#define DG_CRANK_MAX_LOST 255U               /* edges told lost before one edge, at most (a frame count
                                                modulo 256 tells no more) */

typedef struct {
    uint32_t teeth;              /* teeth of the full wheel (60) */
    uint32_t missing;            /* missing teeth at the gap (2) */
    uint32_t first_tooth_deg10;  /* angle of tooth 0 in revolution 0 (780 = 78.0 deg) */
    uint32_t cam_tooth;          /* the last tooth before the cam edge, in revolution 1 */
    uint32_t ctrl_phase_deg10;   /* control points at ctrl_phase + k * ctrl_interval (600) */
    uint32_t ctrl_interval_deg10;/* 1200: one firing of six cylinders */
    uint32_t min_period_us;      /* shortest plausible tooth period (overspeed sensor limit) */
    uint32_t max_period_us;      /* longest plausible tooth period (below cranking speed) */
} dg_crank_cal_t;

/* Events returned by dg_crank_tooth (bit set). */
#define DG_CRANK_EV_TOOTH    0x01U  /* a tooth was accepted */
#define DG_CRANK_EV_SYNC     0x02U  /* crank synchronised on this tooth (gap seen, on a confirmed
                                            period reference; checked at the next gap) */
#define DG_CRANK_EV_CONTROL  0x04U  /* this tooth is a control point; h_us and angle are fresh */
#define DG_CRANK_EV_REJECTED 0x08U  /* the edge was rejected as noise */

typedef struct {
    dg_crank_cal_t cal;
    uint32_t last_t_us;       /* time of the last accepted edge */
    uint32_t last_period_us;  /* period of the last normal tooth (the period reference) */
    uint32_t prev_period_us;  /* the reference before the last accepted edge set it (dg_crank_track.c, T6) */
    uint32_t tooth;           /* index of the last accepted tooth, 0..teeth-missing-1 (while not synced:
                                 0 = period reference provisional, 1 = confirmed, see dg_crank.c); settled */
    uint32_t edges;           /* accepted edges since init; settled */
    uint8_t have_edge;        /* at least one edge seen */
    uint8_t synced;           /* tooth index known (a gap has been seen) */
    uint8_t phase_known;      /* revolution known (cam seen at the right tooth) */
    uint8_t rev;              /* 0 or 1: revolution of the 720 deg cycle */
    uint32_t last_ctrl_t_us;  /* time of the last control point */
    uint8_t have_ctrl;        /* at least one control point seen since sync */
    uint8_t pending_ctrl;     /* a skipped control point is reported on the next edge */
    uint8_t odd_edge;         /* while synced: odd edges (rejected, or a tooth missing that no frame count
                                 told) in the present cluster, 0 when none; the third drops the sync
                                 (while not 0 every edge is classified in full; see dg_crank.c) */
    uint8_t odd_quiet;        /* while synced: clean teeth accepted since the last odd edge (two end the
                                 cluster) */
    uint8_t hint_on;          /* while searching, what the count before the sync was lost says: 1 where the
                                 gap should come (the expected gap missing, T7: the gap found within
                                 DG_CRANK_HINT_TEETH edges of hint_due restores the phase, rev = hint_rev);
                                 2 the count across a long loss (T8, cnt_*: the gap found restores the phase
                                 when one count fits it and the time); 0 none (dg_crank_check.c) */
    uint8_t hint_rev;         /* 1: the revolution after that gap; 2: the revolution of cnt_tooth */
    uint16_t hint_due;        /* 1: the search's edge that should be the gap (1 = the next edge); 2: the
                                 edges the record stays (two revolutions) */
    uint16_t hint_seen;       /* search edges since the hint was given, the edges told lost among them */
    uint16_t cnt_n;           /* T8: the edges told lost before the edge that lost the count (modulo 256) */
    uint16_t cnt_tooth;       /* the tooth before them */
    uint32_t cnt_p_us;        /* the time from that tooth to the edge */
    uint32_t cnt_lp_us;       /* the period reference then */
    uint8_t cam_seen;         /* while searching: a cam edge came, after the edge count cam_edges and the */
    uint32_t cam_edges;       /* losses told cam_lost (dg_crank.c, S7) */
    uint32_t cam_lost;
    uint32_t lost_total;      /* edges told lost since init (dg_crank_lost; saturating) */
    uint8_t gap_hold;         /* while synced: an edge that fits no position but the gap's is held
                                 (hold_t_us; 1 where the gap was due, 2 like the gap elsewhere) for the
                                 next edge to tell noise from the wheel (dg_crank_track.c, T9) */
    uint8_t hold_n;           /* edges held (at most DG_CRANK_HINT_TEETH), the last at hold_t_us */
    uint32_t hold_t_us;
    uint32_t doubt_p;         /* while synced: the period of the last tooth when it did not renew the
                                 reference (doubtful, dg_crank_track.c, T6), else 0 */
    uint32_t multi_at_us;     /* while synced: the last edge accepted across several pitches (the gap, */
    uint32_t multi_from_us;   /* skipped teeth): its time, the time of the edge before it and the */
    uint32_t multi_pitches;   /* pitches between and the edge count after it (the last accepted edge was */
    uint32_t multi_edges;     /* one pitch unless it is that edge) */
    uint32_t lost_taken;      /* while synced: the edges told lost that the edge accepted at lost_at_us */
    uint32_t lost_at_us;      /* accounted for (dg_crank_track.c, T6) */
    uint32_t lost_edges;      /* edges told lost since the last accepted one (dg_crank_lost, added up
                                 across rejected edges), before the next one */
    uint32_t search_left;     /* while not synced: edges the search may still take before it times out
                                 (DG_FAULT_SYNC_LOSS, see dg_crank.c); sync_limit when a search starts */
    uint32_t odd_at;          /* search_left at the last edge that did not fit the confirmed reference
                                 (noise or one tooth missing), UINT32_MAX when none since it was confirmed */
    uint32_t h_us;            /* time between the last two control points (the paper's h(k)) */
    uint32_t angle_deg10;     /* cycle angle of the last accepted tooth (valid if phase_known); settled */
    uint32_t teeth_since_cam; /* accepted teeth since the last cam edge; settled */
    uint32_t status;          /* DG_FAULT_* bits (dg_status.h), sticky until cleared */
    uint32_t rejected;        /* edges rejected as noise */
    uint32_t sync_losses;     /* times the sync was lost, or a search timed out (DG_FAULT_SYNC_LOSS) */
    /* derived from the calibration at init (the tooth handler does no division) */
    uint8_t ok;               /* the calibration is usable */
    uint8_t ctrl_bit;         /* the bit of pos_flags for the revolution angles use now */
    uint32_t fast_left;       /* normal teeth the short path may still take (see dg_crank_fast.c) */
    uint32_t run_base;        /* fast_left when the settled fields were last brought up to date */
    uint32_t win_lo;          /* the short path's period window: p is in it when p - win_lo < win_n */
    uint32_t win_n;           /* (unsigned); 0 = empty. See dg_crank_tooth_fast. */
    uint32_t win_in_lo;       /* its inner part, an eighth of its width off each edge (the decoder */
    uint32_t win_in_n;        /* moves the window at a control point or the gap outside it) */
    uint8_t ctrl_next;        /* the tooth after them is a control point (then timed without
                                 the full classification when its period is normal) */
    uint8_t gap_next;         /* the edge after them is the gap (likewise) */
    uint32_t pitch_deg10;     /* 3600 / teeth */
    uint32_t angle0_deg10;    /* first_tooth_deg10 mod 7200 */
    uint32_t last_tooth;      /* teeth - missing - 1: the tooth before the gap */
    uint32_t cam_limit;       /* teeth without a cam edge before DG_FAULT_CAM */
    uint32_t sync_limit;      /* 2 * (teeth - missing) + 4: edges a search may take without finding the gap */
    uint32_t stop_us;         /* (missing + 2) * max_period_us: longer is a stop in any class */
    uint32_t gap_max_us;      /* (missing + 1) * max_period_us: the longest plausible gap */
    uint8_t gap_ctrl;         /* a control point lies among the missing positions (either rev) */
    uint8_t pos_flags[DG_CRANK_MAX_TEETH]; /* per wheel position: bit 0 a control point in rev 0
                                              (and while the phase is unknown), bit 1 in rev 1 */
    uint8_t ctrl_dist[2][DG_CRANK_MAX_TEETH]; /* [rev][pos]: positions to the next control point
                                                 after pos in that revolution, at most 255 */
} dg_crank_t;

void dg_crank_init(dg_crank_t *c, const dg_crank_cal_t *cal);
/* A crank tooth edge at t_us. Returns DG_CRANK_EV_* bits. */
uint32_t dg_crank_tooth(dg_crank_t *c, uint32_t t_us);

/* True when the period p since the last edge makes this edge a plain tooth: 15/17 <= p / last_period <=
 * 17/15 and min_period_us <= p <= max_period_us. The short paths take only these (the full
 * classification takes them the same way, its reference renewed by p; dg_crank_track.c, T3, T6).
 * Scaling and overflow: p <= max_period_us <= 2^20 before 17 p is formed; 17 last_period < 2^26. */
static inline int dg_crank_period_plain(const dg_crank_t *c, uint32_t p)
{
    const uint32_t lp = c->last_period_us;
    return ((p >= c->cal.min_period_us) && (p <= c->cal.max_period_us) && ((17U * p) >= (15U * lp)) &&
            ((15U * p) <= (17U * lp))) ? 1 : 0;
}

/* The short path of dg_crank_tooth, inline for the tooth interrupt: a normal tooth (see
 * dg_crank_period_plain) while synced that is not a control point, or while searching for the
 * gap with a confirmed period reference, whose period lies in the window [win_lo, win_lo + win_n).
 * Returns DG_CRANK_EV_TOOTH, or 0, changing nothing, for any other edge (then call
 * dg_crank_tooth, which takes a normal tooth outside the window the same way). It takes the
 * edge's time and period and counts it down in fast_left, leaving the settled fields to
 * dg_crank_settle. fast_left, kept by the decoder, is 0 unless synced without lost edges, a
 * pending control point or an odd edge just before (then it counts the teeth before the gap, the
 * cam watchdog's limit, the edge counter's saturation or the next control point, whichever comes
 * first) or searching with a confirmed reference and no edge known lost (then the edge counter's
 * room or the search's time left but one, whichever is less: the edge that uses the last of it is
 * classified in full, it may time the search out; see dg_crank.c).
 * A period in the decoder's window (set_window, dg_crank_fast.c) is plain against last_period_us
 * and stays so once stored, without the products of dg_crank_period_plain: firmware/README.md,
 * Proofs, P2. */
static inline uint32_t dg_crank_tooth_fast(dg_crank_t *c, uint32_t t_us)
{
    const uint32_t p = t_us - c->last_t_us;
    if ((c->fast_left == 0U) || ((p - c->win_lo) >= c->win_n)) {
        return 0U;
    }
    c->prev_period_us = c->last_period_us;
    c->last_period_us = p;
    c->last_t_us = t_us;
    c->fast_left -= 1U;
    return DG_CRANK_EV_TOOTH;
}

/* dg_crank_tooth for an edge dg_crank_tooth_fast has just returned 0 for (the interrupt's path
 * past the inline short path: the short path is not tried again). */
uint32_t dg_crank_tooth_full(dg_crank_t *c, uint32_t t_us);

/* The next edge comes after n lost edges (e.g. frames lost, told by the frames' tooth count);
 * n <= DG_CRANK_MAX_LOST, a larger n is ignored; counts told before the next accepted edge add up. While synced the count goes on across them (when
 * the next edge's time fits n + 1 pitches); while searching, the next edge's period is taken as
 * n + 1 pitches, only a provisional reference (see dg_crank.c). */
void dg_crank_lost(dg_crank_t *c, uint32_t n);
/* A cam edge at t_us. */
void dg_crank_cam(dg_crank_t *c, uint32_t t_us);
/* Microseconds since the last accepted edge at time now_us (modulo 2^32). */
uint32_t dg_crank_age_us(const dg_crank_t *c, uint32_t now_us);
/* Bring the fields marked "settled" (tooth, edges, teeth_since_cam, angle_deg10) up to date: the
 * short path (dg_crank_tooth_fast) leaves them behind by the teeth it took; every other entry
 * point settles them first, so they are exact after any edge that is not a plain normal tooth
 * (a control point, the gap, a fault) and after this call. */
void dg_crank_settle(dg_crank_t *c);

#endif /* DG_CRANK_H */
