/* dieselgov firmware: CAN frames in and out of the ECU application (see dg_comm.h). */
#include <string.h>

#include "dg_can.h"
#include "dg_can_map.h"
#include "dg_comm.h"
#include "dg_fixed.h"
#include "dg_status.h"

/* Scaling and overflow: every conversion of a raw signal value is a generated macro of dg_can_map.h
 * (codegen/can_c.py, from the DBC's scales; its comment holds the proof). SpeedReference's target
 * and ramp rate (raw at most their DBC [maximum], checked first) go to Q DG_F_X by a left shift that
 * stays below 2^31: the shift must lie in [0, its generated _SHIFT_MAX]. */
#if (DG_F_X < DG_CAN_SPEED_REFERENCE_TARGET_SPEED_FRAC) || \
    (DG_CAN_SPEED_REFERENCE_TARGET_SPEED_TO_X_SHIFT > DG_CAN_SPEED_REFERENCE_TARGET_SPEED_TO_X_SHIFT_MAX)
#error "dg_comm.c: SpeedReference.TargetSpeed does not fit Q DG_F_X by a shift below 2^31"
#endif
#if (DG_F_X < DG_CAN_SPEED_REFERENCE_RAMP_RATE_FRAC) || \
    (DG_CAN_SPEED_REFERENCE_RAMP_RATE_TO_X_SHIFT > DG_CAN_SPEED_REFERENCE_RAMP_RATE_TO_X_SHIFT_MAX)
#error "dg_comm.c: SpeedReference.RampRate does not fit Q DG_F_X by a shift below 2^31"
#endif

/* EcuMode every its DBC cycle time (GenMsgCycleTime, the cantools-generated macro), from the background */
#define DG_COMM_MODE_CYCLE_US (DG_CAN_ECU_MODE_CYCLE_TIME_MS * 1000U)
#if (DG_CAN_ECU_MODE_CYCLE_TIME_MS == 0) || (DG_CAN_ECU_MODE_CYCLE_TIME_MS > 2000000)
#error "dg_comm.c: EcuMode needs a GenMsgCycleTime in (0, 2e6] ms in candb/engine.dbc (its timer differences are below 2^31 us)"
#endif

/* CRC-8 SAE J1850: polynomial 0x1D, MSB first; the caller applies start value and final XOR. */
/* CRC-8 SAE J1850 (polynomial 0x1D) of each byte value: the CRC takes one lookup per byte instead
 * of eight shifts (the budget: two frames sealed per governor step and one checked per telegraph
 * frame); tests hold it to the bitwise definition. */
