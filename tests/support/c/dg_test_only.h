/* dieselgov tests: firmware-side helpers only the tests call (tests/support/c_helpers.py builds them
 * into their own cffi module). Not part of the firmware: no firmware code uses them. */
#ifndef DG_TEST_ONLY_H
#define DG_TEST_ONLY_H

#include <stdint.h>

/* a (Qfa) * b (Qfb) -> Qfo, saturated to int32 (dg_fixed.h's primitives, composed). */
int32_t dg_mul_q(int32_t a, uint32_t fa, int32_t b, uint32_t fb, uint32_t fo);
/* n / d truncated toward zero (as C's /) and saturated to int32, for d != 0 and |n| < 2^63. */
int32_t dg_sdiv_sat(int64_t n, int32_t d);
/* a (Qfa) / b (Qfb) -> Qfo, saturated; b == 0 gives 0 and sets *fault (never divides by zero). */
int32_t dg_div_q(int32_t a, uint32_t fa, int32_t b, uint32_t fb, uint32_t fo, uint32_t *fault);
/* fhan of eq (24) from h0 alone, through the observer's own fhan (dg_fhan.h): x1 Q DG_F_X, x2
 * Q DG_F_D, r0 Q DG_F_R0, h0 Q DG_F_T; result Q DG_F_V. */
int32_t dg_fhan_q(int32_t x1, int32_t x2, int32_t r0, int32_t h0, uint32_t *fault);

#endif /* DG_TEST_ONLY_H */
