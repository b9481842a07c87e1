/* dieselgov firmware: fixed-point helpers.
 *
 * Values are int32_t with an explicit number of fractional bits ("Qf": value = raw / 2^f),
 * chosen per signal by codegen from a proven range (see build/generated/dg_formats.h).
 * Products are formed in int64_t; every narrowing saturates, nothing wraps.
 *
 * Right shifts of negative values are implementation-defined in C99, so they are never used:
 * dg_shr_round() shifts magnitudes and restores the sign (tests pin its behaviour).
 */
#ifndef DG_FIXED_H
#define DG_FIXED_H

#include <stdint.h>

/* Saturate a 64-bit value to int32. */
static inline int32_t dg_sat32(int64_t v)
{
    if (v > (int64_t)INT32_MAX) {
        return INT32_MAX;
    }
    if (v < (int64_t)INT32_MIN) {
        return INT32_MIN;
    }
    return (int32_t)v;
}

/* Saturate to [lo, hi]. */
static inline int32_t dg_clamp32(int32_t v, int32_t lo, int32_t hi)
{
    return (v < lo) ? lo : ((v > hi) ? hi : v);
}

/* v / 2^s rounded to nearest (ties away from zero), s < 63, |v| < 2^62.
 * Scaling and overflow: no overflow for |v| < 2^62; exact for s = 0. */
static inline int64_t dg_shr_round(int64_t v, uint32_t s)
{
    uint64_t mag;
    if (s == 0U) {
        return v;
    }
    if (s > 62U) {
        return 0; /* |v| < 2^62: rounds to zero */
    }
    mag = (v < 0) ? (uint64_t)(-v) : (uint64_t)v;
    mag = (mag + ((uint64_t)1U << (s - 1U))) >> s;
    return (v < 0) ? -(int64_t)mag : (int64_t)mag;
}

/* v * 2^s, s < 63, saturated to the int64 range that later narrows safely (|result| <= 2^62). */
static inline int64_t dg_shl_sat(int64_t v, uint32_t s)
{
    const int64_t lim = (int64_t)1 << 62;
    if (s == 0U) {
        return v;
    }
    if (s > 62U) {
        return (v > 0) ? lim : ((v < 0) ? -lim : 0);
    }
    if (v > (lim >> s)) {
        return lim;
    }
    if (v < -(lim >> s)) {
        return -lim;
    }
    return v * ((int64_t)1 << s);
}

/* Change the format of a wide value from Qfrom to Qto.
 * Scaling and overflow: exact when widening, rounded when narrowing; saturated to +/-2^62. */
static inline int64_t dg_requant(int64_t v, uint32_t from, uint32_t to)
{
    return (from >= to) ? dg_shr_round(v, from - to) : dg_shl_sat(v, to - from);
}

/* a (Qfa) * b (Qfb) -> Qfo, saturated to int32.
 * Scaling and overflow: 64-bit product in Q(fa+fb), one rounding shift, one saturating narrow. */
static inline int32_t dg_mul_q(int32_t a, uint32_t fa, int32_t b, uint32_t fb, uint32_t fo)
{
    return dg_sat32(dg_requant((int64_t)a * (int64_t)b, fa + fb, fo));
}

/* a (Qfa) / b (Qfb) -> Qfo, saturated; b == 0 gives 0 and sets *fault (never divides by zero).
 * Scaling and overflow: the dividend is widened to Q(fo+fb) in 64 bits (saturating) before the
 * division; the quotient is narrowed with saturation. */
static inline int32_t dg_div_q(int32_t a, uint32_t fa, int32_t b, uint32_t fb, uint32_t fo, uint32_t *fault)
{
    int64_t num;
    if (b == 0) {
        *fault = 1U;
        return 0;
    }
    num = dg_requant((int64_t)a, fa, fo + fb);
    return dg_sat32(num / (int64_t)b);
}

/* floor(sqrt(v)) of a 64-bit unsigned value (bit-by-bit, 32 iterations, no division). */
static inline uint32_t dg_isqrt64(uint64_t v)
{
    uint64_t res = 0U;
    uint64_t bit = (uint64_t)1U << 62;
    while (bit > v) {
        bit >>= 2;
    }
    while (bit != 0U) {
        if (v >= res + bit) {
            v -= res + bit;
            res = (res >> 1) + bit;
        } else {
            res >>= 1;
        }
        bit >>= 2;
    }
    return (uint32_t)res;
}

#endif /* DG_FIXED_H */
