/* dieselgov fuzz target: the ECU's CAN frame handlers and the crank/cam decoder under libFuzzer.
 *
 * The input is a short header and then a sequence of events, each an opcode byte and its
 * arguments (missing bytes read as 0, so every input is valid):
 *
 *   header   select (byte 0: governor law, warm start, the clean stream's law), the warm start's
 *            fuel (byte 1), the initial timer value (bytes 2..5), the clean stream's start
 *            position on the wheel (byte 6)
 *   frames   a frame for one of the ECU's receive IDs with a valid E2E CRC and alive counter
 *            computed here (CrankTooth, CamEdge, EngineSensors, SpeedReference with fuzzed
 *            signals; or any of them with fuzzed payload bytes), or a raw frame (any ID, 0..8
 *            bytes, CRC as it comes: almost always refused), all through dg_comm_rx
 *   burst    1..128 crank teeth of a 60-2 wheel at a fuzzed constant period, with the cam edge
 *            where it belongs (or not), as valid frames: a fast way to a synchronised decoder
 *   decoder  dg_crank_tooth, dg_crank_cam, dg_crank_lost called directly on the ECU's decoder
 *   check    dg_comm_background(now): the background check (stall, reference age) and EcuMode when due
 *   time     the harness clock advanced (by up to 2^32 - 1 us: the timer wraps)
 *
 * After every event the invariants below are checked; a violation prints what was wrong and
 * aborts (libFuzzer saves the input). Then a clean, E2E-valid stream of an engine turning at a
 * constant 1200 r/min follows, its times continuing forward from the last fuzz time, and the
 * ECU must govern again before it ends (see recover()).
 *
 * Invariants (after every event; for every frame the ECU returns):
 *   - dg_comm_rx returns at most DG_COMM_TX_FRAMES frames (out[] is exactly that long: ASan
 *     catches a write past it), each an ECU transmit ID, 8 bytes, with a valid E2E CRC;
 *   - fuel: 0 <= last.u <= last.u_lmt <= dg_cal.u_max; an InjectorCommand names a cylinder 1..6,
 *     the TDC of that cylinder in the firing order, pulse width 0 exactly when last.u is 0 and at
 *     most dg_cal.pulse_max_us, SOI within the DBC's range;
 *   - the status words (ECU, decoder, governor, the EcuMode frame's FaultWord) hold only
 *     defined DG_FAULT_* bits; the mode (last.mode, EcuMode.Mode) is a defined DG_MODE_*.
 *
 * Deterministic: no clock, no random numbers; the state is rebuilt from zero for every input.
 */
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "dg_can.h"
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
static const uint32_t rx_ids[FZ_RX_IDS] = {
    DG_CAN_CRANK_TOOTH_FRAME_ID, DG_CAN_CAM_EDGE_FRAME_ID, DG_CAN_ENGINE_SENSORS_FRAME_ID,
    DG_CAN_SPEED_REFERENCE_FRAME_ID,
};
/* IDs a raw frame may take besides the receive IDs: the ECU's own, the bench's, the extremes */
#define FZ_OTHER_IDS 6U
static const uint32_t other_ids[FZ_OTHER_IDS] = {
    DG_CAN_INJECTOR_COMMAND_FRAME_ID, DG_CAN_ECU_STATUS_FRAME_ID, DG_CAN_ECU_MODE_FRAME_ID,
    DG_CAN_PLANT_TRUTH_FRAME_ID, 0x000U, 0x7FFU,
};

typedef struct {
    const uint8_t *p;
    size_t n;
    size_t i;
} fz_reader_t;

static uint8_t rd8(fz_reader_t *r)
{
    return (r->i < r->n) ? r->p[r->i++] : 0U;
}

static uint16_t rd16(fz_reader_t *r)
{
    const uint16_t lo = rd8(r);
    return (uint16_t)(lo | (uint16_t)((uint16_t)rd8(r) << 8));
}

static uint32_t rd32(fz_reader_t *r)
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
} fz_t;

static fz_t fz;
static dg_frame_t out[DG_COMM_TX_FRAMES];