static const uint8_t crc8_table[256] = {
    0x00U, 0x1DU, 0x3AU, 0x27U, 0x74U, 0x69U, 0x4EU, 0x53U, 0xE8U, 0xF5U, 0xD2U, 0xCFU,
    0x9CU, 0x81U, 0xA6U, 0xBBU, 0xCDU, 0xD0U, 0xF7U, 0xEAU, 0xB9U, 0xA4U, 0x83U, 0x9EU,
    0x25U, 0x38U, 0x1FU, 0x02U, 0x51U, 0x4CU, 0x6BU, 0x76U, 0x87U, 0x9AU, 0xBDU, 0xA0U,
    0xF3U, 0xEEU, 0xC9U, 0xD4U, 0x6FU, 0x72U, 0x55U, 0x48U, 0x1BU, 0x06U, 0x21U, 0x3CU,
    0x4AU, 0x57U, 0x70U, 0x6DU, 0x3EU, 0x23U, 0x04U, 0x19U, 0xA2U, 0xBFU, 0x98U, 0x85U,
    0xD6U, 0xCBU, 0xECU, 0xF1U, 0x13U, 0x0EU, 0x29U, 0x34U, 0x67U, 0x7AU, 0x5DU, 0x40U,
    0xFBU, 0xE6U, 0xC1U, 0xDCU, 0x8FU, 0x92U, 0xB5U, 0xA8U, 0xDEU, 0xC3U, 0xE4U, 0xF9U,
    0xAAU, 0xB7U, 0x90U, 0x8DU, 0x36U, 0x2BU, 0x0CU, 0x11U, 0x42U, 0x5FU, 0x78U, 0x65U,
    0x94U, 0x89U, 0xAEU, 0xB3U, 0xE0U, 0xFDU, 0xDAU, 0xC7U, 0x7CU, 0x61U, 0x46U, 0x5BU,
    0x08U, 0x15U, 0x32U, 0x2FU, 0x59U, 0x44U, 0x63U, 0x7EU, 0x2DU, 0x30U, 0x17U, 0x0AU,
    0xB1U, 0xACU, 0x8BU, 0x96U, 0xC5U, 0xD8U, 0xFFU, 0xE2U, 0x26U, 0x3BU, 0x1CU, 0x01U,
    0x52U, 0x4FU, 0x68U, 0x75U, 0xCEU, 0xD3U, 0xF4U, 0xE9U, 0xBAU, 0xA7U, 0x80U, 0x9DU,
    0xEBU, 0xF6U, 0xD1U, 0xCCU, 0x9FU, 0x82U, 0xA5U, 0xB8U, 0x03U, 0x1EU, 0x39U, 0x24U,
    0x77U, 0x6AU, 0x4DU, 0x50U, 0xA1U, 0xBCU, 0x9BU, 0x86U, 0xD5U, 0xC8U, 0xEFU, 0xF2U,
    0x49U, 0x54U, 0x73U, 0x6EU, 0x3DU, 0x20U, 0x07U, 0x1AU, 0x6CU, 0x71U, 0x56U, 0x4BU,
    0x18U, 0x05U, 0x22U, 0x3FU, 0x84U, 0x99U, 0xBEU, 0xA3U, 0xF0U, 0xEDU, 0xCAU, 0xD7U,
    0x35U, 0x28U, 0x0FU, 0x12U, 0x41U, 0x5CU, 0x7BU, 0x66U, 0xDDU, 0xC0U, 0xE7U, 0xFAU,
    0xA9U, 0xB4U, 0x93U, 0x8EU, 0xF8U, 0xE5U, 0xC2U, 0xDFU, 0x8CU, 0x91U, 0xB6U, 0xABU,
    0x10U, 0x0DU, 0x2AU, 0x37U, 0x64U, 0x79U, 0x5EU, 0x43U, 0xB2U, 0xAFU, 0x88U, 0x95U,
    0xC6U, 0xDBU, 0xFCU, 0xE1U, 0x5AU, 0x47U, 0x60U, 0x7DU, 0x2EU, 0x33U, 0x14U, 0x09U,
    0x7FU, 0x62U, 0x45U, 0x58U, 0x0BU, 0x16U, 0x31U, 0x2CU, 0x97U, 0x8AU, 0xADU, 0xB0U,
    0xE3U, 0xFEU, 0xD9U, 0xC4U
};

uint8_t dg_crc8_j1850(const uint8_t *data, uint32_t len, uint8_t start)
{
    uint8_t crc = start;
    uint32_t i;
    for (i = 0U; i < len; i++) {
        crc = crc8_table[(uint8_t)(crc ^ data[i])];
    }
    return crc;
}

/* The E2E CRC of a frame: over the data ID (low byte, high byte) then bytes 1..7. */
static uint8_t e2e_crc(uint32_t id, const uint8_t *data)
{
    uint8_t head[2];
    uint8_t crc;
    head[0] = (uint8_t)(id & 0xFFU);
    head[1] = (uint8_t)((id >> 8) & 0xFFU);
    crc = dg_crc8_j1850(head, 2U, 0xFFU);
    crc = dg_crc8_j1850(&data[1], 7U, crc);
    return (uint8_t)(crc ^ 0xFFU);
}

void dg_comm_protect(uint32_t id, uint8_t counter, uint8_t *data)
{
    data[1] = (uint8_t)((data[1] & 0xF0U) | (counter & 0x0FU));
    data[0] = e2e_crc(id, data);
}

void dg_comm_init(dg_comm_t *c)
{
    (void)memset(c, 0, sizeof(*c));
    dg_comm_xcp_init(&c->xcp);
}

static int32_t rx_index(uint32_t id)
{
    switch (id) {
    case DG_CAN_CRANK_TOOTH_FRAME_ID:
        return 0;
    case DG_CAN_CAM_EDGE_FRAME_ID:
        return 1;
    case DG_CAN_ENGINE_SENSORS_FRAME_ID:
        return 2;
    case DG_CAN_SPEED_REFERENCE_FRAME_ID:
        return 3;
    default:
        return -1;
    }
}

/* Counter check of profile 1: accept the first frame, then a step of 1..MAX_DELTA (counting the
 * lost frames); refuse a repeat, a bigger jump (and resynchronise on it) or the value 15. */
