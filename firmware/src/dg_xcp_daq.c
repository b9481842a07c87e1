/* dieselgov firmware: the XCP slave's dynamic DAQ lists (see dg_xcp.h): their configuration
 * commands and the event that samples them.
 *
 * Pools: DG_XCP_DAQ_LISTS lists, DG_XCP_ODTS ODTs, DG_XCP_ENTRIES entries, allocated in the XCP
 * order FREE_DAQ, ALLOC_DAQ, ALLOC_ODT (each list once), ALLOC_ODT_ENTRY (each ODT once); out of
 * order: ERR_SEQUENCE; beyond a pool: ERR_MEMORY_OVERFLOW. A list's ODTs are consecutive in the pool,
 * so that the absolute ODT number (the DAQ packet's PID, identification field type 0) is the ODT's
 * index: FIRST_PID = first_odt. An entry is 1..7 bytes at an address inside a readable segment
 * (ERR_ACCESS_DENIED), and an ODT's entries fit its packet: 7 bytes after the PID, 3 in a list's
 * first ODT when it carries the 4-byte timestamp (ERR_DAQ_CONFIG, at WRITE_DAQ and at
 * SET_DAQ_LIST_MODE). Event channel 0 only, prescaler 1, no STIM, no PID_OFF (ERR_OUT_OF_RANGE).
 * The configuring and starting commands need the DAQ resource unlocked (ERR_ACCESS_LOCKED); the
 * information commands do not.
 */
#include <stddef.h>
#include <string.h>

#include "dg_xcp.h"
#include "dg_xcp_int.h"

#define DG_XCP_ODT_ENTRIES_MAX DG_XCP_ODT_PAYLOAD  /* entries of at least 1 byte in one ODT */
#define DG_XCP_BIT_OFFSET_NONE 0xFFU               /* WRITE_DAQ: a whole entry, no bit */

/* GET_DAQ_PROCESSOR_INFO: DAQ_PROPERTIES dynamic (bit 0) with timestamps (bit 4); DAQ_KEY_BYTE 0:
 * absolute ODT number, address extension free per entry (it must be 0), no optimisation */
#define DG_XCP_DAQ_PROPERTIES 0x11U
/* GET_DAQ_RESOLUTION_INFO: TIMESTAMP_MODE unit 1 us (3 << 4), not fixed (a list chooses), 4 bytes */
#define DG_XCP_TIMESTAMP_MODE 0x34U
/* GET_DAQ_EVENT_INFO: DAQ direction (bit 2), consistency on ODT level (bits 6-7 zero) */
#define DG_XCP_EVENT_PROPERTIES 0x04U
#define DG_XCP_EVENT_UNIT_1US 3U

/* --- pools ------------------------------------------------------------------------------------------ */

void dg_xcp_daq_free(dg_xcp_t *x)
{
    (void)memset(x->daq, 0, sizeof(x->daq));
    (void)memset(x->odt, 0, sizeof(x->odt));
    (void)memset(x->entry, 0, sizeof(x->entry));
    x->daq_state = 0U;
    x->n_daq = 0U;
    x->n_odt = 0U;
    x->n_entry = 0U;
    x->ptr_valid = 0U;
}

void dg_xcp_daq_stop(dg_xcp_t *x)
{
    uint32_t i;
    for (i = 0U; i < DG_XCP_DAQ_LISTS; i++) {
        x->daq[i].running = 0U;
        x->daq[i].selected = 0U;
    }
}

uint32_t dg_xcp_daq_running(const dg_xcp_t *x)
{
    uint32_t i;
    uint32_t on = 0U;
    for (i = 0U; i < x->n_daq; i++) {
        if (x->daq[i].running != 0U) {
            on = 1U;
        }
    }
    return on;
}

/* The payload bytes an ODT (absolute number) may carry, in list l. */
static uint32_t odt_room(const dg_xcp_t *x, uint32_t l, uint32_t abs_odt, uint32_t mode)
{
    uint32_t room = DG_XCP_ODT_PAYLOAD;
    if ((abs_odt == x->daq[l].first_odt) && ((mode & DG_XCP_DAQ_MODE_TIMESTAMP) != 0U)) {
        room -= DG_XCP_TS_BYTES;
    }
    return room;
}