/* Statistics over the process (written at exit when DG_FUZZ_STATS names a file). */
static unsigned long long st_inputs;
static unsigned long long st_frames_fuzz;
static unsigned long long st_frames_clean;
static unsigned long long st_decoder_calls;
static unsigned long long st_recover_steps; /* clean control steps until governing resumed */
static unsigned long long st_recover_worst;
static unsigned long long st_not_recovered;

static int trace; /* DG_FUZZ_TRACE set: one line per input on stderr (the state the fuzz left, recovery);
                     DG_FUZZ_TRACE=2: and one per control point of the clean stream */

static unsigned long long st_findings;

/* A finding: abort (libFuzzer keeps the input); the coverage build (DG_FUZZ_COVERAGE) counts it
 * and goes on, so that one bad input does not lose the profile of the others. */
static void finding(void)
{
#if defined(DG_FUZZ_COVERAGE)
    st_findings++;
#else
    abort();
#endif
}

static void fail(const char *what, unsigned long a, unsigned long b)
{
    (void)fprintf(stderr, "dg_fuzz: invariant violated: %s (%lu, %lu)\n", what, a, b);
    finding();
}

/* --- the wheel: positions 0 .. 2E-1 of the cycle (rev = q / E, tooth = q % E) ---------------- */

static uint32_t wheel_edges(void)
{
    return dg_cal.crank.teeth - dg_cal.crank.missing;
}

/* pitches from the edge at q to the next edge */
static uint32_t wheel_pitches(uint32_t q)
{
    return ((q % wheel_edges()) == (wheel_edges() - 1U)) ? (dg_cal.crank.missing + 1U) : 1U;
}

/* the cam edge comes half a pitch after this position's tooth */
static int wheel_cam_after(uint32_t q)
{
    return (q == (wheel_edges() + dg_cal.crank.cam_tooth)) ? 1 : 0;
}

/* the cycle angle of the tooth at q, 0.1 deg */
static uint32_t wheel_angle(uint32_t q)
{
    const uint32_t e = wheel_edges();
    const uint32_t pitch = 3600U / dg_cal.crank.teeth;
    return (dg_cal.crank.first_tooth_deg10 + (q % e) * pitch + 3600U * (q / e)) % 7200U;
}

static int wheel_is_ctrl(uint32_t q)
{
    const uint32_t a = wheel_angle(q) + 7200U - (dg_cal.crank.ctrl_phase_deg10 % 7200U);
    return ((a % dg_cal.crank.ctrl_interval_deg10) == 0U) ? 1 : 0;
}

/* the TDC a control point at q prepares: the next TDC, 60 deg ahead */
static uint32_t wheel_tdc(uint32_t q)
{
    return ((wheel_angle(q) + 600U) / 1200U % 6U) * 1200U;
}

/* --- checks ----------------------------------------------------------------------------------- */

static void check_state(void)
{
    const dg_ecu_t *e = &fz.ecu;
    if ((e->status & ~FZ_FAULT_MASK) != 0U) {
        fail("ECU status has undefined bits", e->status, FZ_FAULT_MASK);
    }
    if ((e->crank.status & ~FZ_FAULT_MASK) != 0U) {
        fail("decoder status has undefined bits", e->crank.status, FZ_FAULT_MASK);
    }
    if ((e->gov.status & ~FZ_FAULT_MASK) != 0U) {
        fail("governor status has undefined bits", e->gov.status, FZ_FAULT_MASK);
    }
    if (e->last.mode > DG_MODE_STOPPED) {
        fail("undefined mode", e->last.mode, 0U);
    }
    if ((e->last.u < 0) || (e->last.u > e->last.u_lmt) || (e->last.u_lmt > dg_cal.u_max)) {
        fail("fuel outside 0 <= u <= u_lmt <= u_max", (unsigned long)(long)e->last.u,
             (unsigned long)(long)e->last.u_lmt);
    }
}

/* Checks the frames one dg_comm_rx call returned; returns how many InjectorCommands it held
 * (*cyl, *tdc, *pulse: the last one's). */
