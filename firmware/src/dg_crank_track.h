/* dieselgov firmware: what the synced decoder's two parts share: the positions (dg_crank_track.c)
 * and the checks of the count (dg_crank_check.c). Internal: included by those two files only. */
#ifndef DG_CRANK_TRACK_H
#define DG_CRANK_TRACK_H

#include <stdint.h>

#include "dg_crank.h"

/* What an edge p after the last accepted one is against the wheel (T1..T8), found without changing
 * anything (fit), then acted on (classify_synced). */
typedef enum {
    FIT_NOISE = 0,       /* T1, or inside the span of the positions (T7) */
    FIT_POSITION = 1,    /* T2, T3, T4: tooth, pitches, crossed, odd, told */
    FIT_GAP_MISSING = 2, /* T7: a tooth where the gap is due */
    FIT_WRONG_GAP = 3,   /* T7: the gap at a wrong count */
    FIT_LOST = 4,        /* T7: past every position, the count is lost */
    FIT_TOO_SLOW = 5,    /* the class's period above its limit, or a stop */
    FIT_NO_REF = 6,      /* no period reference */
    FIT_GAP_LOOSE = 7    /* T2: the gap where it is due, more than 3/8 of a pitch off its time */
} fit_kind_t;

typedef struct {
    fit_kind_t kind;
    uint32_t tooth;   /* FIT_POSITION: the position taken */
    uint32_t pitches; /* ... the pitches from the last accepted tooth to it */
    uint32_t crossed; /* ... the gap among them */
    uint32_t odd;     /* ... one tooth more missing than told (T5) */
    uint32_t told;    /* ... anything skipped (TOOTH_TIME) */
    uint32_t ref;     /* ... the period reference after it (T6) */
    uint32_t doubt;   /* ... a single tooth's period that did not renew the reference (T6), else 0 */
} fit_t;

/* |a - b| of two unsigned values. */
static inline uint32_t dg_absdiff(uint32_t a, uint32_t b)
{
    return (a >= b) ? (a - b) : (b - a);
}

/* Two periods plain against each other (as dg_crank_period_plain: 15/17 .. 17/15). Scaling and
 * overflow: both <= max_period_us <= 2^20 (a single pitch). */
static inline int dg_plain_pair(uint32_t p, uint32_t q)
{
    return (((17U * p) >= (15U * q)) && ((15U * p) <= (17U * q))) ? 1 : 0;
}

/* A fit of the position kind: the position `tooth`, `pitches` on, `crossed` the gap, `odd` one tooth
 * more missing than told, `told` anything skipped, `ref` the reference after it, `doubt` T6's. */
fit_t dg_crank_position(uint32_t tooth, uint32_t pitches, uint32_t crossed, uint32_t odd, uint32_t told,
                        uint32_t ref, uint32_t doubt);
/* The edge p after the last accepted one, against the state (T1..T8); changes nothing. */
fit_t dg_crank_fit(const dg_crank_t *c, uint32_t p);
/* The edge at t_us, p after the last accepted one, takes the position of the fit f. */
uint32_t dg_crank_take_position(dg_crank_t *c, uint32_t t_us, uint32_t p, const fit_t *f);
/* One more odd edge (T5): TOOTH_TIME; 1 when it is the third of its cluster. */
int dg_crank_count_odd(dg_crank_t *c);
/* Sync lost with a usable edge at t_us: SYNC_LOSS, the search goes on with the confirmed reference. */
uint32_t dg_crank_lose_sync(dg_crank_t *c, uint32_t t_us);

#endif /* DG_CRANK_TRACK_H */
