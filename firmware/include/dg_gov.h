/* dieselgov firmware: the speed governor task, run once per firing (fixed phase).
 *
 * The linear disturbance observer (eq 42) with fhan (eq 24), the DOLMMPC law (Fig. 6, eq 47
 * folded into one gain row per reference speed, tables switched at the midpoints), the PID
 * alternative, the start mode, the limiter 0 <= u <= u_lmt with the smoke limit, and
 * overspeed protection. Formats: speeds Q DG_F_X (r/min), fuel Q DG_F_U (mg), disturbance
 * Q DG_F_D (r/min/s), see the generated dg_formats.h.
 */
#ifndef DG_GOV_H
#define DG_GOV_H

#include <stdint.h>
#include "dg_fixed.h"
#include "dg_tables.h"

/* The laws' codes DG_GOV_<NAME> (the registry's, controllers/registry.py), DG_GOV_N_LAWS and
 * DG_GOV_DEFAULT (the ECU's default law): generated, with the dispatch table (codegen/laws.py). */
#include "dg_laws.h"

#define DG_MODE_CRANKING 0U   /* open-loop cranking fuel until closed_loop_x */
#define DG_MODE_CLOSED 1U     /* closed loop */
#define DG_MODE_OVERSPEED 2U  /* fuel cut by overspeed protection */
#define DG_MODE_STOPPED 3U    /* stalled or no valid input: no fuel */

/* Where the governor stands between the start mode and the closed loop. */
typedef enum {
    DG_GOV_OPEN_LOOP = 0,     /* the start mode: cranking fuel until the speed reaches closed_loop_x */
    DG_GOV_CLOSED_LOOP = 1,   /* closed loop: the observer and the selected law run */
    DG_GOV_ENTER_CLOSED = 2   /* a warm start: closed loop is entered at the first step, whatever the speed */
} dg_gov_loop_t;

typedef struct {
    uint32_t h_us;       /* measured time of the last 120 deg, h(k) */
    int32_t ref_x;       /* present (ramped) reference speed, Q DG_F_X */
    int32_t target_x;    /* telegraph target speed, Q DG_F_X */
    int32_t ramp_x;      /* ramp rate, r/min per s in Q DG_F_X */
    uint32_t boost_pa;   /* intake manifold pressure, Pa (absolute) */
} dg_gov_in_t;

typedef struct {
    int32_t x;           /* measured speed x(k), Q DG_F_X */
    int32_t u_cmd;       /* the law's fuel before the limiter, Q DG_F_U */
    int32_t u;           /* fuel applied, Q DG_F_U */
    int32_t u_lmt;       /* the limit in force, Q DG_F_U */
    int32_t z1;          /* observed speed, Q DG_F_X */
    int32_t z2;          /* observed disturbance, Q DG_F_D */
    uint8_t mode;        /* DG_MODE_* */
    uint8_t table;       /* active DOLMMPC table */
} dg_gov_out_t;

/* DOLMMPC's wave oscillator (mpc_options.disturbance_oscillator; dg_law_dolmmpc.c): the harmonic
 * estimator's states and its zero-crossing period tracker. In every build (zero and unused without the
 * option: its formats, DG_F_OSC and DG_F_P, are a design's with the switch on). */
typedef struct {
    int32_t xi[3];            /* mean, c, s of the one-step disturbance, r/min/s, Q DG_F_OSC */
    int32_t mag;              /* the running mean of |c|, Q DG_F_OSC (the crossings' hysteresis: mag / 4) */
    uint32_t since_up_us;     /* time since the last upward crossing, us (saturated) */
    uint32_t last_interval_us; /* the last accepted crossing interval, us (0: none) */
    uint32_t period_q;        /* the wave's period, the intervals' running mean, Q DG_F_P us */
    uint8_t phase;            /* 0 at closed-loop entry, 1 after its first step, 2 estimating */
    uint8_t bin;              /* the period's bin, below DG_OSC_BINS */
    uint8_t valid;            /* a wave is tracked: its prediction enters the move */
    uint8_t armed;            /* c went below -mag / 4 since the last upward crossing */
    uint8_t have_up;          /* an upward crossing since the last hold */
} dg_osc_t;

