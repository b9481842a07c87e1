/* dieselgov tests: the helpers of dg_test_only.h, over the firmware's fixed-point primitives
 * (dg_fixed.h) and its observer's fhan (firmware/src/dg_fhan.h, static there: compiled into this
 * test module as its own copy). */
#include <stdint.h>

#include "dg_fixed.h"
#include "dg_fhan.h"
#include "dg_test_only.h"

/* a (Qfa) * b (Qfb) -> Qfo, saturated to int32.
 * Scaling and overflow: 64-bit product in Q(fa+fb), one rounding shift, one saturating narrow. */
int32_t dg_mul_q(int32_t a, uint32_t fa, int32_t b, uint32_t fb, uint32_t fo)
{
    return dg_sat32(dg_requant((int64_t)a * (int64_t)b, fa + fb, fo));
}

/* n / d truncated toward zero (as C's /) and saturated to int32, for d != 0 and |n| < 2^63.
 * Scaling and overflow: magnitudes in uint64/uint32; a quotient of 2^32 or more saturates before
 * dg_udiv64_32 is asked for it. */
int32_t dg_sdiv_sat(int64_t n, int32_t d)
{
    const uint64_t mag = (n < 0) ? ((uint64_t)0U - (uint64_t)n) : (uint64_t)n;
    const uint32_t dm = (d < 0) ? ((uint32_t)0U - (uint32_t)d) : (uint32_t)d;
    uint32_t neg = 0U;
    uint32_t q;
    if ((n < 0) != (d < 0)) {
        neg = 1U;
    }
    if ((uint32_t)(mag >> 32) >= dm) {
        return (neg != 0U) ? INT32_MIN : INT32_MAX;
    }
    q = dg_udiv64_32(mag, dm);
    if (neg != 0U) {
        return (q >= 0x80000000UL) ? INT32_MIN : -(int32_t)q;
    }
    return (q > (uint32_t)INT32_MAX) ? INT32_MAX : (int32_t)q;
}

/* a (Qfa) / b (Qfb) -> Qfo, saturated; b == 0 gives 0 and sets *fault (never divides by zero).
 * Scaling and overflow: the dividend is widened to Q(fo+fb) in 64 bits (saturating, |num| <=
 * 2^62) before the division; the quotient is truncated toward zero and saturated to int32. */
int32_t dg_div_q(int32_t a, uint32_t fa, int32_t b, uint32_t fb, uint32_t fo, uint32_t *fault)
{
    if (b == 0) {
        *fault = 1U;
        return 0;
    }
    return dg_sdiv_sat(dg_requant((int64_t)a, fa, fo + fb), b);
}

/* 1/h0 in Q F_IH = 2^(F_IH + F_T) / h0, saturated for h0 too short for the format, then the
 * observer's fhan with r0 requantised to the result's format as the calibration holds it. */
int32_t dg_fhan_q(int32_t x1, int32_t x2, int32_t r0, int32_t h0, uint32_t *fault)
{
    const uint64_t num = (uint64_t)1U << (DG_F_IH + DG_F_T);
    int32_t inv = INT32_MAX;
    if (h0 <= 0) {
        *fault = 1U;
        return 0;
    }
    if ((uint32_t)(num >> 32) < (uint32_t)h0) {
        const uint32_t q = dg_udiv64_32(num, (uint32_t)h0);
        inv = (q > (uint32_t)INT32_MAX) ? INT32_MAX : (int32_t)q;
    }
    return fhan_inv(x1, x2, r0, dg_sat32(dg_requant((int64_t)r0, DG_F_R0, DG_F_V)), h0, inv, fault);
}