/* The payload bytes an ODT's entries take (at most 7 entries of at most 7 bytes). */
static uint32_t odt_bytes(const dg_xcp_t *x, uint32_t abs_odt)
{
    const dg_xcp_odt_t *o = &x->odt[abs_odt];
    uint32_t sum = 0U;
    uint32_t i;
    for (i = 0U; i < o->count; i++) {
        sum += x->entry[(uint32_t)o->first + i].size;
    }
    return sum;
}

/* --- the commands ------------------------------------------------------------------------------------- */

/* The minimum length of each DAQ command (0: not a DAQ command of this slave), and whether it needs
 * the DAQ resource unlocked. */
static uint32_t daq_min_len(uint8_t cmd, uint32_t *protect)
{
    uint32_t n;
    *protect = 1U;
    switch (cmd) {
    case DG_XCP_CMD_GET_DAQ_PROCESSOR_INFO:
    case DG_XCP_CMD_GET_DAQ_RESOLUTION_INFO:
        *protect = 0U;
        n = 1U;
        break;
    case DG_XCP_CMD_GET_DAQ_EVENT_INFO:
        *protect = 0U;
        n = 4U;
        break;
    case DG_XCP_CMD_FREE_DAQ:
        n = 1U;
        break;
    case DG_XCP_CMD_START_STOP_SYNCH:
        n = 2U;
        break;
    case DG_XCP_CMD_ALLOC_DAQ:
    case DG_XCP_CMD_START_STOP_DAQ_LIST:
        n = 4U;
        break;
    case DG_XCP_CMD_ALLOC_ODT:
        n = 5U;
        break;
    case DG_XCP_CMD_ALLOC_ODT_ENTRY:
    case DG_XCP_CMD_SET_DAQ_PTR:
        n = 6U;
        break;
    case DG_XCP_CMD_WRITE_DAQ:
    case DG_XCP_CMD_SET_DAQ_LIST_MODE:
        n = 8U;
        break;
    default:
        n = 0U;
        break;
    }
    return n;
}

static uint32_t cmd_processor_info(dg_xcp_t *x, uint8_t *resp)
{
    resp[1] = (uint8_t)DG_XCP_DAQ_PROPERTIES;
    xcp_put16(&resp[2], DG_XCP_DAQ_LISTS); /* MAX_DAQ: the lists the pool can hold */
    xcp_put16(&resp[4], DG_XCP_EVENTS);    /* MAX_EVENT_CHANNEL */
    resp[6] = 0U;                          /* MIN_DAQ: no predefined list */
    resp[7] = 0U;                          /* DAQ_KEY_BYTE */
    return xcp_positive(x, resp, 8U);
}

static uint32_t cmd_resolution_info(dg_xcp_t *x, uint8_t *resp)
{
    resp[1] = 1U;                                /* granularity of an entry: bytes */
    resp[2] = (uint8_t)DG_XCP_ODT_PAYLOAD;       /* largest entry */
    resp[3] = 1U;
    resp[4] = 0U;                                /* no STIM */
    resp[5] = (uint8_t)DG_XCP_TIMESTAMP_MODE;
    xcp_put16(&resp[6], 1U);                     /* ticks per unit */
    return xcp_positive(x, resp, 8U);
}

/* GET_DAQ_EVENT_INFO 0: the control step, not periodic (cycle 0: it follows the crank); its name
 * to be read by UPLOAD from the MTA. */
