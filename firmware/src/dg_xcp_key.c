/* dieselgov firmware: the XCP key of a seed, and the key of the seed generator, both from the device
 * secret (see dg_xcp.h).
 *
 * The secret is a build input, not source: dg_xcp_secret.h, which hil/host/secret.py writes into
 * build/xcp/ from the file DIESELGOV_XCP_SECRET names (or from the checkout's development default,
 * drawn at random once). A build without it fails here, on the #include. This file is compiled into
 * the firmware and, unchanged, into the master's seed&key library (firmware/seednkey/), so that the
 * two cannot disagree; nothing else sees the secret.
 *
 * The cipher is XTEA (Needham and Wheeler, 1997): a 64-bit block, a 128-bit key, 32 cycles of 32-bit
 * additions, shifts and exclusive ors (what an e200z4 does in one instruction each: about 700
 * instructions a block, no table, no multiplication). Known-plaintext pairs (seeds and keys on the
 * bus) do not reveal the key.
 */
#include <stddef.h>
#include <stdint.h>

#include "dg_xcp.h"
#include "dg_xcp_int.h"
#include "dg_xcp_secret.h"

#define XTEA_CYCLES 32U
#define XTEA_DELTA  0x9E3779B9U
#define KEY_DOMAIN  0x4B455900U  /* "KEY\0": the key's block is (seed, "KEY" resource) */
#define SEED_DOMAIN_0 0x53454544U  /* "SEED" */
#define SEED_DOMAIN_1 0x44524247U  /* "DRBG": the seed cipher's key is XTEA of ("SEED", "DRBG") */

static const uint32_t secret[4] = {
    (uint32_t)XCP_SECRET_W0, (uint32_t)XCP_SECRET_W1, (uint32_t)XCP_SECRET_W2, (uint32_t)XCP_SECRET_W3
};

/* XTEA encryption of v[0], v[1] under k. Scaling and overflow: unsigned 32-bit arithmetic modulo 2^32
 * throughout (intended); the shifts are of unsigned words. */
static void xtea(uint32_t v[2], const uint32_t k[4])
{
    uint32_t v0 = v[0];
    uint32_t v1 = v[1];
    uint32_t sum = 0U;
    uint32_t i;
    for (i = 0U; i < XTEA_CYCLES; i++) {
        v0 += (((v1 << 4) ^ (v1 >> 5)) + v1) ^ (sum + k[sum & 3U]);
        sum += XTEA_DELTA;
        v1 += (((v0 << 4) ^ (v0 >> 5)) + v0) ^ (sum + k[(sum >> 11) & 3U]);
    }
    v[0] = v0;
    v[1] = v1;
}

/* The key: k = first word of XTEA_secret(s, "KEY" | resource), s the seed's bytes as a big-endian
 * word; the key's bytes big-endian. Different seeds or resources give unrelated keys. */
uint32_t dg_xcp_key(const uint8_t *seed, uint32_t seed_len, uint8_t resource, uint8_t *key)
{
    uint32_t v[2];
    if ((seed == NULL) || (key == NULL) || (seed_len != DG_XCP_SEED_BYTES)) {
        return 0U;
    }
    v[0] = ((uint32_t)seed[0] << 24) | ((uint32_t)seed[1] << 16) | ((uint32_t)seed[2] << 8) | (uint32_t)seed[3];
    v[1] = KEY_DOMAIN | (uint32_t)resource;
    xtea(v, secret);
    key[0] = (uint8_t)((v[0] >> 24) & 0xFFU);
    key[1] = (uint8_t)((v[0] >> 16) & 0xFFU);
    key[2] = (uint8_t)((v[0] >> 8) & 0xFFU);
    key[3] = (uint8_t)(v[0] & 0xFFU);
    return DG_XCP_KEY_BYTES;
}

void dg_xcp_seed_cipher_key(uint16_t key[4])
{
    uint32_t v[2] = { SEED_DOMAIN_0, SEED_DOMAIN_1 };
    xtea(v, secret);
    key[0] = (uint16_t)(v[0] >> 16);     /* k0 */
    key[1] = (uint16_t)(v[0] & 0xFFFFU); /* l0 */
    key[2] = (uint16_t)(v[1] >> 16);     /* l1 */
    key[3] = (uint16_t)(v[1] & 0xFFFFU); /* l2 */
}