static uint32_t check_frames(uint32_t n, uint8_t *cyl, uint32_t *tdc, uint32_t *pulse)
{
    uint32_t i;
    uint32_t inj = 0U;
    if (n > DG_COMM_TX_FRAMES) {
        fail("frame count above DG_COMM_TX_FRAMES", n, DG_COMM_TX_FRAMES);
    }
    for (i = 0U; i < n; i++) {
        dg_frame_t f = out[i];
        dg_frame_t g = f;
        if (f.len != 8U) {
            fail("frame length", f.id, f.len);
        }
        dg_comm_protect(g.id, (uint8_t)(g.data[1] & 0x0FU), g.data);
        if ((g.data[0] != f.data[0]) || ((f.data[1] & 0x0FU) > 14U)) {
            fail("frame E2E header", f.id, f.data[0]);
        }
        if (f.id == DG_CAN_INJECTOR_COMMAND_FRAME_ID) {
            struct dg_can_injector_command_t cmd;
            (void)dg_can_injector_command_unpack(&cmd, f.data, 8U);
            if ((cmd.cylinder < 1U) || (cmd.cylinder > 6U)) {
                fail("InjectorCommand cylinder", cmd.cylinder, 0U);
            }
            if ((cmd.tdc_angle % 1200U != 0U) || (cmd.tdc_angle >= 7200U) ||
                (dg_cal.firing_order[cmd.tdc_angle / 1200U] != cmd.cylinder)) {
                fail("InjectorCommand TDC does not belong to its cylinder", cmd.tdc_angle, cmd.cylinder);
            }
            if ((cmd.pulse_width > dg_cal.pulse_max_us) || ((cmd.pulse_width == 0U) != (fz.ecu.last.u == 0))) {
                fail("InjectorCommand pulse width", cmd.pulse_width, (unsigned long)(long)fz.ecu.last.u);
            }
            if ((cmd.soi < -600) || (cmd.soi > 300)) {
                fail("InjectorCommand SOI", (unsigned long)(long)cmd.soi, 0U);
            }
            inj++;
            *cyl = cmd.cylinder;
            *tdc = cmd.tdc_angle;
            *pulse = cmd.pulse_width;
        } else if (f.id == DG_CAN_ECU_MODE_FRAME_ID) {
            struct dg_can_ecu_mode_t md;
            (void)dg_can_ecu_mode_unpack(&md, f.data, 8U);
            if (md.mode > DG_MODE_STOPPED) {
                fail("EcuMode mode", md.mode, 0U);
            }
            if (((uint32_t)md.fault_word & ~FZ_FAULT_MASK) != 0U) {
                fail("EcuMode fault word has undefined bits", md.fault_word, FZ_FAULT_MASK);
            }
        } else if (f.id != DG_CAN_ECU_STATUS_FRAME_ID) {
            fail("frame with an ID the ECU does not send", f.id, 0U);
        }
    }
    if ((inj != 0U) && (inj != 2U)) {
        fail("InjectorCommand not sent twice", inj, n);
    }
    return inj;
}

/* --- feeding frames --------------------------------------------------------------------------- */

typedef struct {
    uint32_t n;      /* frames returned */
    uint32_t inj;    /* InjectorCommands among them */
    uint8_t cyl;
    uint32_t tdc;
    uint32_t pulse;
} fz_rx_t;

static fz_rx_t feed(uint32_t id, const uint8_t *data, uint32_t len, int clean)
{
    fz_rx_t r;
    (void)memset(&r, 0, sizeof(r));
    (void)memset(out, 0xA5, sizeof(out));
    r.n = dg_comm_rx(&fz.comm, &fz.ecu, id, data, len, out);
    if (clean != 0) {
        st_frames_clean++;
    } else {
        st_frames_fuzz++;
    }
    r.inj = check_frames(r.n, &r.cyl, &r.tdc, &r.pulse);
    if (r.n != 0U) {
        fz.ctrl_frames++;
    }
    check_state();
    return r;
}

/* A frame of receive slot k with a valid E2E header: counter is the slot's next counter moved by
 * delta - 1 (delta 1: the next one), or the raw nibble when raw_counter. */
static fz_rx_t feed_protected(uint32_t k, uint8_t *data, uint32_t delta, int raw_counter, uint8_t nibble, int clean)
{
    uint8_t counter;
    if (raw_counter != 0) {
        counter = (uint8_t)(nibble & 0x0FU); /* 15 included: refused by the firmware */
    } else {
        counter = (uint8_t)(((uint32_t)fz.counter[k] + delta) % 15U);
    }
    if (counter <= 14U) {
        fz.counter[k] = counter;
    }
    dg_comm_protect(rx_ids[k], counter, data);
    return feed(rx_ids[k], data, 8U, clean);
}

