/* dieselgov fuzz target: the XCP slave (dg_xcp.h) under the fuzzer (see dg_fuzz.c, opcode 15).
 *
 * A slave of its own, reset (and connected) for every input, over a static buffer: guard bytes, a calibration
 * segment (read and write) holding objects of every element size with padding between them and a
 * read-only object, guard bytes, a measurement segment (read only), guard bytes; and a readable
 * segment ending at 2^32 (an address arithmetic that wraps would show there). The XCP event reads
 * a sub-operation and its arguments from the input:
 *
 *   0..3   a raw command packet: 0..9 bytes as they come (9: longer than MAX_CTO)
 *   4, 5   a packet with one of the slave's command codes, 1..8 bytes, the rest as they come
 *   6      GET_SEED and UNLOCK with the right key (dg_xcp_key) for CAL_PAG or DAQ
 *   7      SET_MTA to an interesting address (a segment's edges, an object's, 2^32 - 1) moved by -128..127
 *   8      dg_xcp_commit
 *   9      dg_xcp_event on channel 0..2 with room for 0..16 packets
 *   10     CONNECT;  15 DISCONNECT
 *   11     DOWNLOAD of 1..6 bytes at the MTA
 *   12     a block: DOWNLOAD of 7..66 bytes and its DOWNLOAD_NEXTs (one may be dropped)
 *   13     a DAQ set-up: FREE_DAQ, 1..2 lists of 1..3 ODTs of 1..3 entries at interesting addresses,
 *          timestamps or not, started
 *   14     the clock (now_us) moved
 *
 * Every packet goes to dg_xcp_rx in a heap buffer of exactly its length, the response into a buffer
 * of exactly MAX_CTO bytes, the DAQ packets into arrays of exactly the room given (ASan catches any
 * access past them). After every operation: the guard bytes, the read-only object, the padding and
 * the measurement segment are as they were set; every writable element is within its range; the
 * response is at most MAX_CTO bytes, starts with FF or FE, and nothing but CONNECT is answered while
 * disconnected; each response is counted once in the slave's counters (positive responses, and each
 * refusal under its code); the stage's indices are within the stage; a DAQ packet is 1..8 bytes
 * with the PID of an allocated ODT.
 */
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "dg_fuzz.h"
#include "dg_xcp.h"

#define FX_GUARD 16U
#define FX_GUARD_BYTE 0xA5U
#define FX_CAL 0x40000000UL
#define FX_CAL_SIZE 128U
#define FX_MEAS 0x40001000UL
#define FX_MEAS_SIZE 32U
#define FX_TOP 0xFFFFFFF0UL
#define FX_TOP_SIZE 16U
#define FX_RO_BYTE 0x33U
#define FX_PAD_BYTE 0x77U
/* the buffer: guard | cal | guard | meas | guard | top | guard */
#define FX_OFF_CAL FX_GUARD
#define FX_OFF_MEAS (FX_OFF_CAL + FX_CAL_SIZE + FX_GUARD)
#define FX_OFF_TOP (FX_OFF_MEAS + FX_MEAS_SIZE + FX_GUARD)
#define FX_BYTES (FX_OFF_TOP + FX_TOP_SIZE + FX_GUARD)

static uint8_t fx_mem[FX_BYTES];
static uint8_t fx_image[FX_BYTES];  /* what fx_mem holds outside the writable objects */
static uint8_t fx_writable[FX_BYTES];  /* 1: a byte of a writable object */
static dg_xcp_t fx;
static uint32_t fx_now;
static uint8_t fx_resp[DG_XCP_MAX_CTO];
static unsigned long long fx_ok;     /* responses seen by the harness: positive */
static unsigned long long fx_err[256];  /* and by error code */

unsigned long long st_xcp_frames;
unsigned long long st_xcp_positive;
unsigned long long st_xcp_refused;
unsigned long long st_xcp_commits;
unsigned long long st_xcp_dtos;

