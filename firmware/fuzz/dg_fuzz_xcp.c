/* dieselgov fuzz target: the XCP slaves under the fuzzer (see dg_fuzz.c, opcode 15).
 *
 * Two slaves take the fuzzed XCP traffic, the operation's bit 4 choosing which:
 *
 *   - the ECU's own (dg_fuzz_xcp_ecu.c): XcpCmd frames through dg_comm_rx, mixed with the engine's
 *     frames of the other events (teeth, cam, sensors, the telegraph), over the real configuration
 *     (the working and reference pages, dg_meas), its commits at the control steps and in the
 *     background, its DAQ at the steps, its clock the background check's;
 *   - the harness's (here): its own state over its own guarded memory, reset (and connected) for
 *     every input: guard bytes, a calibration segment (read and write) holding objects of every
 *     element size with padding between them and a read-only object, guard bytes, a measurement
 *     segment (read only), guard bytes; and a readable segment ending at 2^32 (an address arithmetic
 *     that wraps would show there). Its commits are checked against a model of the rule.
 *
 * The XCP event reads a sub-operation (bits 0..3) and its arguments from the input:
 *
 *   0..3   a raw command packet: 0..9 bytes as they come (9: longer than MAX_CTO)
 *   4, 5   a packet with one of the slave's command codes, 1..8 bytes, the rest as they come
 *   6      GET_SEED and UNLOCK with the right key (dg_xcp_key) for CAL_PAG or DAQ
 *   7      SET_MTA to an interesting address (a segment's edges, an object's, 2^32 - 1) moved by -128..127
 *   8      a commit (the harness's: dg_xcp_commit; the ECU's: a background check)
 *   9      a DAQ event (the harness's: dg_xcp_event on channel 0..2 with room for 0..16 packets; the
 *          ECU's: a background check)
 *   10     CONNECT;  15 DISCONNECT
 *   11     DOWNLOAD of 1..6 bytes at the MTA
 *   12     a block: DOWNLOAD of 7..66 bytes and its DOWNLOAD_NEXTs (one may be dropped)
 *   13     a DAQ set-up: FREE_DAQ, 1..2 lists of 1..3 ODTs of 1..3 entries at interesting addresses,
 *          timestamps or not, started
 *   14     the slave's clock moved (the harness's: dg_xcp_tick; the ECU's: the harness clock, which
 *          the next background check gives it)
 *
 * Every packet goes in a heap buffer of exactly its length, the response into a buffer of exactly
 * MAX_CTO bytes, the DAQ packets into arrays of exactly the room given (ASan catches any access past
 * them). After every operation (dg_fuzz_xcp_check.c): the response is at most MAX_CTO bytes, starts
 * with FF or FE, and nothing but CONNECT is answered while disconnected; each response is counted
 * once in the slave's counters (positive responses, and each refusal under its code); the stage is
 * well formed (runs inside their objects, one after another in the stage, the incomplete element in
 * the last) and, disconnected, holds nothing half written that is not released; every writable
 * element is within its range. The harness's slave also: the guard bytes, the read-only object, the
 * padding and the measurement segment are as they were set; a commit changes exactly the objects the
 * rule lets commit (staged whole or released, no open block, not the one being written), to exactly
 * their staged bytes; a DAQ packet is 1..8 bytes with the PID of an allocated ODT.
 */
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "dg_fuzz.h"
#include "dg_fuzz_xcp.h"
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
static uint8_t fx_image[FX_BYTES];     /* what fx_mem holds outside the writable objects */
static uint8_t fx_writable[FX_BYTES];  /* 1: a byte of a writable object */
static dg_xcp_t fx;
static uint32_t fx_now;
static fx_tally_t fx_tally;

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

static const dg_xcp_cfg_t fx_cfg = { fx_segs, 3U, fx_objs, (uint16_t)FX_N_OBJS, "dieselgov_fuzz", NULL, 0U };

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

/* --- the harness's slave: packets, memory, the commit's model ------------------------------------------ */

static void fx_check_memory(void)
{
    uint32_t i;
    for (i = 0U; i < FX_BYTES; i++) {
        if ((fx_writable[i] == 0U) && (fx_mem[i] != fx_image[i])) {
            fz_fail("XCP: a byte outside the writable objects changed (guard, read-only, padding, read-only segment)",
                    i, fx_mem[i]);
        }
    }
    fx_check_ranges(&fx, "XCP");
}

static void fx_check(void)
{
    fx_check_counts(&fx, &fx_tally, "XCP");
    fx_check_stage(&fx, "XCP");
    fx_check_memory();
}

/* One packet to the harness's slave (in a heap buffer of exactly len bytes); the response's length. */
static uint32_t fx_rx_own(const uint8_t *data, uint32_t len)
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
    fx_tally_response(&fx_tally, was, data, len, fx_resp, n, "XCP");
    fx_check();
    return n;
}

