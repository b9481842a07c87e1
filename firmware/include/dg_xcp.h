/* dieselgov firmware: an XCP slave's protocol layer (ASAM XCP 1.x, for XCP on CAN: MAX_CTO = MAX_DTO
 * = 8), transport-agnostic: dg_xcp_rx takes one received command packet (a CAN frame's data) and
 * writes the response packet, dg_xcp_event writes the DAQ packets of an event; the caller sends
 * them (on CAN: one frame each, the slave's ID).
 *
 * What the master may address: the segments of dg_xcp_cfg_t (one per A2L MEMORY_SEGMENT; XCP
 * address = the ELF link address, extension 0, granularity BYTE). Every UPLOAD, SHORT_UPLOAD,
 * DOWNLOAD and WRITE_DAQ range lies inside one segment with the right flag, or is refused
 * (ERR_ACCESS_DENIED) without a byte read or written.
 *
 * Calibration writes never write memory directly: DOWNLOAD and DOWNLOAD_NEXT stage their bytes
 * (DG_XCP_STAGE_MAX bytes in at most DG_XCP_STAGE_RUNS runs, each run inside one object), each byte
 * inside a writable object (dg_xcp_obj_t), each element checked against the object's [min, max]
 * once all its bytes are staged; dg_xcp_commit, called at the control step boundary, copies into
 * memory every object that is staged whole (a value, or a table row), or that the master has
 * released by moving on (see dg_xcp_cal.c for the exact rules): a row commits whole or not at all.
 * What is left half written when the session ends (DISCONNECT, CONNECT, a wrong key) or when the
 * master falls silent for DG_XCP_TRANSFER_TIMEOUT_US (dg_xcp_tick's clock) is dropped. An error
 * inside a block is answered once and the block's remaining frames are dropped unanswered.
 *
 * Seed and key: CAL_PAG (calibration writes) and DAQ (DAQ list set-up and start) are protected
 * after every CONNECT; GET_SEED returns 4 bytes from a keyed generator (Speck32/64 over a hidden
 * counter moved by a pool stirred with the ECU's own timings, keyed from the device secret: see
 * dg_xcp_seed.c), UNLOCK takes the 4-byte key of dg_xcp_key (XTEA under the device secret, a build
 * input: dg_xcp_key.c; the master computes it with the seed&key library built from the same
 * secret, hil/xcp/seedkey.py). After a wrong key, GET_SEED and UNLOCK are refused
 * (ERR_RESOURCE_TEMPORARY_NOT_ACCESSIBLE) for a delay that doubles with each wrong key in a row,
 * from DG_XCP_KEY_DELAY_US up to DG_XCP_KEY_DELAY_MAX_US, counted on dg_xcp_tick's clock, kept
 * across DISCONNECT and CONNECT, ended by its expiry; the doubling restarts after a correct key
 * or a power-up (dg_xcp_init). UPLOAD and SHORT_UPLOAD need no unlock (the XCP resource table
 * protects writes and DAQ, not reads). Every refusal is counted in dg_xcp_t by its error code.
 *
 * Multi-byte fields of commands, responses and DAQ packets are in the CPU's byte order, reported in
 * CONNECT (DG_XCP_BIG_ENDIAN: from the compiler's __BYTE_ORDER__, big-endian on the PowerPC build).
 *
 * Bounded time: a command costs O(its 8 bytes), O(the segments, objects and DAQ pools), O(the
 * stage: DG_XCP_STAGE_MAX bytes, DG_XCP_STAGE_RUNS^2 run comparisons) or, for a block transfer's
 * first frame, O(the block's bytes); UNLOCK one XTEA (32 cycles), GET_SEED one Speck32/64
 * (22 rounds); dg_xcp_commit and dg_xcp_tick O(the stage) (O(1) when it is empty); dg_xcp_event
 * O(ODT entries). No heap, no recursion, no floating point.
 */
#ifndef DG_XCP_H
#define DG_XCP_H

#include <stdint.h>

#define DG_XCP_MAX_CTO 8U  /* command and response packets: one classic CAN frame */
#define DG_XCP_MAX_DTO 8U  /* DAQ packets likewise */

/* The CPU's byte order (1: big-endian, Motorola; 0: little-endian, Intel). */
#ifndef DG_XCP_BIG_ENDIAN
#if defined(__BYTE_ORDER__) && defined(__ORDER_BIG_ENDIAN__)
#if (__BYTE_ORDER__ == __ORDER_BIG_ENDIAN__)
#define DG_XCP_BIG_ENDIAN 1
#else
#define DG_XCP_BIG_ENDIAN 0
#endif
#else
#define DG_XCP_BIG_ENDIAN 0
#endif
#endif