static fz_rx_t send_tooth(uint32_t t_us, uint8_t count, uint8_t gap, int clean)
{
    struct dg_can_crank_tooth_t f;
    uint8_t d[8];
    (void)memset(&f, 0, sizeof(f));
    f.gap_flag = gap;
    f.tooth_count = count;
    f.edge_time = t_us;
    (void)dg_can_crank_tooth_pack(d, &f, 8U);
    fz.tooth_count = count;
    return feed_protected(0U, d, 1U, 0, 0U, clean);
}

static void send_cam(uint32_t t_us, int clean)
{
    struct dg_can_cam_edge_t f;
    uint8_t d[8];
    (void)memset(&f, 0, sizeof(f));
    f.edge_time = t_us;
    (void)dg_can_cam_edge_pack(d, &f, 8U);
    (void)feed_protected(1U, d, 1U, 0, 0U, clean);
}

static void send_sensors(uint16_t boost, uint32_t t_us, int clean)
{
    struct dg_can_engine_sensors_t f;
    uint8_t d[8];
    (void)memset(&f, 0, sizeof(f));
    f.boost_pressure = boost;
    f.sample_time = t_us;
    (void)dg_can_engine_sensors_pack(d, &f, 8U);
    (void)feed_protected(2U, d, 1U, 0, 0U, clean);
}

static void send_reference(uint8_t governor, uint16_t target, uint16_t ramp, int clean)
{
    struct dg_can_speed_reference_t f;
    uint8_t d[8];
    (void)memset(&f, 0, sizeof(f));
    f.governor = governor;
    f.target_speed = target;
    f.ramp_rate = ramp;
    (void)dg_can_speed_reference_pack(d, &f, 8U);
    (void)feed_protected(3U, d, 1U, 0, 0U, clean);
}

/* --- the fuzz events -------------------------------------------------------------------------- */

/* a time from the input: forward from now by dt (the clock moves), or (flag) any 32-bit value */
static uint32_t event_time(fz_reader_t *r, int absolute)
{
    if (absolute != 0) {
        return rd32(r);
    }
    fz.now += rd16(r);
    return fz.now;
}

static void ev_crank_tooth(fz_reader_t *r)
{
    const uint8_t fl = rd8(r);
    struct dg_can_crank_tooth_t f;
    uint8_t d[8];
    (void)memset(&f, 0, sizeof(f));
    f.edge_time = event_time(r, (fl & 0x80U) != 0U);
    f.tooth_count = (uint8_t)(fz.tooth_count + (((fl & 0x40U) != 0U) ? rd8(r) : 1U));
    f.gap_flag = (uint8_t)(fl & 1U);
    fz.tooth_count = f.tooth_count;
    (void)dg_can_crank_tooth_pack(d, &f, 8U);
    (void)feed_protected(0U, d, ((fl & 0x20U) != 0U) ? (uint32_t)(rd8(r) % 16U) : 1U, (fl & 0x10U) != 0U,
                         (uint8_t)(fl >> 1), 0);
}

static void ev_cam(fz_reader_t *r)
{
    const uint8_t fl = rd8(r);
    struct dg_can_cam_edge_t f;
    uint8_t d[8];
    (void)memset(&f, 0, sizeof(f));
    f.edge_time = event_time(r, (fl & 0x80U) != 0U);
    (void)dg_can_cam_edge_pack(d, &f, 8U);
    (void)feed_protected(1U, d, ((fl & 0x20U) != 0U) ? (uint32_t)(rd8(r) % 16U) : 1U, (fl & 0x10U) != 0U,
                         (uint8_t)(fl >> 1), 0);
}

static void ev_sensors(fz_reader_t *r)
{
    const uint16_t boost = rd16(r);
    send_sensors(boost, fz.now, 0);
}

static void ev_reference(fz_reader_t *r)
{
    const uint8_t gov = rd8(r);
    const uint16_t target = rd16(r);
    const uint16_t ramp = rd16(r);
    send_reference((uint8_t)(gov & 3U), target, ramp, 0);
}

