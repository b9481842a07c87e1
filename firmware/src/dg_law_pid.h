/* dieselgov firmware: the PI baseline law (the SIMC gains of dg_cal).
 * A governor law (dg_law.h). */
#ifndef DG_LAW_PID_H
#define DG_LAW_PID_H

#include <stdint.h>

#include "dg_law.h"

/* One step of the law: e = X_R(1) - x, the PI move with back-calculation at 0 and s->u_lmt; the
 * integrator in g->integ (bumpless: closed loop enters it at the fuel so far). Returns the fuel
 * command, Q DG_F_U. */
int32_t dg_law_pid_step(dg_gov_t *g, const dg_law_in_t *s);

#endif /* DG_LAW_PID_H */
