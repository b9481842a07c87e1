/* dieselgov firmware: the DOLMPC law (eqs 36-47, the prediction matrices rebuilt every step from h(k)
 * and B, C interpolated in speed: the paper's computation comparison). A governor law (dg_law.h). */
#ifndef DG_LAW_DOLMPC_H
#define DG_LAW_DOLMPC_H

#include <stdint.h>

#include "dg_law.h"

/* One step of the law: B, C at the speed s->x (the observer's scheduled model g->b_cur, g->c_cur moves
 * with them, bumpless), then u(k-1) plus the first move of the normal equations of eq (47). A model
 * or a system the law cannot solve sets DG_FAULT_ARITH and gives no move. Returns the fuel command,
 * Q DG_F_U. */
int32_t dg_law_dolmpc_step(dg_gov_t *g, const dg_law_in_t *s);

#endif /* DG_LAW_DOLMPC_H */
