/* dieselgov firmware: the governor's linear disturbance observer (eq 42) with fhan (eq 24, dg_fhan.h),
 * run by the task (dg_gov.c) before the law for the laws whose dg_laws[] entry asks for it. Internal to
 * the governor. */
#ifndef DG_OBSERVER_H
#define DG_OBSERVER_H

#include <stdint.h>

#include "dg_gov.h"

/* Advance the observer from k-1 to k (dg_observer.c): the model B, C is the active table's
 * (model DG_LAW_OBSERVER_TABLE) or the scheduled g->b_cur, g->c_cur (DG_LAW_OBSERVER_SCHEDULED); u the
 * fuel that drove the model over the step (Q DG_F_U), h_q the step (Q DG_F_T), inv_h its reciprocal
 * (1/s in Q (DG_F_X + 2)). A fault of fhan sets DG_FAULT_ARITH in g->status. */
void dg_observer_predict(dg_gov_t *g, uint8_t model, int32_t u, int32_t h_q, int32_t inv_h);

#endif /* DG_OBSERVER_H */