/* segment flags */
#define DG_XCP_SEG_READ  1U  /* UPLOAD, SHORT_UPLOAD, DAQ */
#define DG_XCP_SEG_WRITE 2U  /* calibration RAM: DOWNLOAD (of the objects in it) */

/* resources (CONNECT's RESOURCE, the protection status of GET_STATUS and UNLOCK, GET_SEED) */
#define DG_XCP_RES_CAL_PAG 0x01U
#define DG_XCP_RES_DAQ     0x04U

/* command codes */
#define DG_XCP_CMD_CONNECT                 0xFFU
#define DG_XCP_CMD_DISCONNECT              0xFEU
#define DG_XCP_CMD_GET_STATUS              0xFDU
#define DG_XCP_CMD_SYNCH                   0xFCU
#define DG_XCP_CMD_GET_COMM_MODE_INFO      0xFBU
#define DG_XCP_CMD_GET_ID                  0xFAU
#define DG_XCP_CMD_GET_SEED                0xF8U
#define DG_XCP_CMD_UNLOCK                  0xF7U
#define DG_XCP_CMD_SET_MTA                 0xF6U
#define DG_XCP_CMD_UPLOAD                  0xF5U
#define DG_XCP_CMD_SHORT_UPLOAD            0xF4U
#define DG_XCP_CMD_DOWNLOAD                0xF0U
#define DG_XCP_CMD_DOWNLOAD_NEXT           0xEFU
#define DG_XCP_CMD_SET_DAQ_PTR             0xE2U
#define DG_XCP_CMD_WRITE_DAQ               0xE1U
#define DG_XCP_CMD_SET_DAQ_LIST_MODE       0xE0U
#define DG_XCP_CMD_START_STOP_DAQ_LIST     0xDEU
#define DG_XCP_CMD_START_STOP_SYNCH        0xDDU
#define DG_XCP_CMD_GET_DAQ_PROCESSOR_INFO  0xDAU
#define DG_XCP_CMD_GET_DAQ_RESOLUTION_INFO 0xD9U
#define DG_XCP_CMD_GET_DAQ_EVENT_INFO      0xD7U
#define DG_XCP_CMD_FREE_DAQ                0xD6U
#define DG_XCP_CMD_ALLOC_DAQ               0xD5U
#define DG_XCP_CMD_ALLOC_ODT               0xD4U
#define DG_XCP_CMD_ALLOC_ODT_ENTRY         0xD3U

/* packet identifiers of responses, and the error codes this slave sends */
#define DG_XCP_PID_RES 0xFFU
#define DG_XCP_PID_ERR 0xFEU
#define DG_XCP_ERR_CMD_SYNCH       0x00U
#define DG_XCP_ERR_DAQ_ACTIVE      0x11U
#define DG_XCP_ERR_CMD_UNKNOWN     0x20U
#define DG_XCP_ERR_CMD_SYNTAX      0x21U
#define DG_XCP_ERR_OUT_OF_RANGE    0x22U
#define DG_XCP_ERR_WRITE_PROTECTED 0x23U
#define DG_XCP_ERR_ACCESS_DENIED   0x24U
#define DG_XCP_ERR_ACCESS_LOCKED   0x25U
#define DG_XCP_ERR_SEQUENCE        0x29U
#define DG_XCP_ERR_DAQ_CONFIG      0x2AU
#define DG_XCP_ERR_MEMORY_OVERFLOW 0x30U
#define DG_XCP_ERR_RESOURCE_TEMPORARY_NOT_ACCESSIBLE 0x33U  /* GET_SEED, UNLOCK during the delay after a wrong key */

/* Calibration staging: bytes and runs (contiguous address ranges) held until dg_xcp_commit. A block
 * transfer (DOWNLOAD of more bytes than its frame carries, then DOWNLOAD_NEXT) is at most
 * DG_XCP_MAX_BS frames of 6 bytes, so that a block always fits an empty stage; GET_COMM_MODE_INFO
 * reports it (pyxcp's push then sends blocks of min(6 MAX_BS, 255) bytes). */
#ifndef DG_XCP_STAGE_MAX
#define DG_XCP_STAGE_MAX 256U
#endif
#define DG_XCP_STAGE_RUNS 16U
#define DG_XCP_DOWNLOAD_MAX 6U  /* data bytes in a DOWNLOAD / DOWNLOAD_NEXT frame: MAX_CTO - 2 */
#define DG_XCP_MAX_BS (((DG_XCP_STAGE_MAX / DG_XCP_DOWNLOAD_MAX) > 255U) ? 255U : \
                       (DG_XCP_STAGE_MAX / DG_XCP_DOWNLOAD_MAX))
