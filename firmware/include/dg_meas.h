/* dieselgov firmware: what an engineer watches over XCP (the A2L's MEASUREMENTs).
 *
 * dg_meas is filled at every control step from the ECU's state (dg_meas_update); XCP reads it with
 * UPLOAD or samples it by DAQ at the control-step event. Its layout is codegen/calpage.py's
 * MEAS_FIELDS (checked at compile time in dg_meas.c); a change here is a change there.
 */
#ifndef DG_MEAS_H
#define DG_MEAS_H

#include <stdint.h>
#include "dg_ecu.h"

typedef struct {
    int32_t x;            /* measured speed, Q DG_F_X */
    int32_t ref_x;        /* ramped reference, Q DG_F_X */
    int32_t target_x;     /* telegraph target, Q DG_F_X */
    int32_t z1;           /* observed speed, Q DG_F_X */
    int32_t z2;           /* observed disturbance, Q DG_F_D */
    int32_t u_cmd;        /* the law's fuel before the limiter, Q DG_F_U */
    int32_t u;            /* fuel applied, Q DG_F_U */
    int32_t u_lmt;        /* the limit in force, Q DG_F_U */
    uint32_t h_us;        /* step time h(k), us */
    uint32_t boost_pa;    /* boost, Pa */
    uint32_t status;      /* DG_FAULT_* */
    uint32_t steps;       /* governor steps run */
    uint8_t mode;         /* DG_MODE_* */
    uint8_t table;        /* active DOLMMPC table */
    uint8_t governor;     /* DG_GOV_* */
    uint8_t cal_changes;  /* calibration switches at a step boundary (mod 256) */
} dg_meas_t;

extern dg_meas_t dg_meas;

/* Copy the last step's values of e into dg_meas (a few stores: bounded). */
void dg_meas_update(const dg_ecu_t *e);

#endif /* DG_MEAS_H */
