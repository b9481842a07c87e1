/* dieselgov firmware: what the XCP slave's parts share (dg_xcp.c: the session and the dispatcher,
 * dg_xcp_seed.c: seeds, keys and the delay, dg_xcp_key.c: the key and the seed cipher's key from the
 * device secret, dg_xcp_cal.c: DOWNLOAD and DOWNLOAD_NEXT, dg_xcp_stage.c: the calibration stage and
 * its commit, dg_xcp_daq.c: the DAQ lists). Internal:
 * included by those files only (and by the seed&key library's build of dg_xcp_key.c). */
#ifndef DG_XCP_INT_H
#define DG_XCP_INT_H

#include <stdint.h>

#include "dg_xcp.h"

/* A saturating counter. */
static inline void xcp_count(uint32_t *v)
{
    if (*v < UINT32_MAX) {
        (*v)++;
    }
}

/* A saturating sum. */
static inline void xcp_add(uint32_t *v, uint32_t n)
{
    *v = (n > (UINT32_MAX - *v)) ? UINT32_MAX : (*v + n);
}

/* A positive response of n bytes (resp[1 .. n) written by the caller). */
static inline uint32_t xcp_positive(dg_xcp_t *x, uint8_t *resp, uint32_t n)
{
    xcp_count(&x->positive);
    resp[0] = DG_XCP_PID_RES;
    return n;
}

/* The bytes an object spans: at most 65535 * 8 < 2^20. */
static inline uint32_t xcp_obj_span(const dg_xcp_obj_t *o)
{
    return (uint32_t)o->count * (uint32_t)o->elem_size;
}

/* A 16-bit field of a packet in the CPU's byte order (dg_xcp.h). */
static inline uint32_t xcp_get16(const uint8_t *p)
{
#if (DG_XCP_BIG_ENDIAN != 0)
    return ((uint32_t)p[0] << 8) | (uint32_t)p[1];
#else
    return ((uint32_t)p[1] << 8) | (uint32_t)p[0];
#endif
}

static inline uint32_t xcp_get32(const uint8_t *p)
{
#if (DG_XCP_BIG_ENDIAN != 0)
    return ((uint32_t)p[0] << 24) | ((uint32_t)p[1] << 16) | ((uint32_t)p[2] << 8) | (uint32_t)p[3];
#else
    return ((uint32_t)p[3] << 24) | ((uint32_t)p[2] << 16) | ((uint32_t)p[1] << 8) | (uint32_t)p[0];
#endif
}

static inline void xcp_put16(uint8_t *p, uint32_t v)
{
#if (DG_XCP_BIG_ENDIAN != 0)
    p[0] = (uint8_t)((v >> 8) & 0xFFU);
    p[1] = (uint8_t)(v & 0xFFU);
#else
    p[0] = (uint8_t)(v & 0xFFU);
    p[1] = (uint8_t)((v >> 8) & 0xFFU);
#endif
}

static inline void xcp_put32(uint8_t *p, uint32_t v)
{
#if (DG_XCP_BIG_ENDIAN != 0)
    p[0] = (uint8_t)((v >> 24) & 0xFFU);
    p[1] = (uint8_t)((v >> 16) & 0xFFU);
    p[2] = (uint8_t)((v >> 8) & 0xFFU);
    p[3] = (uint8_t)(v & 0xFFU);
#else
    p[0] = (uint8_t)(v & 0xFFU);
    p[1] = (uint8_t)((v >> 8) & 0xFFU);
    p[2] = (uint8_t)((v >> 16) & 0xFFU);
    p[3] = (uint8_t)((v >> 24) & 0xFFU);
#endif
}

/* The negative response FE code (2 bytes), counted by its code (dg_xcp.c). */
uint32_t dg_xcp_refuse(dg_xcp_t *x, uint8_t code, uint8_t *resp);
/* The segment holding all of [addr, addr + len) with the flag, or -1 (len >= 1; none when the
 * configuration was refused). */
int32_t dg_xcp_seg_find(const dg_xcp_t *x, uint32_t addr, uint32_t len, uint8_t flag);
/* The object holding addr, or -1 (dg_xcp_stage.c). */
int32_t dg_xcp_obj_find(const dg_xcp_t *x, uint32_t addr);
/* The session ends (DISCONNECT, CONNECT, a wrong key): DAQ stopped, resources locked, what the
 * stage holds half written dropped (dg_xcp.c). */