/* The commit against the rule: every object the stage may commit changes to its staged bytes (the
 * runs applied in their order), every other byte stays. */
static void fx_commit_own(void)
{
    static uint8_t want[FX_BYTES];
    uint8_t take[FX_N_OBJS];
    uint32_t i;
    (void)memcpy(want, fx_mem, sizeof(want));
    for (i = 0U; i < FX_N_OBJS; i++) {
        take[i] = (uint8_t)fx_committable(&fx, i);
#if defined(DG_FUZZ_XCP_MODEL_FIRES)
        take[i] = 1U; /* the test that the commit's check fires: the model lets every staged object commit */
#endif
    }
    for (i = 0U; i < fx.n_runs; i++) {
        const dg_xcp_run_t *rn = &fx.run[i];
        if (take[rn->obj] != 0U) {
            (void)memcpy(&want[FX_OFF_CAL + (rn->addr - FX_CAL)], &fx.stage[rn->off], rn->len);
        }
    }
    if (dg_xcp_commit(&fx) != 0U) {
        st_xcp_commits++;
    }
    if (memcmp(want, fx_mem, sizeof(want)) != 0) {
        fz_fail("XCP: the commit wrote other than the objects staged whole or released", fx.n_runs, fx.st_len);
    }
    for (i = 0U; i < fx.n_runs; i++) {
        if (take[fx.run[i].obj] != 0U) {
            fz_fail("XCP: the commit kept a run of an object it committed", i, fx.run[i].obj);
        }
    }
    fx_check();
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
    fx_check();
}

/* --- the operations, on either slave --------------------------------------------------------------------- */

uint8_t fx_resp[DG_XCP_MAX_CTO];

static uint32_t fx_rx2(const fx_target_t *t, uint8_t a, uint8_t b)
{
    const uint8_t d[2] = { a, b };
    return t->rx(d, 2U);
}

static void fx_put32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    p[2] = (uint8_t)(v >> 16);
    p[3] = (uint8_t)(v >> 24);
}

static void fx_unlock(const fx_target_t *t, uint8_t res)
{
    const uint8_t seed_req[3] = { DG_XCP_CMD_GET_SEED, 0U, res };
    uint8_t un[6];
    if ((t->rx(seed_req, 3U) >= 6U) && (fx_resp[0] == DG_XCP_PID_RES) && (fx_resp[1] == 4U)) {
        uint8_t seed[4];
        (void)memcpy(seed, &fx_resp[2], 4U);
        un[0] = DG_XCP_CMD_UNLOCK;
        un[1] = 4U;
        if (dg_xcp_key(seed, 4U, res, &un[2]) != 4U) {
            fz_fail("XCP: dg_xcp_key", 0U, 0U);
        }
        (void)t->rx(un, 6U);
        if ((fx_resp[0] != DG_XCP_PID_RES) || ((t->x->locked & res) != 0U)) {
            fz_fail("XCP: the right key did not unlock", res, t->x->locked);
        }
    }
}

static void fx_set_mta(const fx_target_t *t, uint32_t addr)
{
    uint8_t d[8] = { DG_XCP_CMD_SET_MTA, 0U, 0U, 0U, 0U, 0U, 0U, 0U };
    fx_put32(&d[4], addr);
    (void)t->rx(d, 8U);
}

/* a DOWNLOAD of n (7..66) bytes from the input as a block; one DOWNLOAD_NEXT skipped when skip < frames */
static void fx_block(const fx_target_t *t, fz_reader_t *r, uint32_t n, uint32_t skip)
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
    (void)t->rx(d, 8U);
    for (i = 6U; i < n; i += 6U) {
        const uint32_t k = ((n - i) < 6U) ? (n - i) : 6U;
        f++;
        if (f == skip) {
            continue;
        }
        d[0] = DG_XCP_CMD_DOWNLOAD_NEXT;
        d[1] = (uint8_t)(n - i);
        (void)memcpy(&d[2], &data[i], k);
        (void)t->rx(d, 2U + k);
    }
}

