/* dieselgov test law: the PI baseline under its own name and code (see dg_law_pid_twin.h).
 *
 * Scaling and overflow: none of its own; the PID's step does the arithmetic (dg_law_pid.c). */
#include "dg_law_pid_twin.h"

#include "dg_law_pid.h"

int32_t dg_law_pid_twin_step(dg_gov_t *g, const dg_law_in_t *s)
{
    return dg_law_pid_step(g, s);
}
