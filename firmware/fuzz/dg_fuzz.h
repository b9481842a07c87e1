/* dieselgov fuzz target: what its parts share (dg_fuzz.c: the entry points, the state and the
 * invariants; dg_fuzz_frames.c: the CAN frame events; dg_fuzz_decoder.c: the decoder called
 * directly; dg_fuzz_recover.c: the clean stream after the fuzz; dg_fuzz_xcp*.c: the XCP slaves, the
 * ECU's through dg_comm_rx and the harness's own). See dg_fuzz.c for the input format. */
#ifndef DG_FUZZ_H
#define DG_FUZZ_H

#include <stddef.h>
#include <stdint.h>

#include "dg_comm.h"
#include "dg_ecu.h"
#include "dg_status.h"

/* the defined status bits: DG_FAULT_ALL once dg_status.h has it (DG_FUZZ_FAULT_MASK overrides it, for
 * the test that the check fires) */
#if defined(DG_FUZZ_FAULT_MASK)
#define FZ_FAULT_MASK ((uint32_t)(DG_FUZZ_FAULT_MASK))
#elif defined(DG_FAULT_ALL)
#define FZ_FAULT_MASK ((uint32_t)(DG_FAULT_ALL))
#else
#define FZ_FAULT_MASK 0xFFUL /* the eight DG_FAULT_* bits of dg_status.h today */
#endif

/* The clean stream: an engine at FZ_RPM, the telegraph asking for FZ_REF_RPM (above it, so that
 * both laws must fuel: see recover()), boost FZ_BOOST (0.01 kPa). FZ_CLEAN_CYCLES engine cycles,
 * of which the last FZ_CHECK_CYCLES must be governed. */
#define FZ_RPM 1200U
#define FZ_REF_RPM 1250U
#define FZ_RAMP_RPM_S 2000U
#define FZ_BOOST 15000U
#define FZ_CLEAN_CYCLES 14U
#define FZ_CHECK_CYCLES 2U

/* DG_FUZZ_RECOVERY=0: the clean stream still runs (and every per-frame invariant holds for it),
 * but governing is not required to resume (to fuzz past an open recovery finding). */
#ifndef DG_FUZZ_RECOVERY
#define DG_FUZZ_RECOVERY 1
#endif

#define FZ_RX_IDS 4U
extern const uint32_t fz_rx_ids[FZ_RX_IDS];
/* IDs a raw frame may take besides the receive IDs: the ECU's own, the bench's, the extremes */
#define FZ_OTHER_IDS 6U
extern const uint32_t fz_other_ids[FZ_OTHER_IDS];

typedef struct {
    const uint8_t *p;
    size_t n;
    size_t i;
} fz_reader_t;

static inline uint8_t rd8(fz_reader_t *r)
{
    return (r->i < r->n) ? r->p[r->i++] : 0U;
}

static inline uint16_t rd16(fz_reader_t *r)
{
    const uint16_t lo = rd8(r);
    return (uint16_t)(lo | (uint16_t)((uint16_t)rd8(r) << 8));
}

static inline uint32_t rd32(fz_reader_t *r)
{
    const uint32_t lo = rd16(r);
    return lo | ((uint32_t)rd16(r) << 16);
}

typedef struct {
    dg_ecu_t ecu;
    dg_comm_t comm;
    uint32_t now;                /* the harness clock: the latest time fed, moving forward */
    uint8_t counter[FZ_RX_IDS];  /* the senders' last alive counters */
    uint8_t tooth_count;         /* the plant's ToothCount of the last tooth sent */
    uint32_t q;                  /* the wheel position of the last tooth sent by a burst */
    uint8_t have_q;
    uint32_t ctrl_frames;        /* dg_comm_rx calls that returned frames (control steps) */
    int32_t u_max_step;          /* dg_cal.u_max when the last control step ran (XCP may change it since) */
    uint8_t xcp_cmd;             /* the frame fed is an XcpCmd: its answer is one XcpRes */
} fz_t;

typedef struct {
    uint32_t n;      /* frames returned */
    uint32_t inj;    /* InjectorCommands among them */
    uint8_t cyl;
    uint32_t tdc;
    uint32_t pulse;
} fz_rx_t;

extern fz_t fz;
extern dg_frame_t fz_out[DG_COMM_TX_FRAMES];