static void fx_daq_setup(const fx_target_t *t, fz_reader_t *r)
{
    const uint32_t lists = 1U + (uint32_t)(rd8(r) % 2U);
    uint8_t odts[2];
    uint8_t d[8];
    uint32_t l;
    uint32_t j;
    uint32_t e;
    (void)fx_rx2(t, DG_XCP_CMD_FREE_DAQ, 0U);
    d[0] = DG_XCP_CMD_ALLOC_DAQ;
    d[1] = 0U;
    d[2] = (uint8_t)lists;
    d[3] = 0U;
    (void)t->rx(d, 4U);
    for (l = 0U; l < lists; l++) {
        odts[l] = (uint8_t)(1U + (rd8(r) % 3U));
        d[0] = DG_XCP_CMD_ALLOC_ODT;
        d[2] = (uint8_t)l;
        d[4] = odts[l];
        (void)t->rx(d, 5U);
    }
    for (l = 0U; l < lists; l++) {
        for (j = 0U; j < odts[l]; j++) {
            d[0] = DG_XCP_CMD_ALLOC_ODT_ENTRY;
            d[2] = (uint8_t)l;
            d[4] = (uint8_t)j;
            d[5] = (uint8_t)(1U + (rd8(r) % 3U));
            (void)t->rx(d, 6U);
            d[0] = DG_XCP_CMD_SET_DAQ_PTR;
            d[5] = 0U;
            (void)t->rx(d, 6U);
            for (e = 0U; e < 3U; e++) {
                const uint8_t a = rd8(r);
                d[0] = DG_XCP_CMD_WRITE_DAQ;
                d[1] = 0xFFU;
                d[2] = (uint8_t)(1U + (rd8(r) % 4U));
                d[3] = 0U;
                fx_put32(&d[4], t->addrs[a % t->n_addrs] + (a >> 4));
                (void)t->rx(d, 8U);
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
        (void)t->rx(d, 8U);
        d[0] = DG_XCP_CMD_START_STOP_DAQ_LIST;
        d[1] = 2U;
        (void)t->rx(d, 4U);
    }
    (void)fx_rx2(t, DG_XCP_CMD_START_STOP_SYNCH, 1U);
}

/* --- the fuzz event and the input's frame ------------------------------------------------------------ */

static const fx_target_t fx_own = { fx_rx_own, &fx, fx_addrs, (uint32_t)(sizeof(fx_addrs) / sizeof(fx_addrs[0])) };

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
    (void)memset(&fx_tally, 0, sizeof(fx_tally));
    fx_now = 0U;
    dg_xcp_init(&fx, &fx_cfg);
    dg_xcp_tick(&fx, fx_now);
    if (fx.cfg_ok == 0U) {
        fz_fail("XCP: the harness's configuration was refused", 0U, 0U);
    }
    (void)fx_rx2(&fx_own, DG_XCP_CMD_CONNECT, 0U); /* connected from the start: the fuzz reaches the commands */
    fz_xcp_ecu_reset();
}

void ev_xcp(fz_reader_t *r)
{
    const uint8_t sub = rd8(r);
    const uint32_t ecu = ((sub & 0x10U) != 0U) ? 1U : 0U;
    const fx_target_t *t = (ecu != 0U) ? &fx_ecu : &fx_own;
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
        (void)t->rx(d, n);
        break;
    case 4U:
    case 5U:
        n = 1U + (rd8(r) % 8U);
        d[0] = fx_codes[rd8(r) % sizeof(fx_codes)];
        for (i = 1U; i < n; i++) {
            d[i] = rd8(r);
        }
        (void)t->rx(d, n);
        break;
    case 6U:
        fx_unlock(t, ((rd8(r) & 1U) != 0U) ? (uint8_t)DG_XCP_RES_DAQ : (uint8_t)DG_XCP_RES_CAL_PAG);
        break;
    case 7U: {
        const uint8_t a = rd8(r);
        const int8_t delta = (int8_t)rd8(r);
        fx_set_mta(t, t->addrs[a % t->n_addrs] + (uint32_t)(int32_t)delta);
        break;
    }
    case 8U:
        if (ecu != 0U) {
            ev_check();
        } else {
            fx_commit_own();
        }
        break;
    case 9U: {
        const uint8_t ch = (uint8_t)(rd8(r) % 3U);
        const uint32_t room = (uint32_t)(rd8(r) % 17U);
        if (ecu != 0U) {
            ev_check();
        } else {
            fx_event(ch, room);
        }
        break;
    }
    case 10U:
        (void)fx_rx2(t, DG_XCP_CMD_CONNECT, 0U);
        break;
    case 11U:
        n = 1U + (rd8(r) % 6U);
        d[0] = DG_XCP_CMD_DOWNLOAD;
        d[1] = (uint8_t)n;
        for (i = 0U; i < n; i++) {
            d[2U + i] = rd8(r);
        }
        (void)t->rx(d, 2U + n);
        break;
    case 12U: {
        const uint8_t b = rd8(r);
        fx_block(t, r, 7U + (uint32_t)(b % 60U), (uint32_t)(b >> 6) * 3U);
        break;
    }
    case 13U:
        fx_daq_setup(t, r);
        break;
    case 14U: {
        const uint32_t dt = (uint32_t)rd16(r) << (rd8(r) % 17U);
        if (ecu != 0U) {
            fz.now += dt;
        } else {
            fx_now += dt;
            dg_xcp_tick(&fx, fx_now);
            fx_check();
        }
        break;
    }
    default:
        (void)fx_rx2(t, DG_XCP_CMD_DISCONNECT, 0U);
        break;
    }
}

/* The end of an input: a last commit and the invariants; the ECU's master leaves. */
void fz_xcp_finish(void)
{
    fx_commit_own();
    fz_xcp_ecu_finish();
}
