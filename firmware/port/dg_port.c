/* dieselgov firmware: what a freestanding ECU build provides itself (no libc): memset, memcpy.
 * Only the PowerPC budget build links this; the host build takes them from the C library.
 *
 * Word-wise: the periodic path clears and copies small structures (a frame's signal struct before
 * it is packed, a frame copied, a DAQ packet's data) at every control step: a word-aligned block of
 * whole words (a frame's data, dg_frame_t, is one) goes by 32-bit words, anything else byte by byte.
 * The e200z4 stores a word in one cycle as it stores a byte (hil/e200z4_timing.toml), so such a clear
 * of n bytes costs n/4 stores, not n; aligning the head of an odd block costs more set-up than it
 * saves at these sizes (8 to 16 bytes, measured in the emulator). */
#include <stddef.h>
#include <stdint.h>

/* A word that may alias any object (GCC's may_alias: the only compiler of this file, the PowerPC
 * cross build of hil/budget/elf.py): memset and memcpy store into objects of every type. */
typedef uint32_t dg_word_t __attribute__((__may_alias__));

void *memset(void *dst, int c, size_t n);
void *memcpy(void *dst, const void *src, size_t n);

/* Scaling and overflow: the fill byte (c converted to unsigned char, as the C library's) repeated in
 * the four bytes of a word by two shifts and ORs: at most 0xFFFFFFFF, no overflow. */
void *memset(void *dst, int c, size_t n)
{
    uint8_t *d = (uint8_t *)dst;
    const uint8_t b = (uint8_t)c;
    size_t i;
    if ((((uintptr_t)d | (uintptr_t)n) & 3U) == 0U) {
        /* a word-aligned clear of whole words (a frame's data, a word-aligned structure) */
        dg_word_t *dw = (dg_word_t *)dst;
        const size_t words = n >> 2U;
        uint32_t w = b;
        w |= w << 8U;
        w |= w << 16U;
#pragma GCC unroll 1
        for (i = 0U; i < words; i++) {
            dw[i] = w;
        }
    } else {
#pragma GCC unroll 1
        for (i = 0U; i < n; i++) {
            d[i] = b;
        }
    }
    return dst;
}

/* Word-wise when source, destination and length are all whole words (the frames and structures the
 * firmware copies), else byte by byte. */
void *memcpy(void *dst, const void *src, size_t n)
{
    uint8_t *d = (uint8_t *)dst;
    const uint8_t *s = (const uint8_t *)src;
    size_t i;
    if ((((uintptr_t)d | (uintptr_t)s | (uintptr_t)n) & 3U) == 0U) {
        dg_word_t *dw = (dg_word_t *)dst;
        const dg_word_t *sw = (const dg_word_t *)src;
        const size_t words = n >> 2U;
#pragma GCC unroll 1
        for (i = 0U; i < words; i++) {
            dw[i] = sw[i];
        }
    } else {
#pragma GCC unroll 1
        for (i = 0U; i < n; i++) {
            d[i] = s[i];
        }
    }
    return dst;
}
