/* dieselgov firmware: the interface of a governor law (the task around it is dg_gov.c).
 *
 * A law is one step function, int32_t dg_law_<name>_step(dg_gov_t *g, const dg_law_in_t *s), in its own
 * unit (firmware/src/dg_law_<name>.c, declared in dg_law_<name>.h), and one entry of the controller
 * registry (controllers/registry.py: its code and the model its observer runs on). From the registry,
 * codegen renders the DG_GOV_<NAME> codes (dg_laws.h) and the dispatch table dg_laws[] (dg_laws.c): the
 * task calls dg_laws[g->select].step once per closed-loop step, after the observer when the entry asks
 * for it. The task owns the step time, the speed, the limiter, the smoke limit, overspeed protection and
 * the state the laws share (dg_gov_t); a law computes its fuel command only, and keeps its own state
 * in the fields of dg_gov_t it names.
 *
 * Internal to the governor; the generated dg_laws.c includes it (firmware/src is on every build's include
 * path).
 */
#ifndef DG_LAW_H
#define DG_LAW_H

#include <stdint.h>

#include "dg_gov.h"

/* The model the disturbance observer (dg_observer.c) runs on for a law, or none: the registry's
 * ``observer`` field, rendered into each dg_laws[] entry. */
#define DG_LAW_OBSERVER_NONE 0U       /* no observer: the law ignores z2 (the PIDs) */
#define DG_LAW_OBSERVER_TABLE 1U      /* B, C of the active DOLMMPC table, dg_tables[g->active] */
#define DG_LAW_OBSERVER_SCHEDULED 2U  /* B, C interpolated in speed, g->b_cur, g->c_cur (kept by the law) */

/* What the task hands a law at each closed-loop step (every value already computed for all laws). */
typedef struct {
    const dg_gov_in_t *in; /* the inputs, references clamped into 0 .. 2 x overspeed (the task checks them) */
    int32_t x;             /* measured speed x(k), Q DG_F_X */
    int32_t h_q;           /* the step h(k), Q DG_F_T, > 0 */
    int32_t u_lmt;         /* the fuel limit in force (smoke limit and u_max), Q DG_F_U */
    int32_t u_model;       /* the fuel that drove the model over the step (u(k-2) with the input delay), Q DG_F_U */
    int32_t dx;            /* x(k) - x(k-1), Q DG_F_X */
    int32_t dd;            /* eta (z2(k) - z2(k-1)), the disturbance increment, Q DG_F_D */
    int32_t du_prev;       /* u(k-1) - u(k-2), Q DG_F_U */
} dg_law_in_t;

/* A law's step: the fuel command before the limiter, Q DG_F_U. Never fails: an arithmetic fault is a
 * DG_FAULT_ARITH bit in g->status and a defined command. */
typedef int32_t (*dg_law_step_t)(dg_gov_t *g, const dg_law_in_t *s);

typedef struct {
    dg_law_step_t step; /* dg_law_<name>_step */
    uint8_t observer;   /* DG_LAW_OBSERVER_* */
} dg_law_t;

/* The laws by code, DG_GOV_N_LAWS of them (generated: dg_laws.c, from controllers/registry.py). */
extern const dg_law_t dg_laws[DG_GOV_N_LAWS];

#endif /* DG_LAW_H */
