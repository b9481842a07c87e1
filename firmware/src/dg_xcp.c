/* dieselgov firmware: the XCP slave's session, configuration, clock, memory reads and the command
 * dispatcher (see dg_xcp.h); seeds, keys and the delay after wrong keys are in dg_xcp_seed.c (the
 * key itself in dg_xcp_key.c), the calibration staging in dg_xcp_cal.c, the DAQ lists in
 * dg_xcp_daq.c.
 */
#include <stddef.h>
#include <string.h>

#include "dg_xcp.h"
#include "dg_xcp_int.h"

#define DG_XCP_RESOURCES (DG_XCP_RES_CAL_PAG | DG_XCP_RES_DAQ)
/* COMM_MODE_BASIC: OPTIONAL (GET_COMM_MODE_INFO answers), the byte order in bit 0, granularity BYTE,
 * no slave block mode */
#if (DG_XCP_BIG_ENDIAN != 0)
#define DG_XCP_COMM_BASIC 0x81U
#else
#define DG_XCP_COMM_BASIC 0x80U
#endif
#define DG_XCP_MASTER_BLOCK  0x01U     /* COMM_MODE_OPTIONAL: MASTER_BLOCK_MODE */
#define DG_XCP_SS_DAQ_RUNNING 0x40U    /* GET_STATUS session status */
#define DG_XCP_UPLOAD_MAX (DG_XCP_MAX_CTO - 1U)  /* bytes in an UPLOAD response (no slave block mode) */
#define DG_XCP_ID_MAX 255U

/* --- counters and the negative response ----------------------------------------------------------- */

uint32_t dg_xcp_refuse(dg_xcp_t *x, uint8_t code, uint8_t *resp)
{
    switch (code) {
    case DG_XCP_ERR_CMD_UNKNOWN:
        xcp_count(&x->cmd_unknown);
        break;
    case DG_XCP_ERR_CMD_SYNTAX:
        xcp_count(&x->cmd_syntax);
        break;
    case DG_XCP_ERR_OUT_OF_RANGE:
        xcp_count(&x->out_of_range);
        break;
    case DG_XCP_ERR_WRITE_PROTECTED:
        xcp_count(&x->write_protected);
        break;
    case DG_XCP_ERR_ACCESS_DENIED:
        xcp_count(&x->access_denied);
        break;
    case DG_XCP_ERR_ACCESS_LOCKED:
        xcp_count(&x->access_locked);
        break;
    case DG_XCP_ERR_SEQUENCE:
        xcp_count(&x->sequence);
        break;
    case DG_XCP_ERR_DAQ_CONFIG:
        xcp_count(&x->daq_config);
        break;
    case DG_XCP_ERR_DAQ_ACTIVE:
        xcp_count(&x->daq_active);
        break;
    case DG_XCP_ERR_MEMORY_OVERFLOW:
        xcp_count(&x->memory_overflow);
        break;
    case DG_XCP_ERR_RESOURCE_TEMPORARY_NOT_ACCESSIBLE:
        xcp_count(&x->key_delayed);
        break;
    default:
        xcp_count(&x->synch); /* ERR_CMD_SYNCH, the answer to SYNCH */
        break;
    }
    resp[0] = DG_XCP_PID_ERR;
    resp[1] = code;
    return 2U;
}

/* --- the configuration ------------------------------------------------------------------------------ */

/* 1 when [addr, addr + len) (len >= 1) lies inside s. Scaling and overflow: differences only, no
 * addr + len (which may wrap). */
static uint32_t seg_holds(const dg_xcp_seg_t *s, uint32_t addr, uint32_t len)
{
    uint32_t ok = 0U;
    if ((addr >= s->addr) && (len <= s->size) && ((addr - s->addr) <= (s->size - len))) {
        ok = 1U;
    }
    return ok;
}