static const dg_xcp_seg_t fx_segs[3] = {
    { FX_CAL, FX_CAL_SIZE, &fx_mem[FX_OFF_CAL], DG_XCP_SEG_READ | DG_XCP_SEG_WRITE },
    { FX_MEAS, FX_MEAS_SIZE, &fx_mem[FX_OFF_MEAS], DG_XCP_SEG_READ },
    { FX_TOP, FX_TOP_SIZE, &fx_mem[FX_OFF_TOP], DG_XCP_SEG_READ },
};

/* offset in cal, count, element size, signed, writable, min, max */
static const dg_xcp_obj_t fx_objs[] = {
    { FX_CAL + 0x00U, 4U, 2U, 1U, 1U, -1000, 1000 },              /* int16[4] */
    { FX_CAL + 0x08U, 2U, 4U, 0U, 1U, 0, 100000 },                /* uint32[2], 4 bytes of padding */
    { FX_CAL + 0x14U, 4U, 1U, 0U, 0U, 0, 255 },                   /* uint8[4] read-only */
    { FX_CAL + 0x18U, 1U, 8U, 1U, 1U, -(1LL << 40), 1LL << 40 },  /* int64 */
    { FX_CAL + 0x20U, 1U, 8U, 0U, 1U, 0, INT64_MAX },             /* uint64 */
    { FX_CAL + 0x28U, 8U, 4U, 1U, 1U, -5, 5 },                    /* int32[8] */
    { FX_CAL + 0x48U, 4U, 1U, 1U, 1U, -3, 3 },                    /* int8[4], 4 bytes of padding */
    { FX_CAL + 0x50U, 40U, 1U, 0U, 1U, 0, 200 },                  /* uint8[40], 8 bytes of padding */
};
#define FX_N_OBJS (sizeof(fx_objs) / sizeof(fx_objs[0]))

static const dg_xcp_cfg_t fx_cfg = { fx_segs, 3U, fx_objs, (uint16_t)FX_N_OBJS, "dieselgov_fuzz" };

static const uint8_t fx_codes[] = {
    DG_XCP_CMD_CONNECT, DG_XCP_CMD_DISCONNECT, DG_XCP_CMD_GET_STATUS, DG_XCP_CMD_SYNCH, DG_XCP_CMD_GET_COMM_MODE_INFO,
    DG_XCP_CMD_GET_ID, DG_XCP_CMD_GET_SEED, DG_XCP_CMD_UNLOCK, DG_XCP_CMD_SET_MTA, DG_XCP_CMD_UPLOAD,
    DG_XCP_CMD_SHORT_UPLOAD, DG_XCP_CMD_DOWNLOAD, DG_XCP_CMD_DOWNLOAD_NEXT, DG_XCP_CMD_SET_DAQ_PTR,
    DG_XCP_CMD_WRITE_DAQ, DG_XCP_CMD_SET_DAQ_LIST_MODE, DG_XCP_CMD_START_STOP_DAQ_LIST, DG_XCP_CMD_START_STOP_SYNCH,
    DG_XCP_CMD_GET_DAQ_PROCESSOR_INFO, DG_XCP_CMD_GET_DAQ_RESOLUTION_INFO, DG_XCP_CMD_GET_DAQ_EVENT_INFO,
    DG_XCP_CMD_FREE_DAQ, DG_XCP_CMD_ALLOC_DAQ, DG_XCP_CMD_ALLOC_ODT, DG_XCP_CMD_ALLOC_ODT_ENTRY,
};

static const uint32_t fx_addrs[] = {
    FX_CAL, FX_CAL + 0x08U, FX_CAL + 0x10U, FX_CAL + 0x14U, FX_CAL + 0x18U, FX_CAL + 0x20U, FX_CAL + 0x28U,
    FX_CAL + 0x48U, FX_CAL + 0x50U, FX_CAL + FX_CAL_SIZE, FX_MEAS, FX_MEAS + FX_MEAS_SIZE, FX_TOP, 0xFFFFFFFFUL, 0U,
};

/* --- the invariants ------------------------------------------------------------------------------- */

static uint32_t fx_get_le(const uint8_t *p, uint32_t n, uint64_t *v)
{
    uint64_t u = 0U;
    uint32_t i;
    for (i = n; i > 0U; i--) {
        u = (u << 8) | p[i - 1U];
    }
    *v = u;
    return n;
}

