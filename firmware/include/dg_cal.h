/* dieselgov firmware: the calibration's two pages.
 *
 * The governor reads its calibration from the working page in RAM (dg_tables, dg_cal, dg_pid_sched:
 * build/generated/dg_tables.h). dg_cal_reset copies the reference page (the released calibration,
 * const in flash: dg_tables_ref, dg_cal_ref, dg_pid_sched_ref) into it at power-up, so a power cycle
 * restores the release whatever was calibrated live. The XCP slave (dg_xcp.h) changes the working
 * page only at a step boundary, value by value within the ranges of dg_cal_objs; dg_cal_derive then
 * recomputes the values derived from others (read-only over XCP).
 */
#ifndef DG_CAL_H
#define DG_CAL_H

#include <stdint.h>
#include "dg_tables.h"

/* The working page := the reference page. */
void dg_cal_reset(void);
/* Recompute the derived values of the working page from the ones an engineer may write: each
 * table's exact sums of its gain row (k_cum, w_cum), r0 in the format of fhan's result (r0_v), 1/k_h
 * (inv_k_h) and the overspeed trip's tooth period and its growth per mg of fuel (trip_period_us,
 * trip_us_per_mg, from overspeed_x). On the reference page it reproduces codegen's values bit for bit
 * (a test holds this). Returns 0, or DG_FAULT_ARITH when k_h or overspeed_x is outside what its
 * derivation holds (then that value's derived ones are left unchanged). */
uint32_t dg_cal_derive(void);
/* The working-page object sym (DG_CAL_SYM_*) and its size in bytes; NULL and 0 for none. */
uint8_t *dg_cal_sym(uint32_t sym, uint32_t *size);
/* The reference-page twin of sym. */
const uint8_t *dg_cal_sym_ref(uint32_t sym, uint32_t *size);

#endif /* DG_CAL_H */