int32_t dg_xcp_seg_find(const dg_xcp_t *x, uint32_t addr, uint32_t len, uint8_t flag)
{
    uint32_t i;
    if ((x->cfg_ok == 0U) || (len == 0U)) {
        return -1;
    }
    for (i = 0U; i < x->cfg->n_segs; i++) {
        const dg_xcp_seg_t *s = &x->cfg->segs[i];
        if (((s->flags & flag) != 0U) && (seg_holds(s, addr, len) != 0U)) {
            return (int32_t)i;
        }
    }
    return -1;
}

static uint32_t seg_ok(const dg_xcp_seg_t *s)
{
    const uint32_t known = DG_XCP_SEG_READ | DG_XCP_SEG_WRITE;
    return ((s->ptr != NULL) && (s->size != 0U) && ((s->size - 1U) <= (UINT32_MAX - s->addr)) &&
            (((uint32_t)s->flags & ~known) == 0U)) ? 1U : 0U;
}

static uint32_t obj_ok(const dg_xcp_t *x, const dg_xcp_obj_t *o)
{
    const uint32_t es = o->elem_size;
    uint32_t ok = 0U;
    if ((es == 1U) || (es == 2U) || (es == 4U) || (es == 8U)) {
        ok = 1U;
    }
    if ((ok != 0U) && ((o->count == 0U) || ((xcp_obj_span(o) - 1U) > (UINT32_MAX - o->addr)) || (o->min > o->max))) {
        ok = 0U;
    }
    if ((ok != 0U) && (o->is_signed == 0U) && (o->min < 0)) {
        ok = 0U; /* an unsigned element's bound below 0 */
    }
    if ((ok != 0U) && (o->writable != 0U) && (xcp_obj_span(o) > DG_XCP_STAGE_MAX)) {
        ok = 0U; /* a writable object larger than the stage could not commit whole */
    }
    if ((ok != 0U) && (o->writable != 0U)) {
        uint32_t i;
        uint32_t in_seg = 0U;
        for (i = 0U; i < x->cfg->n_segs; i++) {
            const dg_xcp_seg_t *s = &x->cfg->segs[i];
            if (((s->flags & DG_XCP_SEG_WRITE) != 0U) && (seg_holds(s, o->addr, xcp_obj_span(o)) != 0U)) {
                in_seg = 1U;
            }
        }
        ok = in_seg;
    }
    return ok;
}

/* The configuration's checks: segments that do not wrap, objects of 1, 2, 4 or 8-byte elements,
 * sorted and apart, each writable one inside a writable segment and no larger than the stage, the
 * cross-field rules well formed. O(n_objs n_segs + n_rules n_segs), at init. */
static uint32_t cfg_check(const dg_xcp_t *x)
{
    const dg_xcp_cfg_t *c = x->cfg;
    uint32_t i;
    if ((c == NULL) || ((c->n_segs != 0U) && (c->segs == NULL)) || ((c->n_objs != 0U) && (c->objs == NULL))) {
        return 0U;
    }
    for (i = 0U; i < c->n_segs; i++) {
        if (seg_ok(&c->segs[i]) == 0U) {
            return 0U;
        }
    }
    for (i = 0U; i < c->n_objs; i++) {
        if (obj_ok(x, &c->objs[i]) == 0U) {
            return 0U;
        }
        if ((i > 0U) && ((c->objs[i].addr <= c->objs[i - 1U].addr) ||
                         ((c->objs[i].addr - c->objs[i - 1U].addr) < xcp_obj_span(&c->objs[i - 1U])))) {
            return 0U; /* unsorted or overlapping */
        }
    }
    return dg_xcp_rules_ok(x);
}

void dg_xcp_init(dg_xcp_t *x, const dg_xcp_cfg_t *cfg)
{
    (void)memset(x, 0, sizeof(*x));
    x->cfg = cfg;
    x->cfg_ok = (uint8_t)cfg_check(x);
    x->locked = (uint8_t)DG_XCP_RESOURCES;
    dg_xcp_seed_init(x);
    if ((cfg != NULL) && (cfg->id != NULL)) {
        const uint8_t *id = (const uint8_t *)cfg->id; /* the text's bytes */
        uint32_t n = 0U;
        while ((n < DG_XCP_ID_MAX) && (id[n] != 0U)) {
            n++;
        }
        x->id_len = (uint16_t)n;
    }
}

