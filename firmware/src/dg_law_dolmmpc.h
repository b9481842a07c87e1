/* dieselgov firmware: the DOLMMPC law (Fig. 6, eq 47 folded into one gain row per reference speed,
 * the tables switched at the midpoints). A governor law (dg_law.h). */
#ifndef DG_LAW_DOLMMPC_H
#define DG_LAW_DOLMMPC_H

#include <stdint.h>

#include "dg_law.h"

/* One step of the law: the table of the speed s->x (a bumpless switch keeps the observer's model rate
 * across tables: g->z2, g->z2_prev, g->active), then u(k-1) plus its first move. Returns the fuel
 * command, Q DG_F_U. */
int32_t dg_law_dolmmpc_step(dg_gov_t *g, const dg_law_in_t *s);

#endif /* DG_LAW_DOLMMPC_H */