static uint32_t counter_ok(dg_comm_t *c, uint32_t k, uint8_t counter)
{
    /* the crank teeth tolerate longer gaps: their tooth count says exactly how many were lost; a cam
     * edge is checked by the decoder's count (it gives the phase only at the cam tooth), so any step */
    uint32_t max_delta = DG_COMM_MAX_DELTA;
    uint32_t delta;
    if (k == 0U) {
        max_delta = DG_COMM_MAX_DELTA_TOOTH;
    } else if (k == 1U) {
        max_delta = DG_COMM_MAX_DELTA_CAM;
    } else {
        /* the others: one lost frame bridged */
    }
    if (counter > 14U) {
        return 0U;
    }
    if (c->have[k] == 0U) {
        c->have[k] = 1U;
        c->counter[k] = counter;
        return 1U;
    }
    delta = ((uint32_t)counter + 15U - (uint32_t)c->counter[k]) % 15U;
    c->counter[k] = counter;
    if ((delta == 0U) || (delta > max_delta)) {
        return 0U;
    }
    if (c->lost < UINT32_MAX) {
        c->lost += delta - 1U;
    }
    return 1U;
}

static void count(uint32_t *v)
{
    if (*v < UINT32_MAX) {
        (*v)++;
    }
}

/* Seal an outgoing frame with the next alive counter of its slot (0..14, E2E profile 1) and the CRC. */
static void seal(dg_comm_t *c, uint32_t slot, dg_frame_t *f)
{
    dg_comm_protect(f->id, c->tx_counter[slot], f->data);
    c->tx_counter[slot] = (uint8_t)((c->tx_counter[slot] + 1U) % 15U);
}

/* Pack the EcuMode frame (md: the mode, the model and the fault word) into *f. */
static void tx_mode(dg_comm_t *c, const struct dg_can_ecu_mode_t *md, dg_frame_t *f)
{
    f->id = DG_CAN_ECU_MODE_FRAME_ID;
    f->len = 8U;
    (void)dg_can_ecu_mode_pack(f->data, md, 8U);
    seal(c, 2U, f);
}

/* Pack the outgoing frames of a governor step: the injection (if any) and EcuStatus, the step's
 * outputs; EcuMode goes from the background (dg_comm_background), the DAQ packets last. */