/* any receive ID, fuzzed payload (bytes 2..7 and the high nibble of byte 1), valid E2E */
static void ev_payload(fz_reader_t *r)
{
    const uint8_t sel = rd8(r);
    uint8_t d[8];
    uint32_t i;
    d[0] = 0U;
    d[1] = (uint8_t)(rd8(r) & 0xF0U);
    for (i = 2U; i < 8U; i++) {
        d[i] = rd8(r);
    }
    (void)feed_protected(sel % FZ_RX_IDS, d, ((sel & 0x80U) != 0U) ? (uint32_t)((sel >> 2) % 16U) : 1U, 0, 0U, 0);
}

/* any ID, 0..8 bytes as they come (no E2E computed); the bytes in a buffer of exactly len bytes */
static void ev_raw(fz_reader_t *r)
{
    const uint8_t sel = rd8(r);
    const uint8_t lb = rd8(r);
    uint32_t id;
    uint32_t len = lb % 9U;
    uint8_t *buf;
    uint32_t i;
    if (sel < 160U) {
        id = rx_ids[sel % FZ_RX_IDS];
    } else if (sel < 240U) {
        id = other_ids[sel % FZ_OTHER_IDS];
    } else {
        id = rd32(r);
    }
    buf = (uint8_t *)malloc((len != 0U) ? len : 1U);
    if (buf == NULL) {
        abort();
    }
    for (i = 0U; i < len; i++) {
        buf[i] = rd8(r);
    }
    (void)feed(id, ((len == 0U) && ((lb & 0x80U) != 0U)) ? NULL : buf, len, 0);
    free(buf);
}

/* n teeth of the wheel at a constant period, from the position after the last burst's (or
 * a fuzzed one), the cam edge in place unless told otherwise, all valid frames */
static void ev_burst(fz_reader_t *r)
{
    const uint8_t fl = rd8(r);
    const uint32_t n = 1U + (uint32_t)(rd8(r) % 128U);
    const uint32_t period = 200U + (uint32_t)rd16(r);
    uint32_t i;
    if ((fz.have_q == 0U) || ((fl & 0x80U) != 0U)) {
        fz.q = (uint32_t)rd8(r) % (2U * wheel_edges());
        fz.have_q = 1U;
    }
    for (i = 0U; i < n; i++) {
        const uint32_t q = fz.q;
        if ((wheel_cam_after(q) != 0) && ((fl & 0x01U) == 0U)) {
            send_cam(fz.now + period / 2U, 0);
        }
        fz.now += period * wheel_pitches(q);
        fz.q = (q + 1U) % (2U * wheel_edges());
        (void)send_tooth(fz.now, (uint8_t)(fz.tooth_count + 1U), (uint8_t)((fz.q % wheel_edges()) == 0U), 0);
        if (((fl & 0x02U) != 0U) && (wheel_is_ctrl(fz.q) != 0)) {
            send_sensors(FZ_BOOST, fz.now, 0);
        }
    }
}

static void ev_decoder_tooth(fz_reader_t *r)
{
    const uint8_t fl = rd8(r);
    (void)dg_crank_tooth(&fz.ecu.crank, event_time(r, (fl & 0x80U) != 0U));
    st_decoder_calls++;
    check_state();
}

static void ev_decoder_cam(fz_reader_t *r)
{
    const uint8_t fl = rd8(r);
    dg_crank_cam(&fz.ecu.crank, event_time(r, (fl & 0x80U) != 0U));
    st_decoder_calls++;
    check_state();
}

static void ev_decoder_lost(fz_reader_t *r)
{
    const uint8_t fl = rd8(r);
    dg_crank_lost(&fz.ecu.crank, ((fl & 0x80U) != 0U) ? rd32(r) : (uint32_t)(fl & 0x7FU));
    st_decoder_calls++;
    check_state();
}

static void ev_check(void)
{
    uint8_t cyl = 0U;
    uint32_t tdc = 0U;
    uint32_t pulse = 0U;
    uint32_t n;
    (void)memset(out, 0xA5, sizeof(out));
    n = dg_comm_background(&fz.comm, &fz.ecu, fz.now, out); /* dg_ecu_check, and EcuMode when due */
    if (n > 1U) {
        fail("dg_comm_background returned more than one frame", n, 1U);
    }
    if ((n == 1U) && (out[0].id != DG_CAN_ECU_MODE_FRAME_ID)) {
        fail("dg_comm_background sent a frame other than EcuMode", out[0].id, 0U);
    }
    (void)check_frames(n, &cyl, &tdc, &pulse);
    if ((fz.ecu.status & ~FZ_FAULT_MASK) != 0U) {
        fail("the background check left undefined bits", fz.ecu.status, FZ_FAULT_MASK);
    }
    check_state();
}