#define DG_XCP_BLOCK_MAX (((DG_XCP_MAX_BS * DG_XCP_DOWNLOAD_MAX) > 255U) ? 255U : \
                          (DG_XCP_MAX_BS * DG_XCP_DOWNLOAD_MAX))  /* DOWNLOAD's n is one byte */

/* dynamic DAQ: the pools, and what an ODT holds */
#define DG_XCP_DAQ_LISTS   4U
#define DG_XCP_ODTS        16U  /* absolute ODT numbers 0..15: the DAQ packets' PID */
#define DG_XCP_ENTRIES     64U
#define DG_XCP_ODT_PAYLOAD 7U   /* MAX_DTO - 1 PID byte */
#define DG_XCP_TS_BYTES    4U   /* timestamp, 1 us per tick (now_us), in the first ODT of a list */
#define DG_XCP_DAQ_MODE_TIMESTAMP 0x10U  /* SET_DAQ_LIST_MODE */
#define DG_XCP_EVENTS      1U   /* event channel 0: the control step */

#define DG_XCP_SEED_BYTES 4U
#define DG_XCP_KEY_BYTES  4U
#define DG_XCP_SPECK_ROUNDS 22U  /* Speck32/64 */

/* the delay after wrong keys: DG_XCP_KEY_DELAY_US after the first, doubled after each further one
 * in a row, at most DG_XCP_KEY_DELAY_MAX_US (1 s, 2 s, 4 s, ... 64 s: at most one guess a minute) */
#define DG_XCP_KEY_DELAY_US     1000000UL
#define DG_XCP_KEY_DELAY_MAX_US 64000000UL
/* a transfer left pending (an object partly written and not released, an incomplete element, an
 * open block) is dropped after this long without a command from the master */
#define DG_XCP_TRANSFER_TIMEOUT_US 1000000UL

/* memory the master may address: one entry per A2L MEMORY_SEGMENT (addr: the ELF link address) */
typedef struct {
    uint32_t addr;
    uint32_t size;
    uint8_t *ptr;
    uint8_t flags;   /* DG_XCP_SEG_READ | DG_XCP_SEG_WRITE */
} dg_xcp_seg_t;

/* one calibration object inside a writable segment: count elements of elem_size bytes (1, 2, 4, 8)
 * from addr, each in [min, max] (as int64: an unsigned 8-byte element needs 0 <= min <= max).
 * The objects are sorted by address and do not overlap (dg_xcp_init checks it). */
typedef struct {
    uint32_t addr;
    uint16_t count;
    uint8_t elem_size;
    uint8_t is_signed;
    uint8_t writable;
    int64_t min;
    int64_t max;
} dg_xcp_obj_t;

/* A cross-field rule of the calibration page, which no object's [min, max] can state, on signed 32-bit
 * elements in the CPU's byte order inside a readable segment, read as the page would be after the
 * write or commit being checked (memory with the staged bytes over it):
 *   DG_XCP_RULE_LESS     the value at a is below the value at b;
 *   DG_XCP_RULE_SUM_MIN  the sum of the count values from a is at least min.
 * Checked when a calibration write is answered, over every complete element staged (what the master
 * moving on would commit: refused, ERR_OUT_OF_RANGE and the transfer dropped whole), and at the
 * commit, over what it would copy (refused: nothing copied, that dropped, counted in rule_refused).
 * Only the rules a staged byte touches are evaluated: memory alone keeps them (it is only ever
 * changed by a commit that kept them, or reset to a page that does). */
#define DG_XCP_RULE_LESS    1U
#define DG_XCP_RULE_SUM_MIN 2U
#define DG_XCP_RULE_COUNT_MAX 16U  /* elements of a SUM_MIN rule, at most */
typedef struct {
    uint8_t kind;    /* DG_XCP_RULE_* */
    uint16_t count;  /* SUM_MIN: the elements from a (1 .. DG_XCP_RULE_COUNT_MAX); LESS: 1 */
    uint32_t a;
    uint32_t b;      /* LESS: the value a must stay below */
    int64_t min;     /* SUM_MIN: the smallest sum */
} dg_xcp_rule_t;
typedef struct {
    const dg_xcp_seg_t *segs;
    uint8_t n_segs;
    const dg_xcp_obj_t *objs;
    uint16_t n_objs;
    const char *id;  /* GET_ID type 1 (the A2L name), NUL-terminated, at most 255 characters used */
    const dg_xcp_rule_t *rules; /* the page's cross-field rules (NULL and 0: none) */
    uint8_t n_rules;
} dg_xcp_cfg_t;