static uint32_t tx_step(dg_comm_t *c, const dg_ecu_t *e, const dg_injection_t *inj, dg_frame_t *out)
{
    uint32_t n = 0U;
    struct dg_can_ecu_status_t st = {0}; /* an initializer, not a call of memset: stores in line */
    int32_t speed8;
    int32_t fuel100;
    int32_t dist;
    if (inj->cylinder != 0U) {
        struct dg_can_injector_command_t cmd = {0};
        /* in the DBC's raw units (dg_can_map.h: the firmware's 0.1 deg and us times their generated
         * factors, each product proved to fit by codegen), saturated to the DBC's ranges (dg_formats.h) */
        const int32_t soi = inj->soi_deg10 * (int32_t)DG_CAN_INJECTOR_COMMAND_SOI_RAW_PER_DEG10;
        const uint32_t pulse = inj->pulse_us * DG_CAN_INJECTOR_COMMAND_PULSE_WIDTH_RAW_PER_US;
        const uint32_t tdc = inj->tdc_deg10 * DG_CAN_INJECTOR_COMMAND_TDC_ANGLE_RAW_PER_DEG10;
        cmd.cylinder = inj->cylinder;
        cmd.soi = (int16_t)dg_clamp32(soi, DG_CAN_INJECTOR_COMMAND_SOI_MIN, DG_CAN_INJECTOR_COMMAND_SOI_MAX);
        cmd.pulse_width = (uint16_t)((pulse > DG_CAN_INJECTOR_COMMAND_PULSE_WIDTH_MAX) ?
                                     DG_CAN_INJECTOR_COMMAND_PULSE_WIDTH_MAX : pulse);
        cmd.tdc_angle = (uint16_t)((tdc > DG_CAN_INJECTOR_COMMAND_TDC_ANGLE_MAX) ?
                                   DG_CAN_INJECTOR_COMMAND_TDC_ANGLE_MAX : tdc);
        out[n].id = DG_CAN_INJECTOR_COMMAND_FRAME_ID;
        out[n].len = 8U;
        (void)dg_can_injector_command_pack(out[n].data, &cmd, 8U);
        seal(c, 0U, &out[n]);
        n++;
        /* the command is sent twice, back to back, with consecutive counters: a lost frame then
         * does not cost the cylinder its fuel (the receiver uses the first valid one) */
        out[n] = out[n - 1U];
        seal(c, 0U, &out[n]);
        n++;
    }
    /* status in the DBC's raw units (dg_can_map.h: speed and disturbance by their fractional bits, fuel
     * by its raw steps per mg, in int64 from int32), saturated to the DBC */
    speed8 = dg_sat32(dg_requant((int64_t)e->last.x, DG_F_X, DG_CAN_ECU_STATUS_MEASURED_SPEED_FRAC));
    fuel100 = dg_sat32(dg_requant((int64_t)e->last.u * (int64_t)DG_CAN_ECU_STATUS_FUEL_MASS_RAW_PER_MG, DG_F_U, 0U));
    dist = dg_sat32(dg_requant((int64_t)e->last.z2, DG_F_D, DG_CAN_ECU_STATUS_OBSERVED_DISTURBANCE_FRAC));
    st.measured_speed = (uint16_t)dg_clamp32(speed8, (int32_t)DG_CAN_ECU_STATUS_MEASURED_SPEED_MIN,
                                             (int32_t)DG_CAN_ECU_STATUS_MEASURED_SPEED_MAX);
    st.observed_disturbance = (int16_t)dg_clamp32(dist, DG_CAN_ECU_STATUS_OBSERVED_DISTURBANCE_MIN,
                                                  DG_CAN_ECU_STATUS_OBSERVED_DISTURBANCE_MAX);
    st.fuel_mass = (uint16_t)dg_clamp32(fuel100, (int32_t)DG_CAN_ECU_STATUS_FUEL_MASS_MIN,
                                        (int32_t)DG_CAN_ECU_STATUS_FUEL_MASS_MAX);
    out[n].id = DG_CAN_ECU_STATUS_FRAME_ID;
    out[n].len = 8U;
    (void)dg_can_ecu_status_pack(out[n].data, &st, 8U);
    seal(c, 1U, &out[n]);
    n++;
    n += dg_comm_xcp_step(c, e, &out[n], DG_COMM_TX_FRAMES - n);
    return n;
}

uint32_t dg_comm_step(dg_comm_t *c, const dg_ecu_t *e, const dg_injection_t *inj, dg_frame_t *out)
{
    return tx_step(c, e, inj, out);
}

