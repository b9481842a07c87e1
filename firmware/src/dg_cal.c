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

/* One firing's rise at u_max, trip_margin_x = ceil(a u_max / 2^(20 + F_U - F_X)) (Q F_X; codegen's
 * generate.trip_margin_x). Scaling and overflow: 0 <= a < 2^23 and 0 < u_max < 2^30 (its range): the
 * product is below 2^53; the quotient is below 2^31 when F_X >= F_U - 2 (the #error), else checked. */
#if (20 + DG_F_U) < DG_F_X
#error "dg_cal.c's trip margin needs 20 + DG_F_U >= DG_F_X"
#endif
static uint32_t derive_margin(void)
{
    const uint32_t s = 20U + DG_F_U - DG_F_X;
    const uint64_t p = (uint64_t)(uint32_t)dg_cal.trip_rpm_per_mg * (uint64_t)(uint32_t)dg_cal.u_max;
    const uint64_t m = (p + (((uint64_t)1U << s) - 1U)) >> s;
    if ((dg_cal.u_max <= 0) || (m > (uint64_t)INT32_MAX)) {
        return (uint32_t)DG_FAULT_ARITH;
    }
    dg_cal.trip_margin_x = (int32_t)m;
    return 0U;
}

/* The overspeed trip's tooth period and its growth per mg of fuel commanded (dg_ecu.c, the trip):
 * trip_period_us = ceil(60e6 2^F_X / (teeth x)) us for x = overspeed_x (Q F_X), as
 * floor(floor((60e6 2^F_X - 1) / teeth) / x) + 1; trip_us_per_mg = floor(trip_period_us a 2^F_X / x)
 * (Q20) for a = trip_rpm_per_mg (Q20): codegen's generate.trip_period_us and trip_us_per_mg, bit for
 * bit. Returns 0, or DG_FAULT_ARITH (both left as they were) for values it cannot hold.
 * Scaling and overflow: 60e6 < 2^26 and F_X <= 20 (dg_comm.c) keep the first numerator below 2^46;
 * teeth < 2^16 for the 16-bit divisor; a quotient fits 32 bits when (n >> 32) < x (checked). The
 * second numerator: trip_period_us < 2^20 and 0 <= a < 2^23 (checked) make it below 2^63. */
static uint32_t derive_trip(void)
{
    const uint64_t num = ((uint64_t)60000000U << DG_F_X) - 1U;
    const uint32_t teeth = dg_cal.crank.teeth;
    const int32_t a = dg_cal.trip_rpm_per_mg;
    uint64_t q;
    uint64_t n2;
    uint32_t period;
    if ((teeth == 0U) || (teeth > 0xFFFFU) || (dg_cal.overspeed_x <= 0) || (a < 0) || (a >= 0x800000)) {
        return (uint32_t)DG_FAULT_ARITH;
    }
    q = dg_udiv64_u16(num, teeth);
    if ((q >> 32) >= (uint64_t)(uint32_t)dg_cal.overspeed_x) {
        return (uint32_t)DG_FAULT_ARITH;
    }
    period = dg_udiv64_32(q, (uint32_t)dg_cal.overspeed_x) + 1U;
    if (period >= 0x100000UL) {
        return (uint32_t)DG_FAULT_ARITH;
    }
    n2 = ((uint64_t)period * (uint64_t)(uint32_t)a) << DG_F_X;
    if ((n2 >> 32) >= (uint64_t)(uint32_t)dg_cal.overspeed_x) {
        return (uint32_t)DG_FAULT_ARITH;
    }
    q = dg_udiv64_32(n2, (uint32_t)dg_cal.overspeed_x);
    if (q > (uint64_t)INT32_MAX) {
        return (uint32_t)DG_FAULT_ARITH;
    }
    dg_cal.trip_period_us = period;
    dg_cal.trip_us_per_mg = (int32_t)q;
    return derive_margin();
}

/* Scaling and overflow: |k[j]| <= (2^32 - 1) / DG_P (dg_cal_objs), so |k_cum| < 2^32 and
 * |w_cum| < DG_P 2^32, far inside int64. inv_k_h = round(2^(F_IKH + F_CD) / k_h): k_h >= its range's
 * minimum keeps the quotient below 2^30, so (n >> 32) < k_h holds for dg_udiv64_32. */
uint32_t dg_cal_derive(void)
{
    uint32_t i;
    uint32_t j;
    uint32_t fault = derive_trip();
    const uint64_t one = (uint64_t)1U << (DG_F_IKH + DG_F_CD);
    for (i = 0U; i < DG_N_TABLES; i++) {
        dg_table_t *t = &dg_tables[i];
        int64_t kc = 0;
        int64_t wc = 0;
        t->k_cum[0] = 0;
        t->w_cum[0] = 0;
        for (j = 0U; j < DG_P; j++) {
            kc += (int64_t)t->k[j];
            /* (j + 1) k_j: one 32 x 32 -> 64 product (dg_mul32), not a 64 x 64 one (a libgcc call on the
             * e200z4); j + 1 <= DG_P fits int32 */
            const int32_t w = (int32_t)j + 1;
            wc += dg_mul32(w, t->k[j]);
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