/* --- the session ---------------------------------------------------------------------------------------- */

/* The session ends (DISCONNECT, CONNECT, a wrong key): DAQ stopped, resources locked, what the stage
 * holds half written dropped (objects staged whole, and released ones, stay for the next commit). */
void dg_xcp_session_end(dg_xcp_t *x)
{
    x->connected = 0U;
    x->locked = (uint8_t)DG_XCP_RESOURCES;
    x->seed_res = 0U;
    x->idle_us = 0U;
    dg_xcp_daq_stop(x);
    dg_xcp_stage_abandon(x);
}

/* The clock (dg_xcp.h). Scaling and overflow: differences modulo 2^32; one above 2^31 (a step back)
 * counts as 0; the idle time saturates. */
void dg_xcp_tick(dg_xcp_t *x, uint32_t now_us)
{
    uint32_t dt = 0U;
    if (x->have_tick != 0U) {
        dt = now_us - x->tick_us;
        if (dt >= 0x80000000UL) {
            dt = 0U;
        }
    }
    x->have_tick = 1U;
    x->tick_us = now_us;
    dg_xcp_stir(x, now_us);
    x->key_wait_us = (dt >= x->key_wait_us) ? 0U : (x->key_wait_us - dt);
    if ((x->connected != 0U) && (dg_xcp_stage_pending(x) != 0U)) {
        xcp_add(&x->idle_us, dt);
        if (x->idle_us >= DG_XCP_TRANSFER_TIMEOUT_US) {
            xcp_count(&x->timeouts);
            dg_xcp_stage_abandon(x);
        }
    }
}

static uint32_t cmd_connect(dg_xcp_t *x, const uint8_t *d, uint32_t len, uint8_t *resp)
{
    if (len < 2U) {
        return dg_xcp_refuse(x, DG_XCP_ERR_CMD_SYNTAX, resp);
    }
    if (d[1] != 0U) {
        return dg_xcp_refuse(x, DG_XCP_ERR_OUT_OF_RANGE, resp); /* only the normal mode */
    }
    dg_xcp_session_end(x);
    dg_xcp_daq_free(x);
    x->connected = 1U;
    x->mta = 0U;
    x->txt = NULL;
    resp[1] = (uint8_t)DG_XCP_RESOURCES;
    resp[2] = (uint8_t)DG_XCP_COMM_BASIC;
    resp[3] = (uint8_t)DG_XCP_MAX_CTO;
    xcp_put16(&resp[4], DG_XCP_MAX_DTO);
    resp[6] = 1U; /* protocol layer version */
    resp[7] = 1U; /* transport layer version */
    return xcp_positive(x, resp, 8U);
}

static uint32_t cmd_get_status(dg_xcp_t *x, uint8_t *resp)
{
    resp[1] = (uint8_t)((dg_xcp_daq_running(x) != 0U) ? DG_XCP_SS_DAQ_RUNNING : 0U);
    resp[2] = x->locked;
    resp[3] = 0U;              /* state number */
    xcp_put16(&resp[4], 0U);   /* session configuration id */
    return xcp_positive(x, resp, 6U);
}

static uint32_t cmd_get_comm_mode_info(dg_xcp_t *x, uint8_t *resp)
{
    resp[1] = 0U;
    resp[2] = (uint8_t)DG_XCP_MASTER_BLOCK;
    resp[3] = 0U;
    resp[4] = (uint8_t)DG_XCP_MAX_BS;
    resp[5] = 0U;     /* MIN_ST: no separation time between a block's frames */
    resp[6] = 0U;     /* QUEUE_SIZE: no interleaved mode */
    resp[7] = 0x10U;  /* driver version 1.0 */
    return xcp_positive(x, resp, 8U);
}

