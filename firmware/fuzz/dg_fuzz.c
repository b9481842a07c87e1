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
 *   xcp      an XCP command packet (raw, or one of the slave's commands, an unlock, a block transfer,
 *            a DAQ set-up), a commit, a DAQ event or the slave's clock, to one of two slaves
 *            (dg_fuzz_xcp.c): the ECU's own, as XcpCmd frames through dg_comm_rx mixed with the
 *            engine's frames above (its commits and DAQ at the control steps, its clock the
 *            background check's), or the harness's, over its own guarded memory; both reset for
 *            every input, with their invariants
 *
 * After every event the invariants below are checked; a violation prints what was wrong and
 * aborts (libFuzzer saves the input). Then a clean, E2E-valid stream of an engine turning at a
 * constant 1200 r/min follows, its times continuing forward from the last fuzz time, and the
 * ECU must govern again before it ends (see recover()).
 *
 * Invariants (after every event; for every frame the ECU returns):
 *   - dg_comm_rx returns at most DG_COMM_TX_FRAMES frames (out[] is exactly that long: ASan
 *     catches a write past it), each an ECU transmit ID, 8 bytes, with a valid E2E CRC;
 *   - fuel: 0 <= last.u <= last.u_lmt <= dg_cal.u_max (the u_max the last step ran with: XCP may
 *     switch it after the step); an InjectorCommand names a cylinder 1..6,
 *     the TDC of that cylinder in the firing order, pulse width 0 exactly when last.u is 0 and at
 *     most dg_cal.pulse_max_us, SOI within the DBC's range;
 *   - the status words (ECU, decoder, governor, the EcuMode frame's FaultWord) hold only
 *     defined DG_FAULT_* bits; the mode (last.mode, EcuMode.Mode) is a defined DG_MODE_*;
 *   - an XcpRes frame is the one answer to an XcpCmd (FF or FE) or, at a step, a DAQ packet of an
 *     allocated ODT; the XCP invariants of dg_fuzz_xcp.c.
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
#include "dg_fuzz.h"
#include "dg_fuzz_xcp.h"
#include "dg_status.h"

const uint32_t fz_rx_ids[FZ_RX_IDS] = {
    DG_CAN_CRANK_TOOTH_FRAME_ID, DG_CAN_CAM_EDGE_FRAME_ID, DG_CAN_ENGINE_SENSORS_FRAME_ID,
    DG_CAN_SPEED_REFERENCE_FRAME_ID,
};
const uint32_t fz_other_ids[FZ_OTHER_IDS] = {
    DG_CAN_INJECTOR_COMMAND_FRAME_ID, DG_CAN_ECU_STATUS_FRAME_ID, DG_CAN_ECU_MODE_FRAME_ID,
    DG_CAN_PLANT_TRUTH_FRAME_ID, 0x000U, 0x7FFU,
};

fz_t fz;
dg_frame_t fz_out[DG_COMM_TX_FRAMES];

/* Statistics over the process (written at exit when DG_FUZZ_STATS names a file). */
unsigned long long st_inputs;
unsigned long long st_frames_fuzz;
unsigned long long st_frames_clean;
unsigned long long st_decoder_calls;
unsigned long long st_recover_steps; /* clean control steps until governing resumed */
unsigned long long st_recover_worst;
unsigned long long st_not_recovered;

int fz_trace; /* DG_FUZZ_TRACE set: one line per input on stderr (the state the fuzz left, recovery);
                     DG_FUZZ_TRACE=2: and one per control point of the clean stream */

unsigned long long st_findings;

/* A finding: abort (libFuzzer keeps the input); the coverage build (DG_FUZZ_COVERAGE) counts it
 * and goes on, so that one bad input does not lose the profile of the others. */
void fz_finding(void)
{
#if defined(DG_FUZZ_COVERAGE)
    st_findings++;
#else
    abort();
#endif
}

void fz_fail(const char *what, unsigned long a, unsigned long b)
{
    (void)fprintf(stderr, "dg_fuzz: invariant violated: %s (%lu, %lu)\n", what, a, b);
    fz_finding();
}

/* --- checks ----------------------------------------------------------------------------------- */

void fz_check_state(void)
{
    const dg_ecu_t *e = &fz.ecu;
    if ((e->status & ~FZ_FAULT_MASK) != 0U) {
        fz_fail("ECU status has undefined bits", e->status, FZ_FAULT_MASK);
    }
    if ((e->crank.status & ~FZ_FAULT_MASK) != 0U) {
        fz_fail("decoder status has undefined bits", e->crank.status, FZ_FAULT_MASK);
    }
    if ((e->gov.status & ~FZ_FAULT_MASK) != 0U) {
        fz_fail("governor status has undefined bits", e->gov.status, FZ_FAULT_MASK);
    }
    if (e->last.mode > DG_MODE_STOPPED) {
        fz_fail("undefined mode", e->last.mode, 0U);
    }
    if ((e->last.u < 0) || (e->last.u > e->last.u_lmt) || (e->last.u_lmt > fz.u_max_step)) {
        fz_fail("fuel outside 0 <= u <= u_lmt <= u_max", (unsigned long)(long)e->last.u,
             (unsigned long)(long)e->last.u_lmt);
    }
}

/* Checks the frames one dg_comm_rx call returned; returns how many InjectorCommands it held
 * (*cyl, *tdc, *pulse: the last one's). */
uint32_t fz_check_frames(uint32_t n, uint8_t *cyl, uint32_t *tdc, uint32_t *pulse)
{
    uint32_t i;
    uint32_t inj = 0U;
    if (n > DG_COMM_TX_FRAMES) {
        fz_fail("frame count above DG_COMM_TX_FRAMES", n, DG_COMM_TX_FRAMES);
    }
    for (i = 0U; i < n; i++) {
        dg_frame_t f = fz_out[i];
        dg_frame_t g = f;
        if (f.len != 8U) {
            fz_fail("frame length", f.id, f.len);
        }
        if (f.id != DG_CAN_XCP_RES_FRAME_ID) { /* XCP frames carry no E2E header */
            dg_comm_protect(g.id, (uint8_t)(g.data[1] & 0x0FU), g.data);
            if ((g.data[0] != f.data[0]) || ((f.data[1] & 0x0FU) > 14U)) {
                fz_fail("frame E2E header", f.id, f.data[0]);
            }
        }
        if (f.id == DG_CAN_INJECTOR_COMMAND_FRAME_ID) {
            struct dg_can_injector_command_t cmd;
            (void)dg_can_injector_command_unpack(&cmd, f.data, 8U);
            if ((cmd.cylinder < 1U) || (cmd.cylinder > 6U)) {
                fz_fail("InjectorCommand cylinder", cmd.cylinder, 0U);
            }
            if ((cmd.tdc_angle % 1200U != 0U) || (cmd.tdc_angle >= 7200U) ||
                (dg_cal.firing_order[cmd.tdc_angle / 1200U] != cmd.cylinder)) {
                fz_fail("InjectorCommand TDC does not belong to its cylinder", cmd.tdc_angle, cmd.cylinder);
            }
            if ((cmd.pulse_width > dg_cal.pulse_max_us) || ((cmd.pulse_width == 0U) != (fz.ecu.last.u == 0))) {
                fz_fail("InjectorCommand pulse width", cmd.pulse_width, (unsigned long)(long)fz.ecu.last.u);
            }
            if ((cmd.soi < -600) || (cmd.soi > 300)) {
                fz_fail("InjectorCommand SOI", (unsigned long)(long)cmd.soi, 0U);
            }
            inj++;
            *cyl = cmd.cylinder;
            *tdc = cmd.tdc_angle;
            *pulse = cmd.pulse_width;
        } else if (f.id == DG_CAN_ECU_MODE_FRAME_ID) {
            struct dg_can_ecu_mode_t md;
            (void)dg_can_ecu_mode_unpack(&md, f.data, 8U);
            if (md.mode > DG_MODE_STOPPED) {
                fz_fail("EcuMode mode", md.mode, 0U);
            }
            if (((uint32_t)md.fault_word & ~FZ_FAULT_MASK) != 0U) {
                fz_fail("EcuMode fault word has undefined bits", md.fault_word, FZ_FAULT_MASK);
            }
        } else if (f.id == DG_CAN_XCP_RES_FRAME_ID) {
            /* an XCP answer (one, to an XcpCmd) or a DAQ packet (at a control step, of an allocated ODT) */
            if ((fz.xcp_cmd != 0U) ? ((n != 1U) || ((f.data[0] != 0xFFU) && (f.data[0] != 0xFEU)))
                                   : ((f.data[0] >= fz.comm.xcp.n_odt) || (fz.comm.xcp.connected == 0U))) {
                fz_fail("XcpRes frame neither the one answer to an XcpCmd nor a DAQ packet", f.data[0], n);
            }
            continue;
        } else if (f.id != DG_CAN_ECU_STATUS_FRAME_ID) {
            fz_fail("frame with an ID the ECU does not send", f.id, 0U);
        }
    }
    if ((inj != 0U) && (inj != 2U)) {
        fz_fail("InjectorCommand not sent twice", inj, n);
    }
    return inj;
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
                     "clean_steps %u\nchecked_from_step %u\n"
                     "xcp_frames %llu\nxcp_positive %llu\nxcp_refused %llu\nxcp_commits %llu\nxcp_dtos %llu\n"
                     "xcp_ecu_frames %llu\n",
                  st_inputs, st_frames_fuzz, st_frames_clean, st_decoder_calls, st_recover_steps,
                  st_recover_worst, st_not_recovered, st_findings, (unsigned)(6U * FZ_CLEAN_CYCLES),
                  (unsigned)(6U * (FZ_CLEAN_CYCLES - FZ_CHECK_CYCLES)), st_xcp_frames, st_xcp_positive,
                  st_xcp_refused, st_xcp_commits, st_xcp_dtos, st_xcp_ecu_frames);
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
        fz_trace = (tr == NULL) ? 0 : ((tr[0] == '2') ? 2 : 1);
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
    select = (uint8_t)(h0 % DG_GOV_N_LAWS); /* every firmware law of the registry (dg_laws.h), PID-GS too */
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
    fz.u_max_step = dg_cal.u_max;
    fz_check_state();
    fz_xcp_reset();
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
        case 14U:
            ev_time(&r);
            break;
        default:
            ev_xcp(&r);
            break;
        }
    }
    if (fz_trace != 0) {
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
    fz_xcp_finish();
    fz_recover(law, start);
    return 0;
}