/* Statistics over the process (dg_fuzz.c writes them at exit when DG_FUZZ_STATS names a file). */
extern unsigned long long st_inputs;
extern unsigned long long st_frames_fuzz;
extern unsigned long long st_frames_clean;
extern unsigned long long st_decoder_calls;
extern unsigned long long st_recover_steps; /* clean control steps until governing resumed */
extern unsigned long long st_recover_worst;
extern unsigned long long st_not_recovered;
extern unsigned long long st_findings;
/* DG_FUZZ_TRACE set: one line per input on stderr (the state the fuzz left, recovery);
   DG_FUZZ_TRACE=2: and one per control point of the clean stream */
extern int fz_trace;

/* dg_fuzz.c: a finding (abort, or counted in the coverage build); the invariants */
void fz_finding(void);
void fz_fail(const char *what, unsigned long a, unsigned long b);
void fz_check_state(void);
uint32_t fz_check_frames(uint32_t n, uint8_t *cyl, uint32_t *tdc, uint32_t *pulse);

/* dg_fuzz_frames.c: frames through dg_comm_rx, and the frame events */
fz_rx_t fz_feed(uint32_t id, const uint8_t *data, uint32_t len, int clean);
fz_rx_t fz_feed_protected(uint32_t k, uint8_t *data, uint32_t delta, int raw_counter, uint8_t nibble, int clean);
fz_rx_t fz_send_tooth(uint32_t t_us, uint8_t count, uint8_t gap, int clean);
void fz_send_cam(uint32_t t_us, int clean);
void fz_send_sensors(uint16_t boost, uint32_t t_us, int clean);
void fz_send_reference(uint8_t governor, uint16_t target, uint16_t ramp, int clean);
uint32_t fz_event_time(fz_reader_t *r, int absolute);
void ev_crank_tooth(fz_reader_t *r);
void ev_cam(fz_reader_t *r);
void ev_sensors(fz_reader_t *r);
void ev_reference(fz_reader_t *r);
void ev_payload(fz_reader_t *r);
void ev_raw(fz_reader_t *r);
void ev_burst(fz_reader_t *r);
void ev_check(void);
void ev_time(fz_reader_t *r);

/* dg_fuzz_decoder.c: the decoder's entry points called directly */
void ev_decoder_tooth(fz_reader_t *r);
void ev_decoder_cam(fz_reader_t *r);
void ev_decoder_lost(fz_reader_t *r);

/* dg_fuzz_recover.c: the clean stream after the fuzz; governing must resume */
void fz_recover(uint8_t law, uint8_t start);

/* dg_fuzz_xcp*.c: the XCP slaves (the ECU's, and the harness's own over its own memory), opcode 15 */
extern unsigned long long st_xcp_frames;
extern unsigned long long st_xcp_positive;
extern unsigned long long st_xcp_refused;
extern unsigned long long st_xcp_commits;
extern unsigned long long st_xcp_dtos;
void fz_xcp_reset(void);
void ev_xcp(fz_reader_t *r);
void fz_xcp_finish(void);

/* --- the wheel: positions 0 .. 2E-1 of the cycle (rev = q / E, tooth = q % E) ---------------- */

static inline uint32_t wheel_edges(void)
{
    return dg_cal.crank.teeth - dg_cal.crank.missing;
}

/* pitches from the edge at q to the next edge */
static inline uint32_t wheel_pitches(uint32_t q)
{
    return ((q % wheel_edges()) == (wheel_edges() - 1U)) ? (dg_cal.crank.missing + 1U) : 1U;
}

/* the cam edge comes half a pitch after this position's tooth */
static inline int wheel_cam_after(uint32_t q)
{
    return (q == (wheel_edges() + dg_cal.crank.cam_tooth)) ? 1 : 0;
}

/* the cycle angle of the tooth at q, 0.1 deg */
static inline uint32_t wheel_angle(uint32_t q)
{
    const uint32_t e = wheel_edges();
    const uint32_t pitch = 3600U / dg_cal.crank.teeth;
    return (dg_cal.crank.first_tooth_deg10 + (q % e) * pitch + 3600U * (q / e)) % 7200U;
}

static inline int wheel_is_ctrl(uint32_t q)
{
    const uint32_t a = wheel_angle(q) + 7200U - (dg_cal.crank.ctrl_phase_deg10 % 7200U);
    return ((a % dg_cal.crank.ctrl_interval_deg10) == 0U) ? 1 : 0;
}

/* the TDC a control point at q prepares: the next TDC, 60 deg ahead */
static inline uint32_t wheel_tdc(uint32_t q)
{
    return ((wheel_angle(q) + 600U) / 1200U % 6U) * 1200U;
}


#endif /* DG_FUZZ_H */
