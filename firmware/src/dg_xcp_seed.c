/* dieselgov firmware: the XCP slave's seeds, its key check and the delay after wrong keys (see
 * dg_xcp.h): GET_SEED and UNLOCK.
 *
 * Seeds an observer of the bus cannot predict. A seed is Speck32/64 (Beaulieu et al., 2013: a 32-bit
 * block cipher of 16-bit additions, rotations and exclusive ors, 22 rounds) of a hidden 32-bit
 * counter, under a key derived from the device secret (dg_xcp_seed_cipher_key, dg_xcp_key.c). The
 * counter never appears on the bus: the first seed after power-up enciphers the pool, each later one
 * the counter moved on by 1 + (pool mod 256). The pool is stirred with what the ECU alone sees: its
 * own timer at every background tick (dg_xcp_tick), any value a port feeds (dg_xcp_stir: on the
 * chip, the free-running timer at each received frame), the count of frames handled, and the hidden
 * counter itself. Without the secret, the published algorithm and every frame on the bus do not
 * predict the next seed better than chance (a 32-bit guess); with a leaked secret, the pool still
 * hides the counter's steps. Within a power cycle a seed never repeats before 2^24 seeds (the
 * counter moves by at most 256 and the cipher is a permutation); a seed never equals the one before.
 *
 * The delay after wrong keys (dg_xcp.h): the count of wrong keys in a row and the remaining delay
 * live in dg_xcp_t, untouched by CONNECT and DISCONNECT; dg_xcp_tick counts the delay down on the
 * ECU's background clock, which no frame can set (a frame's EdgeTime is the master's to choose).
 */
#include <stddef.h>
#include <stdint.h>

#include "dg_xcp.h"
#include "dg_xcp_int.h"

#define POOL_MUL 0x9E3779B1U  /* odd: the stir is a bijection of the pool for each value */

static uint16_t rol16(uint16_t v, uint32_t r)
{
    return (uint16_t)(((uint32_t)v << r) | ((uint32_t)v >> (16U - r)));
}

static uint16_t ror16(uint16_t v, uint32_t r)
{
    return (uint16_t)(((uint32_t)v >> r) | ((uint32_t)v << (16U - r)));
}

/* Speck32/64's key schedule: key = (k0, l0, l1, l2), the key words of the specification's (l2, l1,
 * l0, k0). Scaling and overflow: 16-bit additions modulo 2^16 (intended). */
void dg_xcp_speck32_schedule(const uint16_t key[4], uint16_t rk[DG_XCP_SPECK_ROUNDS])
{
    uint16_t l[3];
    uint32_t i;
    rk[0] = key[0];
    l[0] = key[1];
    l[1] = key[2];
    l[2] = key[3];
    for (i = 0U; (i + 1U) < DG_XCP_SPECK_ROUNDS; i++) {
        const uint16_t li = (uint16_t)((uint16_t)(rk[i] + ror16(l[i % 3U], 7U)) ^ (uint16_t)i);
        l[i % 3U] = li;
        rk[i + 1U] = (uint16_t)(rol16(rk[i], 2U) ^ li);
    }
}

/* Speck32/64 encryption of the block (x, y) = (high, low half of block). Scaling and overflow: as above. */
uint32_t dg_xcp_speck32(const uint16_t rk[DG_XCP_SPECK_ROUNDS], uint32_t block)
{
    uint16_t x = (uint16_t)(block >> 16);
    uint16_t y = (uint16_t)(block & 0xFFFFU);
    uint32_t i;
    for (i = 0U; i < DG_XCP_SPECK_ROUNDS; i++) {
        x = (uint16_t)((uint16_t)(ror16(x, 7U) + y) ^ rk[i]);
        y = (uint16_t)(rol16(y, 2U) ^ x);
    }
    return ((uint32_t)x << 16) | (uint32_t)y;
}

/* The pool absorbs v. Scaling and overflow: modulo 2^32 (intended). */
void dg_xcp_stir(dg_xcp_t *x, uint32_t v)
{
    x->pool = (((x->pool << 5) | (x->pool >> 27)) ^ v) * POOL_MUL;
}

void dg_xcp_seed_init(dg_xcp_t *x)
{
    uint16_t key[4];
    dg_xcp_seed_cipher_key(key);
    dg_xcp_speck32_schedule(key, x->seed_rk);
}

/* The next seed word: the counter moved (or, first, set from the pool) and enciphered. */
static uint32_t next_seed(dg_xcp_t *x)
{
    const uint32_t last = ((uint32_t)x->seed[0] << 24) | ((uint32_t)x->seed[1] << 16) | ((uint32_t)x->seed[2] << 8) |
                          (uint32_t)x->seed[3];
    uint32_t s;
    uint32_t tries;
    dg_xcp_stir(x, x->frames);
    for (tries = 0U; tries < 2U; tries++) {
        if ((x->seeds == 0U) && (tries == 0U)) {
            x->seed_ctr = x->pool;
        } else {
            x->seed_ctr += 1U + (x->pool & 0xFFU); /* modulo 2^32 */
        }
        s = dg_xcp_speck32(x->seed_rk, x->seed_ctr);
        dg_xcp_stir(x, x->seed_ctr);
        if ((s != last) || (x->seeds == 0U)) {
            break; /* a permutation of distinct counters: the second try differs from the last seed */
        }
    }
    return s;
}

