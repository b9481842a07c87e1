/* dieselgov test law: the PI baseline's arithmetic under its own name and code (tests/test_new_law.py
 * adds it to a copy of the tree through the three places of controllers/README.md, "Adding a law").
 * A governor law (dg_law.h). */
#ifndef DG_LAW_PID_TWIN_H
#define DG_LAW_PID_TWIN_H

#include <stdint.h>

#include "dg_law.h"

/* One step of the law: the PID's (dg_law_pid_step), so its runs are the PID's bit for bit. Returns the
 * fuel command, Q DG_F_U. */
int32_t dg_law_pid_twin_step(dg_gov_t *g, const dg_law_in_t *s);

#endif /* DG_LAW_PID_TWIN_H */
