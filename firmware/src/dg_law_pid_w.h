/* dieselgov firmware: the PID with a gain window (PID-W): PID-GS's interpolated PI gains (its own
 * schedule, dg_pidw_sched[]) acting on the shaped speed error e_w (w the window's half-width, g >= 1 the
 * gain ratio outside it): e_w = e for |e| <= w, sign(e) (w + g (|e| - w)) outside.
 * A governor law (dg_law.h). */
#ifndef DG_LAW_PID_W_H
#define DG_LAW_PID_W_H

#include <stdint.h>

#include "dg_law.h"

/* One step of the law: e = X_R(1) - x, shaped to e_w, the PI move on e_w with back-calculation at 0
 * and s->u_lmt; the integrator in g->integ (bumpless: closed loop enters it at the fuel so far).
 * Returns the fuel command, Q DG_F_U. */
int32_t dg_law_pid_w_step(dg_gov_t *g, const dg_law_in_t *s);

#endif /* DG_LAW_PID_W_H */
