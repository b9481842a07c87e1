/* dieselgov firmware: fhan of eq (24), the observer's nonlinear function, as the observer
 * (dg_observer.c) computes it. Internal: a static function, included by dg_observer.c (and compiled into
 * the tests' own module as its copy, tests/support/c/dg_test_only.c). */
#ifndef DG_FHAN_H
#define DG_FHAN_H

#include <stdint.h>

#include "dg_fixed.h"
#include "dg_gov_int.h"

/* fhan of eq (24) with 1/h0 given (inv_h0, Q DG_F_IH) and r0 also in Q DG_F_V (r0v, the result's
 * limit): the two divisions of the law by h0 and d = r0 h0 become multiplications (y / h0, and
 * r0 a / d = a / h0).
 * Scaling and overflow: d = r0 h0 in Q F_D, d0 = h0 d and y = x1 + h0 x2 in Q F_X, the square
 * root argument d^2 + 8 r0 |y| in Q 2F_D (int64, both terms < 2^62 in the design envelope,
 * saturated otherwise), a in Q F_D; y inv_h0 and a inv_h0 are products of two int32 (< 2^62)
 * requantised to Q F_D and Q F_V; the result is clamped to +/-r0, in Q F_V. */
/* (out of line, as when the task and the observer were one unit and fhan had two callers) */
static DG_OUT_OF_LINE int32_t fhan_inv(int32_t x1, int32_t x2, int32_t r0, int32_t r0v, int32_t h0, int32_t inv_h0,
                                       uint32_t *fault);
static int32_t fhan_inv(int32_t x1, int32_t x2, int32_t r0, int32_t r0v, int32_t h0, int32_t inv_h0, uint32_t *fault)
{
    int32_t d;
    int32_t d0;
    int32_t y;
    int32_t a;
    int32_t v;
    if ((r0 <= 0) || (r0v < 0) || (h0 <= 0) || (inv_h0 <= 0)) {
        *fault = 1U;
        return 0;
    }
    d = dg_sat32(dg_requant(dg_mul32(r0, h0), DG_F_R0 + DG_F_T, DG_F_D));
    d0 = dg_sat32(dg_requant(dg_mul32(h0, d), DG_F_T + DG_F_D, DG_F_X));
    y = dg_sat32((int64_t)x1 + dg_requant(dg_mul32(h0, x2), DG_F_T + DG_F_D, DG_F_X));
    if (abs32(y) > d0) {
        /* 8 r0 |y| in Q 2F_D is r0 |y| in Q (2F_D + 3); the sum fits uint64 and its half-root step
         * int32 (firmware/README.md, Proofs, P5) */
        const uint64_t arg = (uint64_t)dg_mul32(d, d) +
                             (uint64_t)dg_requant(dg_mul32(r0, abs32(y)), DG_F_R0 + DG_F_X, 2U * DG_F_D + 3U);
        const int32_t half = (int32_t)((dg_isqrt64(arg) - (uint32_t)d) >> 1);
        a = sat_add(x2, (y > 0) ? half : -half);
    } else {
        a = sat_add(x2, dg_sat32(dg_requant(dg_mul32(y, inv_h0), DG_F_X + DG_F_IH, DG_F_D)));
    }
    if (abs32(a) > d) {
        return (a > 0) ? -r0v : r0v;
    }
    if (d == 0) {
        *fault = 1U;
        return 0;
    }
    /* -r0 a / d = -a / h0, within +/-r0 up to rounding (|a| <= d) */
    v = dg_sat32(-dg_requant(dg_mul32(a, inv_h0), DG_F_D + DG_F_IH, DG_F_V));
    return dg_clamp32(v, -r0v, r0v);
}

#endif /* DG_FHAN_H */