static void fx_check_memory(void)
{
    uint32_t i;
    for (i = 0U; i < FX_BYTES; i++) {
        if ((fx_writable[i] == 0U) && (fx_mem[i] != fx_image[i])) {
            fz_fail("XCP: a byte outside the writable objects changed (guard, read-only, padding, read-only segment)",
                    i, fx_mem[i]);
        }
    }
    for (i = 0U; i < FX_N_OBJS; i++) {
        const dg_xcp_obj_t *o = &fx_objs[i];
        uint32_t k;
        if (o->writable == 0U) {
            continue;
        }
        for (k = 0U; k < o->count; k++) {
            uint64_t u;
            const uint32_t at = FX_OFF_CAL + (o->addr - FX_CAL) + k * o->elem_size;
            (void)fx_get_le(&fx_mem[at], o->elem_size, &u);
            if (o->is_signed != 0U) {
                int64_t v;
                if (o->elem_size < 8U) {
                    const uint64_t sign = (uint64_t)1U << (8U * o->elem_size - 1U);
                    u = (u ^ sign) - sign;
                }
                v = (int64_t)u;
                if ((v < o->min) || (v > o->max)) {
                    fz_fail("XCP: a signed calibration value outside its range", o->addr + k * o->elem_size,
                            (unsigned long)u);
                }
            } else if ((u < (uint64_t)o->min) || (u > (uint64_t)o->max)) {
                fz_fail("XCP: an unsigned calibration value outside its range", o->addr + k * o->elem_size,
                        (unsigned long)u);
            }
        }
    }
}

static void fx_check_state(void)
{
    const unsigned long long refused = fx.cmd_unknown + fx.cmd_syntax + fx.out_of_range + fx.write_protected +
                                       fx.access_denied + fx.access_locked + fx.sequence + fx.daq_config +
                                       fx.daq_active + fx.memory_overflow + fx.synch + fx.key_delayed;
    unsigned long long seen = 0U;
    uint32_t c;
    for (c = 0U; c < 256U; c++) {
        seen += fx_err[c];
    }
    if ((fx.st_chk > fx.st_len) || (fx.st_len > DG_XCP_STAGE_MAX) || (fx.n_runs > DG_XCP_STAGE_RUNS)) {
        fz_fail("XCP: stage indices", fx.st_len, fx.st_chk);
    }
    if ((fx.positive != fx_ok) || (refused != seen) || (fx.access_locked != fx_err[DG_XCP_ERR_ACCESS_LOCKED]) ||
        (fx.out_of_range != fx_err[DG_XCP_ERR_OUT_OF_RANGE]) || (fx.access_denied != fx_err[DG_XCP_ERR_ACCESS_DENIED]) ||
        (fx.sequence != fx_err[DG_XCP_ERR_SEQUENCE]) || (fx.write_protected != fx_err[DG_XCP_ERR_WRITE_PROTECTED]) ||
        (fx.synch != fx_err[DG_XCP_ERR_CMD_SYNCH]) ||
        (fx.key_delayed != fx_err[DG_XCP_ERR_RESOURCE_TEMPORARY_NOT_ACCESSIBLE])) {
        fz_fail("XCP: a response not counted once under its code", fx.positive, (unsigned long)fx_ok);
    }
    if ((fx.n_daq > DG_XCP_DAQ_LISTS) || (fx.n_odt > DG_XCP_ODTS) || (fx.n_entry > DG_XCP_ENTRIES)) {
        fz_fail("XCP: DAQ pools", fx.n_odt, fx.n_entry);
    }
    fx_check_memory();
}

/* --- packets -------------------------------------------------------------------------------------- */

