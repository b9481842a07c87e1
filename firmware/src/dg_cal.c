/* dieselgov firmware: the calibration's working and reference pages (see dg_cal.h). */
#include <string.h>

#include "dg_cal.h"
#include "dg_fixed.h"
#include "dg_status.h"

void dg_cal_reset(void)
{
    (void)memcpy(dg_tables, dg_tables_ref, sizeof(dg_tables));
    (void)memcpy(&dg_cal, &dg_cal_ref, sizeof(dg_cal));
#ifdef DG_PID_SCHED_N
    (void)memcpy(dg_pid_sched, dg_pid_sched_ref, sizeof(dg_pid_sched));
#endif
}

/* Scaling and overflow: |k[j]| <= (2^32 - 1) / DG_P (dg_cal_objs), so |k_cum| < 2^32 and
 * |w_cum| < DG_P 2^32, far inside int64. inv_k_h = round(2^(F_IKH + F_CD) / k_h): k_h >= its range's
 * minimum keeps the quotient below 2^30, so (n >> 32) < k_h holds for dg_udiv64_32. */
uint32_t dg_cal_derive(void)
{
    uint32_t i;
    uint32_t j;
    uint32_t fault = 0U;
    const uint64_t one = (uint64_t)1U << (DG_F_IKH + DG_F_CD);
    for (i = 0U; i < DG_N_TABLES; i++) {
        dg_table_t *t = &dg_tables[i];
        int64_t kc = 0;
        int64_t wc = 0;
        t->k_cum[0] = 0;
        t->w_cum[0] = 0;
        for (j = 0U; j < DG_P; j++) {
            kc += (int64_t)t->k[j];
            const int64_t w = (int64_t)j + 1;
            wc += w * (int64_t)t->k[j];
            t->k_cum[j + 1U] = kc;
            t->w_cum[j + 1U] = wc;
        }
    }
    dg_cal.r0_v = dg_sat32(dg_requant((int64_t)dg_cal.r0, DG_F_R0, DG_F_V));
    if ((dg_cal.k_h > 0) && (((one + ((uint64_t)(uint32_t)dg_cal.k_h >> 1)) >> 32) < (uint64_t)(uint32_t)dg_cal.k_h)) {
        dg_cal.inv_k_h = (int32_t)dg_udiv64_32(one + ((uint64_t)(uint32_t)dg_cal.k_h >> 1), (uint32_t)dg_cal.k_h);
    } else {
        fault = (uint32_t)DG_FAULT_ARITH;
    }
    return fault;
}

uint8_t *dg_cal_sym(uint32_t sym, uint32_t *size)
{
    uint8_t *p = NULL;
    uint32_t n = 0U;
    if (sym == DG_CAL_SYM_TABLES) {
        p = (uint8_t *)dg_tables;
        n = (uint32_t)sizeof(dg_tables);
    } else if (sym == DG_CAL_SYM_CAL) {
        p = (uint8_t *)&dg_cal;
        n = (uint32_t)sizeof(dg_cal);
#ifdef DG_PID_SCHED_N
    } else if (sym == DG_CAL_SYM_PID_SCHED) {
        p = (uint8_t *)dg_pid_sched;
        n = (uint32_t)sizeof(dg_pid_sched);
#endif
    } else {
        /* no such object */
    }
    if (size != NULL) {
        *size = n;
    }
    return p;
}

const uint8_t *dg_cal_sym_ref(uint32_t sym, uint32_t *size)
{
    const uint8_t *p = NULL;
    uint32_t n = 0U;
    if (sym == DG_CAL_SYM_TABLES) {
        p = (const uint8_t *)dg_tables_ref;
        n = (uint32_t)sizeof(dg_tables_ref);
    } else if (sym == DG_CAL_SYM_CAL) {
        p = (const uint8_t *)&dg_cal_ref;
        n = (uint32_t)sizeof(dg_cal_ref);
#ifdef DG_PID_SCHED_N
    } else if (sym == DG_CAL_SYM_PID_SCHED) {
        p = (const uint8_t *)dg_pid_sched_ref;
        n = (uint32_t)sizeof(dg_pid_sched_ref);
#endif
    } else {
        /* no such object */
    }
    if (size != NULL) {
        *size = n;
    }
    return p;
}