/* GET_ID type: types 0 and 1 the configuration's id (the A2L name), to be read by UPLOAD (mode 0:
 * the MTA points to it); any other type has none (length 0). */
static uint32_t cmd_get_id(dg_xcp_t *x, const uint8_t *d, uint32_t len, uint8_t *resp)
{
    uint32_t n = 0U;
    if (len < 2U) {
        return dg_xcp_refuse(x, DG_XCP_ERR_CMD_SYNTAX, resp);
    }
    if ((d[1] <= 1U) && (x->id_len != 0U)) {
        n = x->id_len;
        x->txt = (const uint8_t *)x->cfg->id;
        x->txt_len = x->id_len;
        x->txt_pos = 0U;
    }
    resp[1] = 0U;
    resp[2] = 0U;
    resp[3] = 0U;
    xcp_put32(&resp[4], n);
    return xcp_positive(x, resp, 8U);
}

/* --- memory: SET_MTA, UPLOAD, SHORT_UPLOAD ------------------------------------------------------------ */

static uint32_t cmd_set_mta(dg_xcp_t *x, const uint8_t *d, uint32_t len, uint8_t *resp)
{
    if (len < 8U) {
        return dg_xcp_refuse(x, DG_XCP_ERR_CMD_SYNTAX, resp);
    }
    if (d[3] != 0U) {
        return dg_xcp_refuse(x, DG_XCP_ERR_OUT_OF_RANGE, resp); /* address extension */
    }
    x->mta = xcp_get32(&d[4]);
    x->txt = NULL;
    dg_xcp_stage_set_mta(x, x->mta);
    return xcp_positive(x, resp, 1U);
}

/* n bytes from memory at addr into resp[1..]: all inside one readable segment, else nothing read. */
static uint32_t read_mem(dg_xcp_t *x, uint32_t addr, uint32_t n, uint8_t *resp)
{
    const int32_t k = dg_xcp_seg_find(x, addr, n, (uint8_t)DG_XCP_SEG_READ);
    const dg_xcp_seg_t *s;
    if (k < 0) {
        return dg_xcp_refuse(x, DG_XCP_ERR_ACCESS_DENIED, resp);
    }
    s = &x->cfg->segs[k];
    (void)memcpy(&resp[1], &s->ptr[addr - s->addr], n);
    return xcp_positive(x, resp, 1U + n);
}

static uint32_t cmd_upload(dg_xcp_t *x, const uint8_t *d, uint32_t len, uint8_t *resp)
{
    uint32_t n;
    uint32_t r;
    if (len < 2U) {
        return dg_xcp_refuse(x, DG_XCP_ERR_CMD_SYNTAX, resp);
    }
    n = d[1];
    if ((n == 0U) || (n > DG_XCP_UPLOAD_MAX)) {
        return dg_xcp_refuse(x, DG_XCP_ERR_OUT_OF_RANGE, resp); /* no slave block mode */
    }
    if (x->txt != NULL) {
        if (((uint32_t)x->txt_pos + n) > (uint32_t)x->txt_len) {
            return dg_xcp_refuse(x, DG_XCP_ERR_ACCESS_DENIED, resp);
        }
        (void)memcpy(&resp[1], &x->txt[x->txt_pos], n);
        x->txt_pos = (uint16_t)(x->txt_pos + n);
        return xcp_positive(x, resp, 1U + n);
    }
    r = read_mem(x, x->mta, n, resp);
    if (resp[0] == DG_XCP_PID_RES) {
        x->mta += n; /* modulo 2^32: a wrapped MTA fails the next access check */
    }
    return r;
}