/* One packet through dg_xcp_rx (in a heap buffer of exactly len bytes); the response's length. */
static uint32_t fx_rx(const uint8_t *data, uint32_t len)
{
    uint8_t *buf = (uint8_t *)malloc((len != 0U) ? len : 1U);
    const uint8_t was = fx.connected;
    uint32_t n;
    if (buf == NULL) {
        abort();
    }
    if (len != 0U) {
        (void)memcpy(buf, data, len);
    }
    (void)memset(fx_resp, 0xA5, sizeof(fx_resp));
    n = dg_xcp_rx(&fx, buf, len, fx_now, fx_resp);
    free(buf);
    st_xcp_frames++;
    if (n > DG_XCP_MAX_CTO) {
        fz_fail("XCP: response longer than MAX_CTO", n, len);
    }
    if ((n != 0U) && (fx_resp[0] == DG_XCP_PID_RES)) {
        fx_ok++;
        st_xcp_positive++;
    } else if ((n >= 2U) && (fx_resp[0] == DG_XCP_PID_ERR)) {
        fx_err[fx_resp[1]]++;
        st_xcp_refused++;
    } else if (n != 0U) {
        fz_fail("XCP: response neither FF nor FE", fx_resp[0], n);
    } else {
        /* no response: before CONNECT, or within a block */
    }
    if ((was == 0U) && (n != 0U) && ((len == 0U) || (data[0] != DG_XCP_CMD_CONNECT))) {
        fz_fail("XCP: answered while disconnected", (len != 0U) ? data[0] : 0U, n);
    }
    fx_check_state();
    return n;
}

static uint32_t fx_rx2(uint8_t a, uint8_t b)
{
    const uint8_t d[2] = { a, b };
    return fx_rx(d, 2U);
}

static void fx_put32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    p[2] = (uint8_t)(v >> 16);
    p[3] = (uint8_t)(v >> 24);
}

static void fx_unlock(uint8_t res)
{
    const uint8_t seed_req[3] = { DG_XCP_CMD_GET_SEED, 0U, res };
    uint8_t un[6];
    if ((fx_rx(seed_req, 3U) == 6U) && (fx_resp[0] == DG_XCP_PID_RES) && (fx_resp[1] == 4U)) {
        uint8_t seed[4];
        (void)memcpy(seed, &fx_resp[2], 4U);
        un[0] = DG_XCP_CMD_UNLOCK;
        un[1] = 4U;
        if (dg_xcp_key(seed, 4U, res, &un[2]) != 4U) {
            fz_fail("XCP: dg_xcp_key", 0U, 0U);
        }
        (void)fx_rx(un, 6U);
        if ((fx_resp[0] != DG_XCP_PID_RES) || ((fx.locked & res) != 0U)) {
            fz_fail("XCP: the right key did not unlock", res, fx.locked);
        }
    }
}

static void fx_set_mta(uint32_t addr)
{
    uint8_t d[8] = { DG_XCP_CMD_SET_MTA, 0U, 0U, 0U, 0U, 0U, 0U, 0U };
    fx_put32(&d[4], addr);
    (void)fx_rx(d, 8U);
}

static void fx_event(uint8_t ch, uint32_t room)
{
    uint8_t (*dto)[DG_XCP_MAX_DTO] = malloc((room != 0U) ? (room * DG_XCP_MAX_DTO) : 1U);
    uint8_t *len = (uint8_t *)malloc((room != 0U) ? room : 1U);
    uint32_t n;
    uint32_t i;
    if ((dto == NULL) || (len == NULL)) {
        abort();
    }
    n = dg_xcp_event(&fx, ch, fx_now, dto, len, room);
    if (n > room) {
        fz_fail("XCP: more DAQ packets than room", n, room);
    }
    for (i = 0U; i < n; i++) {
        if ((len[i] == 0U) || (len[i] > DG_XCP_MAX_DTO) || (dto[i][0] >= fx.n_odt)) {
            fz_fail("XCP: DAQ packet length or PID", len[i], dto[i][0]);
        }
    }
    if ((n != 0U) && ((fx.connected == 0U) || (ch != 0U))) {
        fz_fail("XCP: DAQ packets while disconnected or on another channel", n, ch);
    }
    st_xcp_dtos += n;
    free(dto);
    free(len);
    fx_check_state();
}

