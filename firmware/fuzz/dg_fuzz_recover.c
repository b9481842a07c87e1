/* dieselgov fuzz target: the clean stream after the fuzzed input; governing must resume (see
 * dg_fuzz.c). */
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "dg_can.h"
#include "dg_comm.h"
#include "dg_ecu.h"
#include "dg_fuzz.h"
#include "dg_status.h"

/* --- the clean stream ------------------------------------------------------------------------- */

/* us from the clean stream's start to the edge pitches * (1/2 if half) after it, at FZ_RPM */
uint32_t clean_time(uint64_t half_pitches)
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
 * FZ_CLEAN_CYCLES cycles returns the full set of step frames (two InjectorCommands, EcuStatus)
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
void fz_recover(uint8_t law, uint8_t start)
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
    fz_send_reference(law, (uint16_t)(FZ_REF_RPM * 8U), (uint16_t)(FZ_RAMP_RPM_S * 8U), 1);
    fz_send_sensors(FZ_BOOST, t0, 1);
    for (i = 0U; i < total; i++) {
        fz_rx_t rx;
        uint32_t t;
        if (wheel_cam_after(q) != 0) {
            fz_send_cam(t0 + clean_time(half + 1U), 1);
        }
        half += 2U * wheel_pitches(q);
        q = (q + 1U) % e2;
        t = t0 + clean_time(half);
        rx = fz_send_tooth(t, (uint8_t)(fz.tooth_count + 1U), (uint8_t)((q % wheel_edges()) == 0U), 1);
        fz.now = t;
        if (wheel_is_ctrl(q) != 0) {
            const int good = (rx.n == DG_COMM_STEP_FRAMES) && (rx.inj == 2U) &&
                             (rx.cyl == dg_cal.firing_order[wheel_tdc(q) / 1200U]) &&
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
                fz_finding();
            }
            if (fz_trace > 1) {
                (void)fprintf(stderr, "dg_fuzz: clean step %u (tooth %u): frames %u, cylinder %u (expected %u), pulse %u, "
                              "mode %u, ref %ld, x %ld, u %ld, synced %u, phase %u, status 0x%lx\n",
                              (unsigned)ctrl_steps, (unsigned)i, (unsigned)rx.n, (unsigned)rx.cyl,
                              (unsigned)dg_cal.firing_order[wheel_tdc(q) / 1200U], (unsigned)rx.pulse,
                              (unsigned)fz.ecu.last.mode, (long)fz.ecu.in.ref_x, (long)fz.ecu.last.x,
                              (long)fz.ecu.last.u, (unsigned)fz.ecu.crank.synced, (unsigned)fz.ecu.crank.phase_known,
                              (unsigned long)fz.ecu.status);
            }
            ctrl_steps++;
            fz_send_sensors(FZ_BOOST, t, 1);
            ev_check();
        } else if ((DG_FUZZ_RECOVERY != 0) && (i >= check_from) && (rx.n != 0U)) {
            fz_fail("a control step at a tooth that is no control point", i, rx.n);
        } else {
            /* a plain tooth */
        }
        if ((i % e2) == (e2 - 1U)) {
            fz_send_reference(law, (uint16_t)(FZ_REF_RPM * 8U), (uint16_t)(FZ_RAMP_RPM_S * 8U), 1);
        }
    }
    if (fz_trace != 0) {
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
