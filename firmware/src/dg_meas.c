/* dieselgov firmware: the measurement block XCP reads (see dg_meas.h). */
#include <stddef.h>

#include "dg_meas.h"

dg_meas_t dg_meas;

void dg_meas_update(const dg_ecu_t *e)
{
    dg_meas.x = e->last.x;
    dg_meas.ref_x = e->in.ref_x;
    dg_meas.target_x = e->in.target_x;
    dg_meas.z1 = e->last.z1;
    dg_meas.z2 = e->last.z2;
    dg_meas.u_cmd = e->last.u_cmd;
    dg_meas.u = e->last.u;
    dg_meas.u_lmt = e->last.u_lmt;
    dg_meas.h_us = e->in.h_us;
    dg_meas.boost_pa = e->in.boost_pa;
    dg_meas.status = e->status;
    dg_meas.steps = e->steps;
    dg_meas.mode = e->last.mode;
    dg_meas.table = e->last.table;
    dg_meas.governor = e->gov.select;
}
