/* dieselgov firmware: what the governor task (dg_gov.c), its observer (dg_observer.c) and its laws
 * (dg_law_*.c, the interface in dg_law.h) share: small helpers, inline in each unit that uses them.
 * Internal to the governor. */
#ifndef DG_GOV_INT_H
#define DG_GOV_INT_H

#include <stdint.h>

#include "dg_fixed.h"
#include "dg_gov.h"

#define DG_ONE_Q30 0x40000000LL  /* 1.0 in Q30 */
#define DG_ONE_Q20 0x100000LL    /* 1.0 in Q20 */

static inline int32_t abs32(int32_t v)
{
    return (v == INT32_MIN) ? INT32_MAX : ((v < 0) ? -v : v);
}

static inline int32_t sat_add(int32_t a, int32_t b)
{
    return dg_sat32((int64_t)a + (int64_t)b);
}

/* Model rate B x + C u of eq (36) for one table.
 * Scaling and overflow: B (Q F_B) * x (Q F_X) and C (Q F_C) * u (Q F_U) in int64 (each < 2^62),
 * requantised to Q F_D (together when their formats agree), summed in int64; the caller narrows. */
static inline int64_t model_rate_bc(int32_t b, int32_t c, int32_t x, int32_t u)
{
#if (DG_F_B + DG_F_X) == (DG_F_C + DG_F_U)
    /* the two products share a format: one requantisation of their sum (< 2^63) */
    return dg_requant(dg_mul32(b, x) + dg_mul32(c, u), DG_F_B + DG_F_X, DG_F_D);
#else
    int64_t bx = dg_requant(dg_mul32(b, x), DG_F_B + DG_F_X, DG_F_D);
    int64_t cu = dg_requant(dg_mul32(c, u), DG_F_C + DG_F_U, DG_F_D);
    return bx + cu;
#endif
}

/* The reference over the horizon, X_R(i) = ref + sign * min(i step, mag), i = 1..P: the present
 * ramp toward the target, step = |ramp| h per control step.
 * Scaling and overflow: ref and target are in 0 .. 2 x overspeed (checked), so mag < 2^31 and
 * every X_R(i) lies between them; ramp (Q F_X per s, >= 0: checked) * h (Q F_T) -> Q F_X in
 * int64, then capped at INT32_MAX (>= mag: every use of a longer step takes mag instead). */
typedef struct {
    uint32_t step;  /* ramp per control step, Q DG_F_X, <= INT32_MAX */
    uint32_t mag;   /* |target - ref|, Q DG_F_X */
    uint8_t down;   /* the target is below ref */
} dg_ramp_t;

static inline void ramp_of(const dg_gov_in_t *in, int32_t h_q, dg_ramp_t *r)
{
    const int32_t gap = in->target_x - in->ref_x; /* both in 0 .. ref_max (checked): fits int32 */
    r->down = (uint8_t)((gap < 0) ? 1U : 0U);
    r->mag = (gap < 0) ? (0U - (uint32_t)gap) : (uint32_t)gap;
    r->step = 0U; /* at the target every X_R(i) is the target, whatever the step */
    if (gap != 0) {
        r->step = dg_gov_ramp_step(in->ramp_x, h_q);
    }
}

/* X_R(1), the next step's reference (the PIDs': the error is taken against it).
 * Scaling and overflow: ref in 0 .. 2 x overspeed (checked), the move at most |target - ref|: the sum
 * lies between ref and target, saturated to int32 all the same. */
static inline int32_t next_reference(const dg_gov_in_t *in, int32_t h_q)
{
    dg_ramp_t r;
    int64_t move;
    ramp_of(in, h_q, &r);
    move = (int64_t)((r.step < r.mag) ? r.step : r.mag);
    return dg_sat32((int64_t)in->ref_x + ((r.down != 0U) ? -move : move));
}

/* B and C of eq (36) interpolated linearly in speed between the tables (held outside), Q F_B / F_C:
 * the model DOLMPC schedules, and the one closed loop starts with (dg_gov.c). */
static inline void interpolated_bc(int32_t x, int32_t *b, int32_t *c)
{
    uint32_t i = 0U;
    const dg_table_t *lo;
    const dg_table_t *hi;
    int64_t span;
    int64_t off;
    int64_t frac;
    if (x <= dg_tables[0].speed_x) {
        *b = dg_tables[0].b;
        *c = dg_tables[0].c;
        return;
    }
    while (((i + 1U) < DG_N_TABLES) && (x >= dg_tables[i + 1U].speed_x)) {
        i++;
    }
    if ((i + 1U) >= DG_N_TABLES) {
        *b = dg_tables[DG_N_TABLES - 1U].b;
        *c = dg_tables[DG_N_TABLES - 1U].c;
        return;
    }
    lo = &dg_tables[i];
    hi = &dg_tables[i + 1U];
    span = (int64_t)hi->speed_x - (int64_t)lo->speed_x;
    /* Q30, 0..1: lo->speed_x <= x < hi->speed_x (the search above), so 0 <= x - lo < span < 2^31
     * (speed_x are positive, ascending Q F_X speeds) and the quotient is below 2^30: it fits 32 bits,
     * one dg_udiv64_32 (exact, as the division it replaces for non-negative values) */
    off = (int64_t)x - (int64_t)lo->speed_x;
    frac = (span > 0) ? (int64_t)dg_udiv64_32((uint64_t)off << 30U, (uint32_t)span) : 0;
    *b = dg_sat32((int64_t)lo->b + dg_shr_round(frac * ((int64_t)hi->b - (int64_t)lo->b), 30U));
    *c = dg_sat32((int64_t)lo->c + dg_shr_round(frac * ((int64_t)hi->c - (int64_t)lo->c), 30U));
}

#endif /* DG_GOV_INT_H */