/* The delay after the n-th wrong key in a row: 1 s, 2 s, 4 s, ... up to the maximum. */
static uint32_t key_delay(uint32_t n)
{
    const uint32_t shift = (n > 7U) ? 6U : ((n < 2U) ? 0U : (n - 1U));
    const uint32_t d = (uint32_t)DG_XCP_KEY_DELAY_US << shift;  /* at most 64 s: below 2^32 */
    return (d > DG_XCP_KEY_DELAY_MAX_US) ? (uint32_t)DG_XCP_KEY_DELAY_MAX_US : d;
}

/* GET_SEED mode resource: mode 0 a seed for one protected resource (4 bytes), or length 0 when it is
 * unlocked; mode 1 (the rest of a seed) has nothing left: length 0 after a seed, ERR_SEQUENCE
 * otherwise. During the delay after a wrong key: ERR_RESOURCE_TEMPORARY_NOT_ACCESSIBLE. */
uint32_t dg_xcp_get_seed(dg_xcp_t *x, const uint8_t *d, uint32_t len, uint8_t *resp)
{
    const uint8_t mode = (len >= 3U) ? d[1] : 0U;
    const uint8_t res = (len >= 3U) ? d[2] : 0U;
    uint32_t s;
    uint32_t i;
    if (len < 3U) {
        return dg_xcp_refuse(x, DG_XCP_ERR_CMD_SYNTAX, resp);
    }
    if (x->key_wait_us != 0U) {
        return dg_xcp_refuse(x, DG_XCP_ERR_RESOURCE_TEMPORARY_NOT_ACCESSIBLE, resp);
    }
    if (mode == 1U) {
        if (x->seed_res == 0U) {
            return dg_xcp_refuse(x, DG_XCP_ERR_SEQUENCE, resp);
        }
        resp[1] = 0U;
        return xcp_positive(x, resp, 2U);
    }
    if ((mode != 0U) || ((res != DG_XCP_RES_CAL_PAG) && (res != DG_XCP_RES_DAQ))) {
        return dg_xcp_refuse(x, DG_XCP_ERR_OUT_OF_RANGE, resp);
    }
    if ((x->locked & res) == 0U) {
        x->seed_res = 0U;
        resp[1] = 0U; /* not protected: no seed, no UNLOCK */
        return xcp_positive(x, resp, 2U);
    }
    s = next_seed(x);
    x->seed[0] = (uint8_t)((s >> 24) & 0xFFU); /* big-endian, whatever the CPU's order (as the key reads it) */
    x->seed[1] = (uint8_t)((s >> 16) & 0xFFU);
    x->seed[2] = (uint8_t)((s >> 8) & 0xFFU);
    x->seed[3] = (uint8_t)(s & 0xFFU);
    xcp_count(&x->seeds);
    x->seed_res = res;
    resp[1] = (uint8_t)DG_XCP_SEED_BYTES;
    for (i = 0U; i < DG_XCP_SEED_BYTES; i++) {
        resp[2U + i] = x->seed[i];
    }
    return xcp_positive(x, resp, 2U + DG_XCP_SEED_BYTES);
}

/* UNLOCK length key: after GET_SEED, the whole 4-byte key in one frame. A wrong key: ERR_ACCESS_LOCKED,
 * the session ends (the XCP rule: the master connects again) and the delay starts. */
uint32_t dg_xcp_unlock(dg_xcp_t *x, const uint8_t *d, uint32_t len, uint8_t *resp)
{
    uint8_t key[DG_XCP_KEY_BYTES];
    uint32_t n;
    uint32_t diff;
    uint32_t i;
    n = (len < 2U) ? 0U : (((uint32_t)d[1] < DG_XCP_DOWNLOAD_MAX) ? (uint32_t)d[1] : DG_XCP_DOWNLOAD_MAX);
    if (len < (2U + n)) {
        return dg_xcp_refuse(x, DG_XCP_ERR_CMD_SYNTAX, resp); /* the length byte and the key bytes it announces */
    }
    if (x->key_wait_us != 0U) {
        return dg_xcp_refuse(x, DG_XCP_ERR_RESOURCE_TEMPORARY_NOT_ACCESSIBLE, resp);
    }
    if (x->seed_res == 0U) {
        return dg_xcp_refuse(x, DG_XCP_ERR_SEQUENCE, resp);
    }
    (void)dg_xcp_key(x->seed, DG_XCP_SEED_BYTES, x->seed_res, key);
    diff = 0U;
    if (d[1] != DG_XCP_KEY_BYTES) {
        diff = 1U;
    }
    for (i = 0U; (diff == 0U) && (i < DG_XCP_KEY_BYTES); i++) {
        diff |= (uint32_t)(d[2U + i] ^ key[i]);
    }
    if (diff != 0U) {
        xcp_count(&x->bad_key);
        xcp_count(&x->key_fails);
        x->key_wait_us = key_delay(x->key_fails);
        dg_xcp_session_end(x);
        return dg_xcp_refuse(x, DG_XCP_ERR_ACCESS_LOCKED, resp);
    }
    x->key_fails = 0U;
    x->locked = (uint8_t)(x->locked & (uint8_t)~x->seed_res);
    x->seed_res = 0U;
    resp[1] = x->locked;
    return xcp_positive(x, resp, 2U);
}