static uint32_t cmd_event_info(dg_xcp_t *x, const uint8_t *d, uint8_t *resp)
{
    static const uint8_t event_name[] = { 'c', 'o', 'n', 't', 'r', 'o', 'l', ' ', 's', 't', 'e', 'p' };
    if (xcp_get16(&d[2]) >= DG_XCP_EVENTS) {
        return dg_xcp_refuse(x, DG_XCP_ERR_OUT_OF_RANGE, resp);
    }
    x->txt = event_name;
    x->txt_len = (uint16_t)sizeof(event_name);
    x->txt_pos = 0U;
    resp[1] = (uint8_t)DG_XCP_EVENT_PROPERTIES;
    resp[2] = (uint8_t)DG_XCP_DAQ_LISTS;      /* MAX_DAQ_LIST on this event */
    resp[3] = (uint8_t)sizeof(event_name);
    resp[4] = 0U;                             /* TIME_CYCLE */
    resp[5] = (uint8_t)DG_XCP_EVENT_UNIT_1US;
    resp[6] = 0U;                             /* priority */
    return xcp_positive(x, resp, 7U);
}

static uint32_t cmd_alloc_daq(dg_xcp_t *x, const uint8_t *d, uint8_t *resp)
{
    const uint32_t count = xcp_get16(&d[2]);
    if (x->daq_state != 0U) {
        return dg_xcp_refuse(x, DG_XCP_ERR_SEQUENCE, resp); /* only right after FREE_DAQ */
    }
    if (count > DG_XCP_DAQ_LISTS) {
        return dg_xcp_refuse(x, DG_XCP_ERR_MEMORY_OVERFLOW, resp);
    }
    x->n_daq = (uint8_t)count;
    x->daq_state = 1U;
    return xcp_positive(x, resp, 1U);
}

static uint32_t cmd_alloc_odt(dg_xcp_t *x, const uint8_t *d, uint8_t *resp)
{
    const uint32_t l = xcp_get16(&d[2]);
    const uint32_t count = d[4];
    dg_xcp_daq_t *q;
    uint32_t i;
    if ((x->daq_state != 1U) && (x->daq_state != 2U)) {
        return dg_xcp_refuse(x, DG_XCP_ERR_SEQUENCE, resp);
    }
    if (l >= x->n_daq) {
        return dg_xcp_refuse(x, DG_XCP_ERR_OUT_OF_RANGE, resp);
    }
    q = &x->daq[l];
    if (q->n_odt != 0U) {
        return dg_xcp_refuse(x, DG_XCP_ERR_SEQUENCE, resp); /* each list once */
    }
    if (count > ((uint32_t)DG_XCP_ODTS - x->n_odt)) {
        return dg_xcp_refuse(x, DG_XCP_ERR_MEMORY_OVERFLOW, resp);
    }
    q->first_odt = x->n_odt;
    q->n_odt = (uint8_t)count;
    for (i = 0U; i < count; i++) {
        x->odt[(uint32_t)x->n_odt + i].first = x->n_entry;
        x->odt[(uint32_t)x->n_odt + i].count = 0U;
    }
    x->n_odt = (uint8_t)(x->n_odt + count);
    x->daq_state = 2U;
    return xcp_positive(x, resp, 1U);
}

static uint32_t cmd_alloc_odt_entry(dg_xcp_t *x, const uint8_t *d, uint8_t *resp)
{
    const uint32_t l = xcp_get16(&d[2]);
    const uint32_t rel = d[4];
    const uint32_t count = d[5];
    dg_xcp_odt_t *o;
    uint32_t i;
    if ((x->daq_state != 2U) && (x->daq_state != 3U)) {
        return dg_xcp_refuse(x, DG_XCP_ERR_SEQUENCE, resp);
    }
    if ((l >= x->n_daq) || (rel >= x->daq[l].n_odt) || (count > DG_XCP_ODT_ENTRIES_MAX)) {
        return dg_xcp_refuse(x, DG_XCP_ERR_OUT_OF_RANGE, resp);
    }
    o = &x->odt[(uint32_t)x->daq[l].first_odt + rel];
    if (o->count != 0U) {
        return dg_xcp_refuse(x, DG_XCP_ERR_SEQUENCE, resp); /* each ODT once */
    }
    if (count > ((uint32_t)DG_XCP_ENTRIES - x->n_entry)) {
        return dg_xcp_refuse(x, DG_XCP_ERR_MEMORY_OVERFLOW, resp);
    }
    o->first = x->n_entry;
    o->count = (uint8_t)count;
    for (i = 0U; i < count; i++) {
        x->entry[(uint32_t)x->n_entry + i].ptr = NULL;
        x->entry[(uint32_t)x->n_entry + i].addr = 0U;
        x->entry[(uint32_t)x->n_entry + i].size = 0U;
    }
    x->n_entry = (uint8_t)(x->n_entry + count);
    x->daq_state = 3U;
    return xcp_positive(x, resp, 1U);
}

