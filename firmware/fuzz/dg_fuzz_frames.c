/* dieselgov fuzz target: the CAN frame events (see dg_fuzz.c): frames through dg_comm_rx with a
 * valid E2E header or raw, bursts of wheel teeth, the background check, the clock. */
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "dg_can.h"
#include "dg_comm.h"
#include "dg_ecu.h"
#include "dg_fuzz.h"
#include "dg_fuzz_xcp.h"
#include "dg_status.h"

/* --- feeding frames --------------------------------------------------------------------------- */

fz_rx_t fz_feed(uint32_t id, const uint8_t *data, uint32_t len, int clean)
{
    fz_rx_t r;
    const int32_t u_max = dg_cal.u_max; /* a step uses it; the calibration switch comes after */
    const uint32_t steps = fz.ecu.steps;
    (void)memset(&r, 0, sizeof(r));
    (void)memset(fz_out, 0xA5, sizeof(fz_out));
    r.n = dg_comm_rx(&fz.comm, &fz.ecu, id, data, len, fz_out);
    if (fz.ecu.steps != steps) {
        fz.u_max_step = u_max;
    }
    if (clean != 0) {
        st_frames_clean++;
    } else {
        st_frames_fuzz++;
    }
    r.inj = fz_check_frames(r.n, &r.cyl, &r.tdc, &r.pulse);
    if ((r.n != 0U) && (fz.xcp_cmd == 0U)) {
        fz.ctrl_frames++;
    }
    fz_check_state();
    fz_xcp_ecu_after_frame();
    return r;
}

/* A frame of receive slot k with a valid E2E header: counter is the slot's next counter moved by
 * delta - 1 (delta 1: the next one), or the raw nibble when raw_counter. */
fz_rx_t fz_feed_protected(uint32_t k, uint8_t *data, uint32_t delta, int raw_counter, uint8_t nibble, int clean)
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
    dg_comm_protect(fz_rx_ids[k], counter, data);
    return fz_feed(fz_rx_ids[k], data, 8U, clean);
}

fz_rx_t fz_send_tooth(uint32_t t_us, uint8_t count, uint8_t gap, int clean)
{
    struct dg_can_crank_tooth_t f;
    uint8_t d[8];
    (void)memset(&f, 0, sizeof(f));
    f.gap_flag = gap;
    f.tooth_count = count;
    f.edge_time = t_us;
    (void)dg_can_crank_tooth_pack(d, &f, 8U);
    fz.tooth_count = count;
    return fz_feed_protected(0U, d, 1U, 0, 0U, clean);
}

void fz_send_cam(uint32_t t_us, int clean)
{
    struct dg_can_cam_edge_t f;
    uint8_t d[8];
    (void)memset(&f, 0, sizeof(f));
    f.edge_time = t_us;
    (void)dg_can_cam_edge_pack(d, &f, 8U);
    (void)fz_feed_protected(1U, d, 1U, 0, 0U, clean);
}

void fz_send_sensors(uint16_t boost, uint32_t t_us, int clean)
{
    struct dg_can_engine_sensors_t f;
    uint8_t d[8];
    (void)memset(&f, 0, sizeof(f));
    f.boost_pressure = boost;
    f.sample_time = t_us;
    (void)dg_can_engine_sensors_pack(d, &f, 8U);
    (void)fz_feed_protected(2U, d, 1U, 0, 0U, clean);
}

void fz_send_reference(uint8_t governor, uint16_t target, uint16_t ramp, int clean)
{
    struct dg_can_speed_reference_t f;
    uint8_t d[8];
    (void)memset(&f, 0, sizeof(f));
    f.governor = governor;
    f.target_speed = target;
    f.ramp_rate = ramp;
    (void)dg_can_speed_reference_pack(d, &f, 8U);
    (void)fz_feed_protected(3U, d, 1U, 0, 0U, clean);
}

/* --- the fuzz events -------------------------------------------------------------------------- */

/* a time from the input: forward from now by dt (the clock moves), or (flag) any 32-bit value */
uint32_t fz_event_time(fz_reader_t *r, int absolute)
{
    if (absolute != 0) {
        return rd32(r);
    }
    fz.now += rd16(r);
    return fz.now;
}

void ev_crank_tooth(fz_reader_t *r)
{
    const uint8_t fl = rd8(r);
    struct dg_can_crank_tooth_t f;
    uint8_t d[8];
    (void)memset(&f, 0, sizeof(f));
    f.edge_time = fz_event_time(r, (fl & 0x80U) != 0U);
    f.tooth_count = (uint8_t)(fz.tooth_count + (((fl & 0x40U) != 0U) ? rd8(r) : 1U));
    f.gap_flag = (uint8_t)(fl & 1U);
    fz.tooth_count = f.tooth_count;
    (void)dg_can_crank_tooth_pack(d, &f, 8U);
    (void)fz_feed_protected(0U, d, ((fl & 0x20U) != 0U) ? (uint32_t)(rd8(r) % 16U) : 1U, (fl & 0x10U) != 0U,
                         (uint8_t)(fl >> 1), 0);
}

