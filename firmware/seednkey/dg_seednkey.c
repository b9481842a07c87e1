/* dieselgov: the master's seed&key library for the firmware's XCP slave, with the ASAM / CANape
 * seed&key DLL entry points (pyxcp loads it as its seed_n_key_dll):
 *
 *   uint32_t XCP_GetAvailablePrivileges(uint8_t *privilege);
 *   uint32_t XCP_ComputeKeyFromSeed(uint8_t privilege, uint8_t byteLenSeed, const uint8_t *seed,
 *                                   uint8_t *byteLenKey, uint8_t *key);
 *
 * returning 0 (XcpSkExtFncAck), 1 (the privilege cannot be unlocked by this library), 2 (a seed of
 * another length) or 3 (*byteLenKey, the room in key, too small; on success it is set to the key's
 * length). The key is the firmware's own dg_xcp_key: this library is built from
 * firmware/src/dg_xcp_key.c and the build's secret header (hil/xcp/seedkey.py builds it into
 * build/xcp/, never into git), so that the two cannot disagree.
 */
#include <stddef.h>
#include <stdint.h>

#include "dg_xcp.h"

#define SK_ACK 0U
#define SK_ERR_PRIVILEGE_NOT_AVAILABLE 1U
#define SK_ERR_INVALID_SEED_LENGTH 2U
#define SK_ERR_UNSUFFICIENT_KEY_LENGTH 3U
#define SK_PRIVILEGES ((uint8_t)(DG_XCP_RES_CAL_PAG | DG_XCP_RES_DAQ))

#if defined(_WIN32)
#define SK_EXPORT __declspec(dllexport)
#else
#define SK_EXPORT __attribute__((visibility("default")))
#endif

SK_EXPORT uint32_t XCP_GetAvailablePrivileges(uint8_t *privilege);
SK_EXPORT uint32_t XCP_ComputeKeyFromSeed(uint8_t privilege, uint8_t byteLenSeed, const uint8_t *seed,
                                          uint8_t *byteLenKey, uint8_t *key);

SK_EXPORT uint32_t XCP_GetAvailablePrivileges(uint8_t *privilege)
{
    if (privilege != NULL) {
        *privilege = SK_PRIVILEGES;
    }
    return SK_ACK;
}

SK_EXPORT uint32_t XCP_ComputeKeyFromSeed(uint8_t privilege, uint8_t byteLenSeed, const uint8_t *seed,
                                          uint8_t *byteLenKey, uint8_t *key)
{
    if ((privilege != DG_XCP_RES_CAL_PAG) && (privilege != DG_XCP_RES_DAQ)) {
        return SK_ERR_PRIVILEGE_NOT_AVAILABLE;
    }
    if ((seed == NULL) || (byteLenSeed != DG_XCP_SEED_BYTES)) {
        return SK_ERR_INVALID_SEED_LENGTH;
    }
    if ((byteLenKey == NULL) || (key == NULL) || (*byteLenKey < DG_XCP_KEY_BYTES)) {
        return SK_ERR_UNSUFFICIENT_KEY_LENGTH;
    }
    *byteLenKey = (uint8_t)dg_xcp_key(seed, byteLenSeed, privilege, key);
    return SK_ACK;
}