typedef struct {
    uint8_t select;      /* the law: a DG_GOV_<NAME> code (dg_laws.h), below DG_GOV_N_LAWS */
    dg_gov_loop_t loop;  /* start mode, closed loop, or closed loop at the next step */
    uint8_t first;       /* first closed-loop step: the observer is not advanced */
    uint8_t active;      /* DOLMMPC table in force */
    uint8_t cut;         /* overspeed fuel cut latched */
    int32_t x_prev;      /* Q DG_F_X */
    int32_t u_prev;      /* applied fuel u(k-1), Q DG_F_U */
    int32_t u_prev2;     /* applied fuel u(k-2), Q DG_F_U */
    int32_t z1;          /* observer: speed, Q DG_F_X */
    int32_t z2;          /* observer: disturbance, Q DG_F_D */
    int32_t z2_prev;
    int32_t e1;          /* observer error z1 - x, Q DG_F_X */
    int32_t e1_prev;
    int32_t h_prev;      /* step of the last observer update, Q DG_F_T (0: none yet) */
    int32_t integ;       /* PID integrator, Q DG_F_U */
    int32_t b_cur;       /* DOLMPC: B, C the observer's scheduled model uses now, Q DG_F_B / DG_F_C */
    int32_t c_cur;
    int32_t held_e;      /* DOLMMPC's scheduled weights: the held speed error, Q DG_F_X (0 without them) */
    dg_osc_t osc;        /* DOLMMPC's wave oscillator (zero without it) */
    uint32_t status;     /* DG_FAULT_* bits */
} dg_gov_t;

/* Reset; u_init_q is the fuel applied so far; closed != 0 starts in closed loop (a warm start:
 * DG_GOV_ENTER_CLOSED), else in the start mode (DG_GOV_OPEN_LOOP). */
void dg_gov_init(dg_gov_t *g, uint8_t select, int32_t u_init_q, uint8_t closed);
/* One control step. Never fails: bad inputs give no fuel and a status bit. */
void dg_gov_step(dg_gov_t *g, const dg_gov_in_t *in, dg_gov_out_t *out);
/* A step time h_us in Q DG_F_T seconds (exact floor, saturated): inline, for the governor and the
 * ECU's reference ramp.
 * Scaling and overflow: 32-bit products below 2^18 us, a 16-bit-divisor long division above; no
 * 64-bit division routine (firmware/README.md, Proofs, P3). */
#if (DG_F_T < 6) || (DG_F_T > 31)
#error "dg_gov_time_q needs 6 <= DG_F_T <= 31"
#endif
#define DG_T_A (((uint32_t)1U << (DG_F_T - 6U)) / 15625U)
#define DG_T_R (((uint32_t)1U << (DG_F_T - 6U)) % 15625U)
static inline int32_t dg_gov_time_q(uint32_t h_us)
{
    uint64_t q;
    if (h_us < 0x40000UL) {
        const uint32_t q32 = (DG_T_A * h_us) + ((DG_T_R * h_us) / 15625U); /* < 2^31 */
        return (int32_t)q32;
    }
    q = dg_udiv64_u16(((uint64_t)h_us << DG_F_T) >> 6, 15625U);
    return (q > (uint64_t)INT32_MAX) ? INT32_MAX : (int32_t)q;
}

/* The ramp step of one control step, ramp_x (Q DG_F_X per s, a negative one taken as 0) times h_q
 * (Q DG_F_T), in Q DG_F_X rounded, capped at INT32_MAX (above any reference gap: a longer step
 * only reaches the target). Scaling and overflow: the int32 product is below 2^62. */
static inline uint32_t dg_gov_ramp_step(int32_t ramp_x, int32_t h_q)
{
    const int64_t step = dg_requant(dg_mul32((ramp_x < 0) ? 0 : ramp_x, h_q), DG_F_X + DG_F_T, DG_F_X);
    return (step > (int64_t)INT32_MAX) ? (uint32_t)INT32_MAX : (uint32_t)step;
}

#endif /* DG_GOV_H */