static uint32_t cmd_set_daq_ptr(dg_xcp_t *x, const uint8_t *d, uint8_t *resp)
{
    const uint32_t l = xcp_get16(&d[2]);
    const uint32_t rel = d[4];
    const uint32_t idx = d[5];
    uint32_t abs_odt;
    if ((l >= x->n_daq) || (rel >= x->daq[l].n_odt)) {
        return dg_xcp_refuse(x, DG_XCP_ERR_OUT_OF_RANGE, resp);
    }
    abs_odt = (uint32_t)x->daq[l].first_odt + rel;
    if (idx >= x->odt[abs_odt].count) {
        return dg_xcp_refuse(x, DG_XCP_ERR_OUT_OF_RANGE, resp);
    }
    if (x->daq[l].running != 0U) {
        return dg_xcp_refuse(x, DG_XCP_ERR_DAQ_ACTIVE, resp);
    }
    x->ptr_valid = 1U;
    x->ptr_daq = (uint8_t)l;
    x->ptr_odt = (uint8_t)abs_odt;
    x->ptr_entry = (uint8_t)((uint32_t)x->odt[abs_odt].first + idx);
    return xcp_positive(x, resp, 1U);
}

/* WRITE_DAQ bit_offset size ext addr: the entry at the DAQ pointer, which moves to the next. */
static uint32_t cmd_write_daq(dg_xcp_t *x, const uint8_t *d, uint8_t *resp)
{
    const uint32_t size = d[2];
    const uint32_t addr = xcp_get32(&d[4]);
    const dg_xcp_odt_t *o;
    int32_t k;
    uint32_t e;
    if (x->ptr_valid == 0U) {
        return dg_xcp_refuse(x, DG_XCP_ERR_SEQUENCE, resp); /* no SET_DAQ_PTR since the allocation */
    }
    o = &x->odt[x->ptr_odt];
    e = x->ptr_entry;
    if ((e >= ((uint32_t)o->first + o->count)) || (d[1] != DG_XCP_BIT_OFFSET_NONE) || (size == 0U) ||
        (size > DG_XCP_ODT_PAYLOAD) || (d[3] != 0U)) {
        return dg_xcp_refuse(x, DG_XCP_ERR_OUT_OF_RANGE, resp); /* past the ODT, a bit, a size, an extension */
    }
    if (x->daq[x->ptr_daq].running != 0U) {
        return dg_xcp_refuse(x, DG_XCP_ERR_DAQ_ACTIVE, resp);
    }
    k = dg_xcp_seg_find(x, addr, size, (uint8_t)DG_XCP_SEG_READ);
    if (k < 0) {
        return dg_xcp_refuse(x, DG_XCP_ERR_ACCESS_DENIED, resp);
    }
    if (((odt_bytes(x, x->ptr_odt) - x->entry[e].size) + size) >
        odt_room(x, x->ptr_daq, x->ptr_odt, x->daq[x->ptr_daq].mode)) {
        return dg_xcp_refuse(x, DG_XCP_ERR_DAQ_CONFIG, resp); /* the ODT's packet would overflow */
    }
    x->entry[e].ptr = &x->cfg->segs[k].ptr[addr - x->cfg->segs[k].addr];
    x->entry[e].addr = addr;
    x->entry[e].size = (uint8_t)size;
    x->ptr_entry = (uint8_t)(e + 1U);
    return xcp_positive(x, resp, 1U);
}

