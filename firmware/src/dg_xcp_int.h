/* dieselgov firmware: what the XCP slave's parts share (dg_xcp.c: the session and the dispatcher,
 * dg_xcp_cal.c: the calibration staging, dg_xcp_daq.c: the DAQ lists). Internal: included by those
 * files only. */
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
/* The object holding addr, or -1 (dg_xcp_cal.c). */
int32_t dg_xcp_obj_find(const dg_xcp_t *x, uint32_t addr);
/* DOWNLOAD and DOWNLOAD_NEXT (dg_xcp_cal.c): the response's length (0 within a block). */
uint32_t dg_xcp_download(dg_xcp_t *x, const uint8_t *d, uint32_t len, uint8_t *resp);
uint32_t dg_xcp_download_next(dg_xcp_t *x, const uint8_t *d, uint32_t len, uint8_t *resp);
/* The pending part of the stage (an incomplete element, an open block) dropped (dg_xcp_cal.c). */
void dg_xcp_stage_drop_pending(dg_xcp_t *x);
/* The DAQ commands (dg_xcp_daq.c): the response's length; ERR_CMD_UNKNOWN for any other code. */
uint32_t dg_xcp_daq_cmd(dg_xcp_t *x, const uint8_t *d, uint32_t len, uint8_t *resp);
/* No DAQ list: pools empty, the allocation sequence restarts (FREE_DAQ, CONNECT). */
void dg_xcp_daq_free(dg_xcp_t *x);
/* Every DAQ list stopped and unselected, the configuration kept (DISCONNECT). */
void dg_xcp_daq_stop(dg_xcp_t *x);
/* 1 when a DAQ list runs. */
uint32_t dg_xcp_daq_running(const dg_xcp_t *x);

#endif /* DG_XCP_INT_H */