void ev_cam(fz_reader_t *r)
{
    const uint8_t fl = rd8(r);
    struct dg_can_cam_edge_t f;
    uint8_t d[8];
    (void)memset(&f, 0, sizeof(f));
    f.edge_time = fz_event_time(r, (fl & 0x80U) != 0U);
    (void)dg_can_cam_edge_pack(d, &f, 8U);
    (void)fz_feed_protected(1U, d, ((fl & 0x20U) != 0U) ? (uint32_t)(rd8(r) % 16U) : 1U, (fl & 0x10U) != 0U,
                         (uint8_t)(fl >> 1), 0);
}

void ev_sensors(fz_reader_t *r)
{
    const uint16_t boost = rd16(r);
    fz_send_sensors(boost, fz.now, 0);
}

void ev_reference(fz_reader_t *r)
{
    const uint8_t gov = rd8(r);
    const uint16_t target = rd16(r);
    const uint16_t ramp = rd16(r);
    fz_send_reference((uint8_t)(gov & 3U), target, ramp, 0);
}

/* any receive ID, fuzzed payload (bytes 2..7 and the high nibble of byte 1), valid E2E */
void ev_payload(fz_reader_t *r)
{
    const uint8_t sel = rd8(r);
    uint8_t d[8];
    uint32_t i;
    d[0] = 0U;
    d[1] = (uint8_t)(rd8(r) & 0xF0U);
    for (i = 2U; i < 8U; i++) {
        d[i] = rd8(r);
    }
    (void)fz_feed_protected(sel % FZ_RX_IDS, d, ((sel & 0x80U) != 0U) ? (uint32_t)((sel >> 2) % 16U) : 1U, 0, 0U, 0);
}

/* any ID, 0..8 bytes as they come (no E2E computed); the bytes in a buffer of exactly len bytes */
void ev_raw(fz_reader_t *r)
{
    const uint8_t sel = rd8(r);
    const uint8_t lb = rd8(r);
    uint32_t id;
    uint32_t len = lb % 9U;
    uint8_t *buf;
    uint32_t i;
    if (sel < 160U) {
        id = fz_rx_ids[sel % FZ_RX_IDS];
    } else if (sel < 240U) {
        id = fz_other_ids[sel % FZ_OTHER_IDS];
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
    (void)fz_feed(id, ((len == 0U) && ((lb & 0x80U) != 0U)) ? NULL : buf, len, 0);
    free(buf);
}

/* n teeth of the wheel at a constant period, from the position after the last burst's (or
 * a fuzzed one), the cam edge in place unless told otherwise, all valid frames */
void ev_burst(fz_reader_t *r)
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
            fz_send_cam(fz.now + period / 2U, 0);
        }
        fz.now += period * wheel_pitches(q);
        fz.q = (q + 1U) % (2U * wheel_edges());
        (void)fz_send_tooth(fz.now, (uint8_t)(fz.tooth_count + 1U), (uint8_t)((fz.q % wheel_edges()) == 0U), 0);
        if (((fl & 0x02U) != 0U) && (wheel_is_ctrl(fz.q) != 0)) {
            fz_send_sensors(FZ_BOOST, fz.now, 0);
        }
    }
}

void ev_check(void)
{
    uint8_t cyl = 0U;
    uint32_t tdc = 0U;
    uint32_t pulse = 0U;
    uint32_t n;
    (void)memset(fz_out, 0xA5, sizeof(fz_out));
    n = dg_comm_background(&fz.comm, &fz.ecu, fz.now, fz_out); /* dg_ecu_check, and EcuMode when due */
    if (n > 1U) {
        fz_fail("dg_comm_background returned more than one frame", n, 1U);
    }
    if ((n == 1U) && (fz_out[0].id != DG_CAN_ECU_MODE_FRAME_ID)) {
        fz_fail("dg_comm_background sent a frame other than EcuMode", fz_out[0].id, 0U);
    }
    (void)fz_check_frames(n, &cyl, &tdc, &pulse);
    fz_xcp_ecu_after_frame();
    if ((fz.ecu.status & ~FZ_FAULT_MASK) != 0U) {
        fz_fail("the background check left undefined bits", fz.ecu.status, FZ_FAULT_MASK);
    }
    fz_check_state();
}

void ev_time(fz_reader_t *r)
{
    const uint16_t dt = rd16(r);
    const uint8_t shift = rd8(r);
    fz.now += (uint32_t)dt << (shift % 17U);
}