/* a DOWNLOAD of n (7..66) bytes from the input as a block; one DOWNLOAD_NEXT skipped when skip < frames */
static void fx_block(fz_reader_t *r, uint32_t n, uint32_t skip)
{
    uint8_t data[66];
    uint8_t d[8];
    uint32_t i;
    uint32_t f = 0U;
    for (i = 0U; i < n; i++) {
        data[i] = rd8(r);
    }
    d[0] = DG_XCP_CMD_DOWNLOAD;
    d[1] = (uint8_t)n;
    (void)memcpy(&d[2], data, 6U);
    (void)fx_rx(d, 8U);
    for (i = 6U; i < n; i += 6U) {
        const uint32_t k = ((n - i) < 6U) ? (n - i) : 6U;
        f++;
        if (f == skip) {
            continue;
        }
        d[0] = DG_XCP_CMD_DOWNLOAD_NEXT;
        d[1] = (uint8_t)(n - i);
        (void)memcpy(&d[2], &data[i], k);
        (void)fx_rx(d, 2U + k);
    }
}

static void fx_daq_setup(fz_reader_t *r)
{
    const uint32_t lists = 1U + (uint32_t)(rd8(r) % 2U);
    uint8_t odts[2];
    uint8_t d[8];
    uint32_t l;
    uint32_t j;
    uint32_t e;
    (void)fx_rx2(DG_XCP_CMD_FREE_DAQ, 0U);
    d[0] = DG_XCP_CMD_ALLOC_DAQ;
    d[1] = 0U;
    d[2] = (uint8_t)lists;
    d[3] = 0U;
    (void)fx_rx(d, 4U);
    for (l = 0U; l < lists; l++) {
        odts[l] = (uint8_t)(1U + (rd8(r) % 3U));
        d[0] = DG_XCP_CMD_ALLOC_ODT;
        d[2] = (uint8_t)l;
        d[4] = odts[l];
        (void)fx_rx(d, 5U);
    }
    for (l = 0U; l < lists; l++) {
        for (j = 0U; j < odts[l]; j++) {
            d[0] = DG_XCP_CMD_ALLOC_ODT_ENTRY;
            d[2] = (uint8_t)l;
            d[4] = (uint8_t)j;
            d[5] = (uint8_t)(1U + (rd8(r) % 3U));
            (void)fx_rx(d, 6U);
            d[0] = DG_XCP_CMD_SET_DAQ_PTR;
            d[5] = 0U;
            (void)fx_rx(d, 6U);
            for (e = 0U; e < 3U; e++) {
                const uint8_t a = rd8(r);
                d[0] = DG_XCP_CMD_WRITE_DAQ;
                d[1] = 0xFFU;
                d[2] = (uint8_t)(1U + (rd8(r) % 4U));
                d[3] = 0U;
                fx_put32(&d[4], fx_addrs[a % (sizeof(fx_addrs) / sizeof(fx_addrs[0]))] + (a >> 4));
                (void)fx_rx(d, 8U);
            }
        }
        d[0] = DG_XCP_CMD_SET_DAQ_LIST_MODE;
        d[1] = (uint8_t)(((rd8(r) & 1U) != 0U) ? DG_XCP_DAQ_MODE_TIMESTAMP : 0U);
        d[2] = (uint8_t)l;
        d[3] = 0U;
        d[4] = 0U;
        d[5] = 0U;
        d[6] = 1U;
        d[7] = 0U;
        (void)fx_rx(d, 8U);
        d[0] = DG_XCP_CMD_START_STOP_DAQ_LIST;
        d[1] = 2U;
        (void)fx_rx(d, 4U);
    }
    (void)fx_rx2(DG_XCP_CMD_START_STOP_SYNCH, 1U);
}

/* --- the fuzz event and the input's frame ------------------------------------------------------------ */