void dg_xcp_session_end(dg_xcp_t *x);
/* GET_SEED and UNLOCK (dg_xcp_seed.c): the response's length. */
uint32_t dg_xcp_get_seed(dg_xcp_t *x, const uint8_t *d, uint32_t len, uint8_t *resp);
uint32_t dg_xcp_unlock(dg_xcp_t *x, const uint8_t *d, uint32_t len, uint8_t *resp);
/* The seed cipher keyed from the device secret (dg_xcp_seed.c, at init). */
void dg_xcp_seed_init(dg_xcp_t *x);
/* The seed cipher's key from the device secret (dg_xcp_key.c). */
void dg_xcp_seed_cipher_key(uint16_t key[4]);
/* DOWNLOAD and DOWNLOAD_NEXT (dg_xcp_cal.c): the response's length (0 within a block, and for the
 * frames of a refused block). */
uint32_t dg_xcp_download(dg_xcp_t *x, const uint8_t *d, uint32_t len, uint8_t *resp);
uint32_t dg_xcp_download_next(dg_xcp_t *x, const uint8_t *d, uint32_t len, uint8_t *resp);
/* The stage and what the master does (dg_xcp_cal.c, see there): SET_MTA to addr; a command that is
 * no calibration write (the master moved on: what it staged is released); SYNCH (an incomplete
 * element and an open block dropped); the session's end or the transfer timeout (what is half
 * written dropped). dg_xcp_stage_pending: 1 while something would be dropped by the timeout. */
/* What DOWNLOAD and DOWNLOAD_NEXT (dg_xcp_cal.c) do to the stage (dg_xcp_stage.c): the stage cut
 * back to len bytes; the current transfer ends (its runs stay) or is refused (dropped with what is
 * half written of the objects it wrote); an open block's last frame came (its hold lifted); 1 when
 * addr lies inside an object, not at its first byte. */
void dg_xcp_stage_truncate(dg_xcp_t *x, uint32_t len);
void dg_xcp_xfer_close(dg_xcp_t *x);
void dg_xcp_xfer_refused(dg_xcp_t *x);
void dg_xcp_block_done(dg_xcp_t *x);
uint32_t dg_xcp_mid_object(const dg_xcp_t *x, uint32_t addr);
void dg_xcp_stage_set_mta(dg_xcp_t *x, uint32_t addr);
void dg_xcp_stage_release(dg_xcp_t *x);
void dg_xcp_stage_synch(dg_xcp_t *x);
void dg_xcp_stage_abandon(dg_xcp_t *x);
/* The cross-field rules (dg_xcp_stage.c): 1 when the configuration's rules hold for the page as it
 * would be if every complete element staged were committed (what an answered write may become: the
 * master moving on commits what it staged as it is), or when there are none; dg_xcp_rule_holds
 * (dg_xcp_rules.c): 1 when rule r holds with the runs marked in view (view[i] != 0) over memory;
 * dg_xcp_xfer_drop: the current transfer dropped whole, the objects it staged whole too (a write the
 * rules refused). */
uint32_t dg_xcp_rules_hold(const dg_xcp_t *x);
uint32_t dg_xcp_rule_holds(const dg_xcp_t *x, const uint8_t *view, const dg_xcp_rule_t *r);
/* The configuration's rules well formed (dg_xcp_rules.c, at init): kinds known, counts within bounds,
 * every address range inside a readable segment. */
uint32_t dg_xcp_rules_ok(const dg_xcp_t *x);
void dg_xcp_xfer_drop(dg_xcp_t *x);
uint32_t dg_xcp_stage_pending(const dg_xcp_t *x);
/* The DAQ commands (dg_xcp_daq.c): the response's length; ERR_CMD_UNKNOWN for any other code. */
uint32_t dg_xcp_daq_cmd(dg_xcp_t *x, const uint8_t *d, uint32_t len, uint8_t *resp);
/* No DAQ list: pools empty, the allocation sequence restarts (FREE_DAQ, CONNECT). */
void dg_xcp_daq_free(dg_xcp_t *x);
/* Every DAQ list stopped and unselected, the configuration kept (DISCONNECT). */
void dg_xcp_daq_stop(dg_xcp_t *x);
/* 1 when a DAQ list runs. */
uint32_t dg_xcp_daq_running(const dg_xcp_t *x);

#endif /* DG_XCP_INT_H */