static uint32_t cmd_short_upload(dg_xcp_t *x, const uint8_t *d, uint32_t len, uint8_t *resp)
{
    uint32_t n;
    uint32_t addr;
    uint32_t r;
    if (len < 8U) {
        return dg_xcp_refuse(x, DG_XCP_ERR_CMD_SYNTAX, resp);
    }
    n = d[1];
    if ((n == 0U) || (n > DG_XCP_UPLOAD_MAX) || (d[3] != 0U)) {
        return dg_xcp_refuse(x, DG_XCP_ERR_OUT_OF_RANGE, resp);
    }
    addr = xcp_get32(&d[4]);
    r = read_mem(x, addr, n, resp);
    if (resp[0] == DG_XCP_PID_RES) {
        x->mta = addr + n;
        x->txt = NULL;
    }
    return r;
}

/* --- the command dispatcher ------------------------------------------------------------------------------ */

uint32_t dg_xcp_rx(dg_xcp_t *x, const uint8_t *data, uint32_t len, uint32_t now_us, uint8_t *resp)
{
    uint32_t n = 0U;
    xcp_count(&x->frames);
    if ((data == NULL) || (len == 0U) || (len > DG_XCP_MAX_CTO)) {
        if (x->connected != 0U) {
            n = dg_xcp_refuse(x, DG_XCP_ERR_CMD_SYNTAX, resp);
        } else {
            xcp_count(&x->ignored);
        }
        return n;
    }
    if ((x->connected == 0U) && (data[0] != DG_XCP_CMD_CONNECT)) {
        xcp_count(&x->ignored); /* no answer before CONNECT */
        return 0U;
    }
    dg_xcp_stir(x, now_us ^ ((uint32_t)data[0] << 24));
    x->idle_us = 0U;
    switch (data[0]) {
    case DG_XCP_CMD_CONNECT:
        n = cmd_connect(x, data, len, resp);
        break;
    case DG_XCP_CMD_DISCONNECT:
        dg_xcp_session_end(x);
        n = xcp_positive(x, resp, 1U);
        break;
    case DG_XCP_CMD_GET_STATUS:
        n = cmd_get_status(x, resp);
        break;
    case DG_XCP_CMD_SYNCH:
        dg_xcp_stage_synch(x);
        n = dg_xcp_refuse(x, DG_XCP_ERR_CMD_SYNCH, resp);
        break;
    case DG_XCP_CMD_GET_COMM_MODE_INFO:
        n = cmd_get_comm_mode_info(x, resp);
        break;
    case DG_XCP_CMD_GET_ID:
        n = cmd_get_id(x, data, len, resp);
        break;
    case DG_XCP_CMD_GET_SEED:
        n = dg_xcp_get_seed(x, data, len, resp);
        break;
    case DG_XCP_CMD_UNLOCK:
        n = dg_xcp_unlock(x, data, len, resp);
        break;
    case DG_XCP_CMD_SET_MTA:
        n = cmd_set_mta(x, data, len, resp);
        break;
    case DG_XCP_CMD_UPLOAD:
        n = cmd_upload(x, data, len, resp);
        break;
    case DG_XCP_CMD_SHORT_UPLOAD:
        n = cmd_short_upload(x, data, len, resp);
        break;
    case DG_XCP_CMD_DOWNLOAD:
        n = dg_xcp_download(x, data, len, resp);
        break;
    case DG_XCP_CMD_DOWNLOAD_NEXT:
        n = dg_xcp_download_next(x, data, len, resp);
        break;
    default:
        n = dg_xcp_daq_cmd(x, data, len, resp); /* the DAQ commands, ERR_CMD_UNKNOWN for the rest */
        break;
    }
    if ((x->connected != 0U) && (data[0] != DG_XCP_CMD_SET_MTA) && (data[0] != DG_XCP_CMD_DOWNLOAD) &&
        (data[0] != DG_XCP_CMD_DOWNLOAD_NEXT) && (data[0] != DG_XCP_CMD_SYNCH) && (data[0] != DG_XCP_CMD_CONNECT)) {
        dg_xcp_stage_release(x); /* no calibration write, and the session goes on: the master moved on */
    }
    return n;
}