static void ev_time(fz_reader_t *r)
{
    const uint16_t dt = rd16(r);
    const uint8_t shift = rd8(r);
    fz.now += (uint32_t)dt << (shift % 17U);
}

/* --- the clean stream ------------------------------------------------------------------------- */

/* us from the clean stream's start to the edge pitches * (1/2 if half) after it, at FZ_RPM */
static uint32_t clean_time(uint64_t half_pitches)
{
    return (uint32_t)((half_pitches * 30000000ULL) / ((uint64_t)FZ_RPM * dg_cal.crank.teeth));
}

/* Governing must resume after the garbage stops.
 *
 * The stream: from the wheel position start_q, times from now + 1 ms forward; each tooth a
 * CrankTooth frame with the next ToothCount and alive counter of the harness's own senders (as
 * a real plant continues), the cam edge once per cycle, at every control point an EngineSensors
 * frame and a background check, a SpeedReference (FZ_REF_RPM, ramp FZ_RAMP_RPM_S, the law from
 * the header) at the start and once per cycle.
 *
 * What is asserted, and why no more: every control point of the last FZ_CHECK_CYCLES of the
 * FZ_CLEAN_CYCLES cycles returns the full set of frames (two InjectorCommands, EcuStatus, EcuMode)
 * for the cylinder whose TDC comes next (the true one, from the wheel position), with a pulse
 * width > 0, in closed loop; no other tooth of those cycles returns a frame. Not asserted
 * earlier: the first clean frame of each ID may be refused (a counter jump from whatever the
 * fuzz left resynchronises the receiver, the next frame passes), the first ToothCount may tell the
 * decoder of lost teeth, the decoder must leave whatever state the fuzz left it in, find the gap
 * and then the cam edge (from a clean state up to 1.5 cycles; from a fuzzed one 3.5 cycles have
 * been seen), the first control point only re-arms h, and only then does the reference ramp, from
 * wherever the fuzz left it (0 .. 2000 r/min) at 2000 r/min/s (up to 0.63 s, 6.3 cycles at 1200
 * r/min): governing is required from cycle 12 of 14. The reference lies above the engine's speed,
 * so the law's move is positive and the fuel must be too once the reference has come near (at the
 * reference itself a law may rest at zero fuel). */