uint32_t dg_comm_rx(dg_comm_t *c, dg_ecu_t *e, uint32_t id, const uint8_t *data, uint32_t len, dg_frame_t *out)
{
    int32_t k = rx_index(id);
    uint32_t n = 0U;
    if ((id == DG_CAN_XCP_CMD_FRAME_ID) && (data != NULL) && (len <= 8U)) {
        /* XCP: its own checks (no E2E); any length up to 8 (a master may not pad) */
        return dg_comm_xcp_rx(&c->xcp, e->crank.last_t_us, data, len, out);
    }
    if (k < 0) {
        count(&c->bad_id);
        return 0U;
    }
    if ((len != 8U) || (data == NULL)) {
        count(&c->bad_length);
        return 0U;
    }
    if (e2e_crc(id, data) != data[0]) {
        count(&c->bad_crc);
        return 0U;
    }
    if (counter_ok(c, (uint32_t)k, (uint8_t)(data[1] & 0x0FU)) == 0U) {
        count(&c->bad_counter);
        return 0U;
    }
    switch (k) {
    case 0: {
        struct dg_can_crank_tooth_t f;
        dg_injection_t inj;
        (void)dg_can_crank_tooth_unpack(&f, data, 8U);
        count(&c->accepted);
        if (c->have_tooth_count != 0U) {
            uint32_t gap = ((uint32_t)f.tooth_count + DG_CAN_CRANK_TOOTH_TOOTH_COUNT_MODULO -
                            (uint32_t)c->tooth_count) % DG_CAN_CRANK_TOOTH_TOOTH_COUNT_MODULO;
            if (gap > 1U) {
                dg_crank_lost(&e->crank, gap - 1U); /* edges lost on the bus (modulo 256: dg_crank_track.c, T8) */
            }
        }
        c->tooth_count = f.tooth_count;
        c->have_tooth_count = 1U;
        if (dg_ecu_tooth(e, f.edge_time, &inj) != 0U) {
            n = tx_step(c, e, &inj, out);
        }
        break;
    }
    case 1: {
        struct dg_can_cam_edge_t f;
        (void)dg_can_cam_edge_unpack(&f, data, 8U);
        count(&c->accepted);
        dg_ecu_cam(e, f.edge_time);
        break;
    }
    case 2: {
        struct dg_can_engine_sensors_t f;
        (void)dg_can_engine_sensors_unpack(&f, data, 8U);
        count(&c->accepted);
        dg_ecu_set_boost(e, (uint32_t)f.boost_pressure * DG_CAN_ENGINE_SENSORS_BOOST_PRESSURE_PA_PER_RAW); /* -> Pa */
        break;
    }
    default: {
        /* SpeedReference.Governor's value to the firmware's law (generated from the registry's on_ecu laws) */
        static const uint8_t governor_law[DG_CAN_SPEED_REFERENCE_GOVERNOR_N_VALUES] =
            DG_CAN_SPEED_REFERENCE_GOVERNOR_LAWS;
        struct dg_can_speed_reference_t f;
        uint32_t target_q;
        uint32_t ramp_q;
        (void)dg_can_speed_reference_unpack(&f, data, 8U);
        /* the DBC's ranges, through the cantools-generated checks, and a Governor value that names a law */
        if ((!dg_can_speed_reference_target_speed_is_in_range(f.target_speed)) ||
            (!dg_can_speed_reference_ramp_rate_is_in_range(f.ramp_rate)) ||
            (!dg_can_speed_reference_governor_is_in_range(f.governor)) ||
            (f.governor >= DG_CAN_SPEED_REFERENCE_GOVERNOR_N_VALUES) ||
            (governor_law[f.governor] == DG_CAN_SPEED_REFERENCE_GOVERNOR_NO_LAW)) {
            count(&c->bad_value);
            e->status |= DG_FAULT_BAD_INPUT; /* refused as dg_ecu_set_reference refuses its values */
            break;
        }
        count(&c->accepted);
        /* raw -> Q F_X, formed unsigned: the DBC's [maximum] << the shift < 2^31 (checked above the functions) */
        target_q = (uint32_t)f.target_speed << DG_CAN_SPEED_REFERENCE_TARGET_SPEED_TO_X_SHIFT;
        ramp_q = (uint32_t)f.ramp_rate << DG_CAN_SPEED_REFERENCE_RAMP_RATE_TO_X_SHIFT;
        dg_ecu_set_reference(e, (int32_t)target_q, (int32_t)ramp_q);
        if (f.governor != c->governor) {
            c->governor = f.governor;
            /* the DBC's choice to the firmware's law (the generated table, checked above) */
            e->gov.select = governor_law[f.governor];
        }
        break;
    }
    }
    return n;
}

/* The background task at now_us: the ECU's check, then EcuMode when its DBC cycle time has passed
 * since the last one, or at once when the mode, the active model or the fault word differ from what
 * the last one carried (a change is on the bus within one background period; the cyclic count then
 * starts again). The first call sends one. Returns the frames to send (0 or 1) written to out.
 * Scaling and overflow: times are differences modulo 2^32; a difference above 2^31 (now_us before
 * the last one) restarts the count. */
uint32_t dg_comm_background(dg_comm_t *c, dg_ecu_t *e, uint32_t now_us, dg_frame_t *out)
{
    struct dg_can_ecu_mode_t md = {0};
    uint8_t mode;
    uint8_t model;
    uint16_t fault;
    uint32_t age;
    (void)dg_ecu_check(e, now_us);
    dg_comm_xcp_background(c, e, now_us);
    mode = (uint8_t)(e->last.mode & 7U);
    model = (uint8_t)(e->last.table & 7U);
    fault = (uint16_t)(e->status & 0xFFFFU);
    age = now_us - c->mode_t_us;
    if (age >= 0x80000000UL) {
        c->mode_t_us = now_us; /* the clock went back: count from here */
        age = 0U;
    }
    if ((c->have_mode != 0U) && (age < DG_COMM_MODE_CYCLE_US) && (mode == c->mode_sent) &&
        (model == c->model_sent) && (fault == c->fault_sent)) {
        return 0U;
    }
    md.mode = mode;
    md.active_model = model;
    md.fault_word = fault;
    tx_mode(c, &md, out);
    c->have_mode = 1U;
    c->mode_sent = mode;
    c->model_sent = model;
    c->fault_sent = fault;
    c->mode_t_us = now_us;
    return 1U;
}