/* a run of the stage: len bytes for addr.. at stage[off..], inside object obj of segment seg */
typedef struct {
    uint32_t addr;
    uint16_t off;
    uint16_t len;
    uint16_t obj;
    uint8_t seg;
    uint8_t flags;   /* DG_XCP_RUN_* */
} dg_xcp_run_t;
#define DG_XCP_RUN_XFER  0x01U  /* written by the current transfer */
#define DG_XCP_RUN_BLOCK 0x02U  /* written by the open block: held until its last frame */
#define DG_XCP_RUN_REL   0x04U  /* released: the master moved on, its object commits as it is */

/* an ODT entry: size bytes sampled from ptr (NULL: not written yet) */
typedef struct {
    const uint8_t *ptr;
    uint32_t addr;
    uint8_t size;
} dg_xcp_entry_t;

/* an ODT: count entries of the pool from first */
typedef struct {
    uint8_t first;
    uint8_t count;
} dg_xcp_odt_t;

/* a DAQ list: n_odt ODTs of the pool from first_odt (its first PID) */
typedef struct {
    uint8_t first_odt;
    uint8_t n_odt;
    uint8_t mode;      /* DG_XCP_DAQ_MODE_TIMESTAMP or 0 */
    uint8_t selected;  /* START_STOP_DAQ_LIST mode 2, for START_STOP_SYNCH */
    uint8_t running;
} dg_xcp_daq_t;

/* the whole slave state */
typedef struct {
    const dg_xcp_cfg_t *cfg;
    uint8_t cfg_ok;          /* the configuration passed dg_xcp_init's checks (else nothing is addressable) */
    uint8_t connected;
    uint8_t locked;          /* resources still protected: DG_XCP_RES_* */
    uint8_t seed_res;        /* the resource of the last GET_SEED, awaiting UNLOCK (0: none) */
    uint8_t seed[DG_XCP_SEED_BYTES];
    uint16_t seed_rk[DG_XCP_SPECK_ROUNDS];  /* the seed cipher's round keys (from the device secret) */
    uint32_t seed_ctr;       /* the hidden counter a seed enciphers (never on the bus) */
    uint32_t pool;           /* stirred with the ECU's timings (dg_xcp_stir): moves the counter */
    uint32_t seeds;          /* GET_SEEDs answered with a seed */
    uint32_t key_fails;      /* wrong keys in a row (since power-up or the last correct key) */
    uint32_t key_wait_us;    /* what remains of the delay after the last wrong key */
    /* the slave's clock: dg_xcp_tick (the ECU's background timer, which the master cannot set) */
    uint32_t tick_us;
    uint8_t have_tick;
    uint32_t idle_us;        /* since the master's last command */
    uint16_t id_len;
    /* the memory transfer address; txt != NULL: it points into a text (GET_ID, GET_DAQ_EVENT_INFO) */
    uint32_t mta;
    const uint8_t *txt;
    uint16_t txt_len;
    uint16_t txt_pos;
    /* calibration staging */
    uint8_t stage[DG_XCP_STAGE_MAX];
    dg_xcp_run_t run[DG_XCP_STAGE_RUNS];
    uint8_t n_runs;
    uint8_t xfer_open;       /* a DOWNLOAD at xfer_end continues the current transfer */
    uint8_t xfer_seg;        /* the current transfer's segment */
    uint32_t xfer_end;       /* the address after the current transfer's last byte */
    uint16_t st_len;         /* bytes staged */
    uint16_t st_chk;         /* stage[0 .. st_chk): complete elements, each within its range; the
                                rest, an element still incomplete, ends the last run */
    uint16_t blk_left;       /* open block: bytes DOWNLOAD_NEXT still owes (0: no block open) */
    uint16_t blk_skip;       /* a refused block: bytes of its frames still to drop unanswered */
    /* dynamic DAQ */
    dg_xcp_daq_t daq[DG_XCP_DAQ_LISTS];
    dg_xcp_odt_t odt[DG_XCP_ODTS];
    dg_xcp_entry_t entry[DG_XCP_ENTRIES];
    uint8_t daq_state;       /* 0 freed, 1 lists allocated, 2 ODTs allocated, 3 entries allocated */
    uint8_t n_daq;
    uint8_t n_odt;
    uint8_t n_entry;
    uint8_t ptr_valid;       /* SET_DAQ_PTR: list ptr_daq, absolute ODT ptr_odt, entry ptr_entry */
    uint8_t ptr_daq;
    uint8_t ptr_odt;
    uint8_t ptr_entry;
    /* counters (saturating) */
    uint32_t frames;         /* command packets handled (dg_xcp_rx calls) */
    uint32_t ignored;        /* packets before CONNECT: no answer */
    uint32_t positive;       /* positive responses */
    uint32_t synch;          /* SYNCH, answered ERR_CMD_SYNCH */
    uint32_t cmd_unknown;    /* refusals by error code */
    uint32_t cmd_syntax;
    uint32_t out_of_range;
    uint32_t write_protected;
    uint32_t access_denied;
    uint32_t access_locked;
    uint32_t sequence;
    uint32_t daq_config;
    uint32_t daq_active;
    uint32_t memory_overflow;
    uint32_t key_delayed;    /* GET_SEED, UNLOCK refused during the delay (ERR_RESOURCE_TEMPORARY_NOT_ACCESSIBLE) */
    uint32_t bad_key;        /* UNLOCKs with a wrong key (also counted in access_locked) */
    uint32_t stage_dropped;  /* staged bytes discarded (a refused transfer, an abandoned element, block or row) */
    uint32_t blk_skipped;    /* frames of a refused block dropped without an answer */
    uint32_t timeouts;       /* pending transfers dropped by DG_XCP_TRANSFER_TIMEOUT_US */
    uint32_t rule_refused;   /* commits refused by the cross-field rules (their objects dropped) */
    uint32_t commits;        /* dg_xcp_commit calls that changed memory */
    uint32_t committed;      /* bytes written by them */
    uint32_t daq_sent;       /* DAQ packets written by dg_xcp_event */
    uint32_t daq_overruns;   /* ODTs that did not fit */
} dg_xcp_t;