void fz_xcp_reset(void)
{
    uint32_t i;
    (void)memset(fx_mem, FX_GUARD_BYTE, sizeof(fx_mem));
    (void)memset(&fx_mem[FX_OFF_CAL], FX_PAD_BYTE, FX_CAL_SIZE);
    (void)memset(fx_writable, 0, sizeof(fx_writable));
    for (i = 0U; i < FX_N_OBJS; i++) {
        const uint32_t at = FX_OFF_CAL + (fx_objs[i].addr - FX_CAL);
        const uint32_t span = (uint32_t)fx_objs[i].count * fx_objs[i].elem_size;
        (void)memset(&fx_mem[at], (fx_objs[i].writable != 0U) ? 0 : FX_RO_BYTE, span);
        if (fx_objs[i].writable != 0U) {
            (void)memset(&fx_writable[at], 1, span);
        }
#if defined(DG_FUZZ_XCP_CHECK_FIRES)
        if (i == 0U) {
            (void)memset(&fx_writable[at], 0, span); /* the test that the memory check fires: int16[4] taken as read-only */
        }
#endif
    }
    for (i = 0U; i < FX_MEAS_SIZE; i++) {
        fx_mem[FX_OFF_MEAS + i] = (uint8_t)(i * 7U);
    }
    for (i = 0U; i < FX_TOP_SIZE; i++) {
        fx_mem[FX_OFF_TOP + i] = (uint8_t)(0xF0U + i);
    }
    (void)memcpy(fx_image, fx_mem, sizeof(fx_mem));
    (void)memset(fx_err, 0, sizeof(fx_err));
    fx_ok = 0U;
    fx_now = 0U;
    dg_xcp_init(&fx, &fx_cfg);
    if (fx.cfg_ok == 0U) {
        fz_fail("XCP: the harness's configuration was refused", 0U, 0U);
    }
    (void)fx_rx2(DG_XCP_CMD_CONNECT, 0U); /* connected from the start: the fuzz reaches the commands */
}

void ev_xcp(fz_reader_t *r)
{
    const uint8_t sub = rd8(r);
    uint8_t d[9];
    uint32_t n;
    uint32_t i;
    switch (sub % 16U) {
    case 0U:
    case 1U:
    case 2U:
    case 3U:
        n = rd8(r) % 10U;
        for (i = 0U; i < n; i++) {
            d[i] = rd8(r);
        }
        (void)fx_rx(d, n);
        break;
    case 4U:
    case 5U:
        n = 1U + (rd8(r) % 8U);
        d[0] = fx_codes[rd8(r) % sizeof(fx_codes)];
        for (i = 1U; i < n; i++) {
            d[i] = rd8(r);
        }
        (void)fx_rx(d, n);
        break;
    case 6U:
        fx_unlock(((rd8(r) & 1U) != 0U) ? (uint8_t)DG_XCP_RES_DAQ : (uint8_t)DG_XCP_RES_CAL_PAG);
        break;
    case 7U: {
        const uint8_t a = rd8(r);
        const int8_t delta = (int8_t)rd8(r);
        fx_set_mta(fx_addrs[a % (sizeof(fx_addrs) / sizeof(fx_addrs[0]))] + (uint32_t)(int32_t)delta);
        break;
    }
    case 8U:
        if (dg_xcp_commit(&fx) != 0U) {
            st_xcp_commits++;
        }
        fx_check_state();
        break;
    case 9U: {
        const uint8_t ch = (uint8_t)(rd8(r) % 3U);
        fx_event(ch, (uint32_t)(rd8(r) % 17U));
        break;
    }
    case 10U:
        (void)fx_rx2(DG_XCP_CMD_CONNECT, 0U);
        break;
    case 11U:
        n = 1U + (rd8(r) % 6U);
        d[0] = DG_XCP_CMD_DOWNLOAD;
        d[1] = (uint8_t)n;
        for (i = 0U; i < n; i++) {
            d[2U + i] = rd8(r);
        }
        (void)fx_rx(d, 2U + n);
        break;
    case 12U: {
        const uint8_t b = rd8(r);
        fx_block(r, 7U + (uint32_t)(b % 60U), (uint32_t)(b >> 6) * 3U);
        break;
    }
    case 13U:
        fx_daq_setup(r);
        break;
    case 14U:
        fx_now += (uint32_t)rd16(r) << (rd8(r) % 17U);
        break;
    default:
        (void)fx_rx2(DG_XCP_CMD_DISCONNECT, 0U);
        break;
    }
}

/* The end of an input: a last commit and the invariants. */
void fz_xcp_finish(void)
{
    (void)dg_xcp_commit(&fx);
    fx_check_state();
}