/* SET_DAQ_LIST_MODE mode list event prescaler priority (the priority is not used). */
static uint32_t cmd_set_list_mode(dg_xcp_t *x, const uint8_t *d, uint8_t *resp)
{
    const uint32_t mode = d[1];
    const uint32_t l = xcp_get16(&d[2]);
    if ((l >= x->n_daq) || (xcp_get16(&d[4]) >= DG_XCP_EVENTS) || (d[6] != 1U) ||
        ((mode & ~(uint32_t)DG_XCP_DAQ_MODE_TIMESTAMP) != 0U)) {
        return dg_xcp_refuse(x, DG_XCP_ERR_OUT_OF_RANGE, resp); /* list, event, prescaler, STIM/PID_OFF/... */
    }
    if (x->daq[l].running != 0U) {
        return dg_xcp_refuse(x, DG_XCP_ERR_DAQ_ACTIVE, resp);
    }
    if ((x->daq[l].n_odt != 0U) &&
        (odt_bytes(x, x->daq[l].first_odt) > odt_room(x, l, x->daq[l].first_odt, mode))) {
        return dg_xcp_refuse(x, DG_XCP_ERR_DAQ_CONFIG, resp); /* no room for the timestamp */
    }
    x->daq[l].mode = (uint8_t)mode;
    return xcp_positive(x, resp, 1U);
}

/* START_STOP_DAQ_LIST mode list: 0 stop, 1 start, 2 select; FIRST_PID in the response. */
static uint32_t cmd_start_stop_list(dg_xcp_t *x, const uint8_t *d, uint8_t *resp)
{
    const uint32_t mode = d[1];
    const uint32_t l = xcp_get16(&d[2]);
    dg_xcp_daq_t *q;
    if ((mode > 2U) || (l >= x->n_daq)) {
        return dg_xcp_refuse(x, DG_XCP_ERR_OUT_OF_RANGE, resp);
    }
    q = &x->daq[l];
    if ((mode != 0U) && (q->n_odt == 0U)) {
        return dg_xcp_refuse(x, DG_XCP_ERR_DAQ_CONFIG, resp); /* nothing to send */
    }
    if (mode == 0U) {
        q->running = 0U;
        q->selected = 0U;
    } else if (mode == 1U) {
        q->running = 1U;
    } else {
        q->selected = 1U;
    }
    resp[1] = q->first_odt;
    return xcp_positive(x, resp, 2U);
}

/* START_STOP_SYNCH mode: 0 stop all, 1 start the selected, 2 stop the selected; selections cleared. */
static uint32_t cmd_start_stop_synch(dg_xcp_t *x, const uint8_t *d, uint8_t *resp)
{
    const uint32_t mode = d[1];
    uint32_t i;
    if (mode > 2U) {
        return dg_xcp_refuse(x, DG_XCP_ERR_OUT_OF_RANGE, resp);
    }
    for (i = 0U; i < x->n_daq; i++) {
        dg_xcp_daq_t *q = &x->daq[i];
        if (mode == 0U) {
            q->running = 0U;
        } else if (q->selected != 0U) {
            q->running = (uint8_t)((mode == 1U) ? 1U : 0U);
        } else {
            /* not selected: as it is */
        }
        q->selected = 0U;
    }
    return xcp_positive(x, resp, 1U);
}