static void recover(uint8_t law, uint8_t start)
{
    const uint32_t e2 = 2U * wheel_edges();
    const uint32_t t0 = fz.now + 1000U;
    const uint32_t total = FZ_CLEAN_CYCLES * e2;
    const uint32_t check_from = (FZ_CLEAN_CYCLES - FZ_CHECK_CYCLES) * e2;
    uint64_t half = 0U; /* half pitches since the start */
    uint32_t q = (uint32_t)start % e2;
    uint32_t i;
    uint32_t first_good = UINT32_MAX; /* clean control steps before the first good one */
    uint32_t ctrl_steps = 0U;
    send_reference(law, (uint16_t)(FZ_REF_RPM * 8U), (uint16_t)(FZ_RAMP_RPM_S * 8U), 1);
    send_sensors(FZ_BOOST, t0, 1);
    for (i = 0U; i < total; i++) {
        fz_rx_t rx;
        uint32_t t;
        if (wheel_cam_after(q) != 0) {
            send_cam(t0 + clean_time(half + 1U), 1);
        }
        half += 2U * wheel_pitches(q);
        q = (q + 1U) % e2;
        t = t0 + clean_time(half);
        rx = send_tooth(t, (uint8_t)(fz.tooth_count + 1U), (uint8_t)((q % wheel_edges()) == 0U), 1);
        fz.now = t;
        if (wheel_is_ctrl(q) != 0) {
            const int good = (rx.n == 4U) && (rx.inj == 2U) && (rx.cyl == dg_cal.firing_order[wheel_tdc(q) / 1200U]) &&
                             (rx.tdc == wheel_tdc(q)) && (rx.pulse > 0U) && (fz.ecu.last.mode == DG_MODE_CLOSED);
            if ((good != 0) && (first_good == UINT32_MAX)) {
                first_good = ctrl_steps;
            } else if (good == 0) {
                first_good = UINT32_MAX;
            } else {
                /* still good */
            }
            if ((DG_FUZZ_RECOVERY != 0) && (i >= check_from) && (good == 0)) {
                (void)fprintf(stderr,
                              "dg_fuzz: governing did not resume: clean tooth %u (cycle %u), frames %u, injections %u, "
                              "cylinder %u (expected %u), TDC %u (expected %u), pulse %u, mode %u, u %ld, u_lmt %ld, "
                              "ref %ld, x %ld, status 0x%lx; decoder: synced %u, phase %u, last period %lu us "
                              "(true %lu), rejected %lu; comm: bad CRC %lu, bad counter %lu\n",
                              (unsigned)i, (unsigned)(i / e2), (unsigned)rx.n, (unsigned)rx.inj, (unsigned)rx.cyl,
                              (unsigned)dg_cal.firing_order[wheel_tdc(q) / 1200U], (unsigned)rx.tdc,
                              (unsigned)wheel_tdc(q), (unsigned)rx.pulse, (unsigned)fz.ecu.last.mode,
                              (long)fz.ecu.last.u, (long)fz.ecu.last.u_lmt, (long)fz.ecu.in.ref_x,
                              (long)fz.ecu.last.x, (unsigned long)fz.ecu.status, (unsigned)fz.ecu.crank.synced,
                              (unsigned)fz.ecu.crank.phase_known, (unsigned long)fz.ecu.crank.last_period_us,
                              (unsigned long)clean_time(2U), (unsigned long)fz.ecu.crank.rejected,
                              (unsigned long)fz.comm.bad_crc, (unsigned long)fz.comm.bad_counter);
                finding();
            }
            if (trace > 1) {
                (void)fprintf(stderr, "dg_fuzz: clean step %u (tooth %u): frames %u, cylinder %u (expected %u), pulse %u, "
                              "mode %u, ref %ld, x %ld, u %ld, synced %u, phase %u, status 0x%lx\n",
                              (unsigned)ctrl_steps, (unsigned)i, (unsigned)rx.n, (unsigned)rx.cyl,
                              (unsigned)dg_cal.firing_order[wheel_tdc(q) / 1200U], (unsigned)rx.pulse,
                              (unsigned)fz.ecu.last.mode, (long)fz.ecu.in.ref_x, (long)fz.ecu.last.x,
                              (long)fz.ecu.last.u, (unsigned)fz.ecu.crank.synced, (unsigned)fz.ecu.crank.phase_known,
                              (unsigned long)fz.ecu.status);
            }
            ctrl_steps++;
            send_sensors(FZ_BOOST, t, 1);
            ev_check();
        } else if ((DG_FUZZ_RECOVERY != 0) && (i >= check_from) && (rx.n != 0U)) {
            fail("a control step at a tooth that is no control point", i, rx.n);
        } else {
            /* a plain tooth */
        }
        if ((i % e2) == (e2 - 1U)) {
            send_reference(law, (uint16_t)(FZ_REF_RPM * 8U), (uint16_t)(FZ_RAMP_RPM_S * 8U), 1);
        }
    }
    if (trace != 0) {
        (void)fprintf(stderr, "dg_fuzz: clean stream: governed from control step %lu of %lu\n",
                      (unsigned long)first_good, (unsigned long)ctrl_steps);
    }
    if (first_good == UINT32_MAX) {
        st_not_recovered++; /* only where the assertion is off (DG_FUZZ_RECOVERY=0, coverage) */
    } else {
        st_recover_steps += first_good;
        if (first_good > st_recover_worst) {
            st_recover_worst = first_good;
        }
    }
}

/* --- libFuzzer entry points ------------------------------------------------------------------- */