/* Power-up: every resource locked, no delay, the seed cipher keyed from the device secret. */
void dg_xcp_init(dg_xcp_t *x, const dg_xcp_cfg_t *cfg);
/* One received command packet (data[0 .. len)). Writes the response (0 or 1 packet, at most
 * DG_XCP_MAX_CTO bytes) into resp and returns its length (0: no response). now_us: the caller's
 * time of the frame, only stirred into the seed pool (it may be public: nothing relies on it). */
uint32_t dg_xcp_rx(dg_xcp_t *x, const uint8_t *data, uint32_t len, uint32_t now_us, uint8_t *resp);
/* The slave's clock: the ECU's own timer at its background task (now_us, modulo 2^32; a step back
 * counts as none). Runs the delay after wrong keys and the transfer timeout, and stirs the pool. */
void dg_xcp_tick(dg_xcp_t *x, uint32_t now_us);
/* A value only the ECU sees (its free-running timer at an interrupt, say) into the seed pool. */
void dg_xcp_stir(dg_xcp_t *x, uint32_t v);
/* The control step boundary (call before the step computes): copies every object staged whole or
 * released into memory, unless the page that would make breaks a cross-field rule (then nothing, and
 * those objects are dropped); returns 1 when calibration memory changed (the caller re-derives what
 * depends on it). */
uint32_t dg_xcp_commit(dg_xcp_t *x);
/* Event channel ch (0: the control step) at now_us: samples every running DAQ list on it into at most
 * max_dto packets dto[i][0 .. dto_len[i]); returns their count. A list whose ODTs do not all fit is
 * not sent and its ODTs are counted in daq_overruns. */
uint32_t dg_xcp_event(dg_xcp_t *x, uint8_t ch, uint32_t now_us, uint8_t dto[][DG_XCP_MAX_DTO], uint8_t *dto_len,
                      uint32_t max_dto);
/* The key of a seed for a resource: the first word of XTEA under the device secret of (the seed's
 * word, "KEY" and the resource), big-endian (dg_xcp_key.c; the master's seed&key library is built
 * from the same source and secret: firmware/seednkey/). Writes DG_XCP_KEY_BYTES into key and
 * returns that count; 0 (nothing written) for a seed of another length. */
uint32_t dg_xcp_key(const uint8_t *seed, uint32_t seed_len, uint8_t resource, uint8_t *key);
/* The seed cipher, Speck32/64 (dg_xcp_seed.c; public for its test vectors): the round keys of key =
 * (k0, l0, l1, l2), and the encryption of a block (high half x, low half y). */
void dg_xcp_speck32_schedule(const uint16_t key[4], uint16_t rk[DG_XCP_SPECK_ROUNDS]);
uint32_t dg_xcp_speck32(const uint16_t rk[DG_XCP_SPECK_ROUNDS], uint32_t block);

#endif /* DG_XCP_H */