uint32_t dg_xcp_daq_cmd(dg_xcp_t *x, const uint8_t *d, uint32_t len, uint8_t *resp)
{
    uint32_t protect;
    const uint32_t need = daq_min_len(d[0], &protect);
    uint32_t n;
    if (need == 0U) {
        return dg_xcp_refuse(x, DG_XCP_ERR_CMD_UNKNOWN, resp);
    }
    if (len < need) {
        return dg_xcp_refuse(x, DG_XCP_ERR_CMD_SYNTAX, resp);
    }
    if ((protect != 0U) && ((x->locked & DG_XCP_RES_DAQ) != 0U)) {
        return dg_xcp_refuse(x, DG_XCP_ERR_ACCESS_LOCKED, resp);
    }
    switch (d[0]) {
    case DG_XCP_CMD_GET_DAQ_PROCESSOR_INFO:
        n = cmd_processor_info(x, resp);
        break;
    case DG_XCP_CMD_GET_DAQ_RESOLUTION_INFO:
        n = cmd_resolution_info(x, resp);
        break;
    case DG_XCP_CMD_GET_DAQ_EVENT_INFO:
        n = cmd_event_info(x, d, resp);
        break;
    case DG_XCP_CMD_FREE_DAQ:
        dg_xcp_daq_free(x);
        n = xcp_positive(x, resp, 1U);
        break;
    case DG_XCP_CMD_ALLOC_DAQ:
        n = cmd_alloc_daq(x, d, resp);
        break;
    case DG_XCP_CMD_ALLOC_ODT:
        n = cmd_alloc_odt(x, d, resp);
        break;
    case DG_XCP_CMD_ALLOC_ODT_ENTRY:
        n = cmd_alloc_odt_entry(x, d, resp);
        break;
    case DG_XCP_CMD_SET_DAQ_PTR:
        n = cmd_set_daq_ptr(x, d, resp);
        break;
    case DG_XCP_CMD_WRITE_DAQ:
        n = cmd_write_daq(x, d, resp);
        break;
    case DG_XCP_CMD_SET_DAQ_LIST_MODE:
        n = cmd_set_list_mode(x, d, resp);
        break;
    case DG_XCP_CMD_START_STOP_DAQ_LIST:
        n = cmd_start_stop_list(x, d, resp);
        break;
    default:
        n = cmd_start_stop_synch(x, d, resp);
        break;
    }
    return n;
}

/* --- the event ---------------------------------------------------------------------------------------- */

/* One ODT's packet into p: PID (the absolute ODT number), the timestamp in a timestamped list's first
 * ODT, the entries' bytes (an entry not written yet adds none). Returns its length (<= MAX_DTO:
 * WRITE_DAQ and SET_DAQ_LIST_MODE keep the entries within odt_room). */
static uint32_t odt_packet(const dg_xcp_t *x, const dg_xcp_daq_t *q, uint32_t abs_odt, uint32_t now_us, uint8_t *p)
{
    const dg_xcp_odt_t *o = &x->odt[abs_odt];
    uint32_t k = 1U;
    uint32_t i;
    p[0] = (uint8_t)abs_odt;
    if ((abs_odt == q->first_odt) && ((q->mode & DG_XCP_DAQ_MODE_TIMESTAMP) != 0U)) {
        xcp_put32(&p[1], now_us);
        k += DG_XCP_TS_BYTES;
    }
    for (i = 0U; i < o->count; i++) {
        const dg_xcp_entry_t *e = &x->entry[(uint32_t)o->first + i];
        if ((e->ptr != NULL) && ((k + e->size) <= DG_XCP_MAX_DTO)) {
            (void)memcpy(&p[k], e->ptr, e->size);
            k += e->size;
        }
    }
    return k;
}

uint32_t dg_xcp_event(dg_xcp_t *x, uint8_t ch, uint32_t now_us, uint8_t dto[][DG_XCP_MAX_DTO], uint8_t *dto_len,
                      uint32_t max_dto)
{
    uint32_t n = 0U;
    uint32_t l;
    if ((x->connected == 0U) || (ch >= DG_XCP_EVENTS) || (dto == NULL) || (dto_len == NULL)) {
        return 0U;
    }
    for (l = 0U; l < x->n_daq; l++) {
        const dg_xcp_daq_t *q = &x->daq[l];
        if (q->running != 0U) {
            if (q->n_odt > (max_dto - n)) {
                xcp_add(&x->daq_overruns, q->n_odt); /* the whole list, not a part of its sample */
            } else {
                uint32_t j;
                for (j = 0U; j < q->n_odt; j++) {
                    dto_len[n] = (uint8_t)odt_packet(x, q, (uint32_t)q->first_odt + j, now_us, dto[n]);
                    n++;
                }
                xcp_add(&x->daq_sent, q->n_odt);
            }
        }
    }
    return n;
}