static void write_stats(void)
{
    const char *path = getenv("DG_FUZZ_STATS");
    FILE *f;
    if ((path == NULL) || (path[0] == '\0')) {
        return;
    }
    f = fopen(path, "w");
    if (f == NULL) {
        return;
    }
    (void)fprintf(f, "inputs %llu\nframes_fuzz %llu\nframes_clean %llu\ndecoder_calls %llu\n"
                     "recover_steps_total %llu\nrecover_steps_worst %llu\nnot_recovered %llu\nfindings %llu\n"
                     "clean_steps %u\nchecked_from_step %u\n",
                  st_inputs, st_frames_fuzz, st_frames_clean, st_decoder_calls, st_recover_steps,
                  st_recover_worst, st_not_recovered, st_findings, (unsigned)(6U * FZ_CLEAN_CYCLES),
                  (unsigned)(6U * (FZ_CLEAN_CYCLES - FZ_CHECK_CYCLES)));
    (void)fclose(f);
}

int LLVMFuzzerInitialize(int *argc, char ***argv);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    (void)argc;
    (void)argv;
    (void)atexit(write_stats);
    {
        const char *tr = getenv("DG_FUZZ_TRACE");
        trace = (tr == NULL) ? 0 : ((tr[0] == '2') ? 2 : 1);
    }
    return 0;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    fz_reader_t r;
    uint8_t h0;
    uint8_t law;
    uint8_t select;
    uint8_t start;
    r.p = data;
    r.n = size;
    r.i = 0U;
    st_inputs++;
    if ((st_inputs % 1024U) == 0U) {
        write_stats(); /* a crash ends the process without atexit: the figures lag by < 1024 inputs */
    }
    (void)memset(&fz, 0, sizeof(fz));
    h0 = rd8(&r);
    select = (uint8_t)((h0 % 3U == 1U) ? DG_GOV_PID : ((h0 % 3U == 2U) ? DG_GOV_DOLMPC : DG_GOV_DOLMMPC));
    law = (uint8_t)((h0 >> 3) & 1U);
    dg_ecu_init(&fz.ecu, select);
    dg_comm_init(&fz.comm);
    fz.comm.governor = (uint8_t)((select == DG_GOV_PID) ? 1U : 0U);
    {
        const uint8_t fuel = rd8(&r);
        if ((h0 & 0x04U) != 0U) {
            dg_ecu_warm_start(&fz.ecu, (int32_t)(((int64_t)dg_cal.u_max * fuel) / 255));
        }
    }
    fz.now = rd32(&r);
    start = rd8(&r);
    check_state();
    while (r.i < r.n) {
        const uint8_t op = rd8(&r);
        switch (op % 16U) {
        case 0U:
        case 1U:
        case 2U:
            ev_crank_tooth(&r);
            break;
        case 3U:
            ev_cam(&r);
            break;
        case 4U:
            ev_sensors(&r);
            break;
        case 5U:
            ev_reference(&r);
            break;
        case 6U:
            ev_payload(&r);
            break;
        case 7U:
            ev_raw(&r);
            break;
        case 8U:
        case 9U:
            ev_burst(&r);
            break;
        case 10U:
            ev_decoder_tooth(&r);
            break;
        case 11U:
            ev_decoder_cam(&r);
            break;
        case 12U:
            ev_decoder_lost(&r);
            break;
        case 13U:
            ev_check();
            break;
        default:
            ev_time(&r);
            break;
        }
    }
    if (trace != 0) {
        const dg_comm_t *c = &fz.comm;
        (void)fprintf(stderr,
                      "dg_fuzz: input of %lu bytes: frames accepted %lu (bad ID %lu, length %lu, CRC %lu, counter %lu, "
                      "value %lu), control steps %lu, frames sent at %lu; decoder synced %u phase %u, mode %u, "
                      "status 0x%lx\n",
                      (unsigned long)size, (unsigned long)c->accepted, (unsigned long)c->bad_id,
                      (unsigned long)c->bad_length, (unsigned long)c->bad_crc, (unsigned long)c->bad_counter,
                      (unsigned long)c->bad_value, (unsigned long)fz.ecu.steps, (unsigned long)fz.ctrl_frames,
                      (unsigned)fz.ecu.crank.synced, (unsigned)fz.ecu.crank.phase_known, (unsigned)fz.ecu.last.mode,
                      (unsigned long)fz.ecu.status);
    }
    recover(law, start);
    return 0;
}
