/* dieselgov firmware: the ECU's speed-governor application.
 *
 * Crank and cam edges come in from the timer captures; at each control point (60 deg before the
 * next cylinder's TDC) the governor task runs and schedules that cylinder's injection. Its fault
 * reactions are listed in firmware/README.md.
 *
 * The reference: from init the governor governs to dg_cal.default_ref_x until a valid
 * SpeedReference arrives (dg_ecu_set_reference). The background check (dg_ecu_check) times the
 * reference's age: older than dg_cal.ref_timeout_us, DG_FAULT_REF_TIMEOUT is set (a live bit) and
 * the last valid target and ramp are held (or the default, if none ever came); the next valid
 * frame clears it. A target of 0 is a commanded stop: no fuel, mode STOPPED.
 *
 * No fuel without the phase: a control point while the cam has not given the 720 deg phase
 * schedules nothing and reports STOPPED; dg_cal.cam_wait_steps such control points in a row (two
 * engine cycles after crank sync) set DG_FAULT_CAM and hold the governor in its start mode (a
 * deliberate stop) until a cam edge at the right tooth gives the phase.
 */
#ifndef DG_ECU_H
#define DG_ECU_H

#include <stdint.h>
#include "dg_crank.h"
#include "dg_gov.h"

typedef struct {
    uint8_t cylinder;      /* 1..6; 0 = no injection (phase unknown, stalled) */
    int32_t soi_deg10;     /* start of injection, 0.1 deg after that cylinder's TDC */
    uint32_t pulse_us;     /* injector pulse width, 0 = no fuel */
    int32_t fuel_q;        /* fuel mass, Q DG_F_U */
    uint32_t tdc_deg10;    /* cycle angle of that cylinder's TDC */
} dg_injection_t;

typedef struct {
    dg_crank_t crank;
    dg_gov_t gov;
    dg_gov_out_t last;     /* outputs of the last governor step */
    dg_gov_in_t in;        /* the governor's inputs, kept here: in.ref_x the ramped reference, in.target_x
                              the telegraph target, in.ramp_x its ramp rate, in.boost_pa the last boost
                              reading (the ambient pressure once it is stale), in.h_us set per step */
    uint32_t boost_age;    /* control steps since the last boost reading */
    uint32_t status;       /* DG_FAULT_* of the application (crank and governor bits are merged in) */
    uint32_t steps;        /* governor steps run */
    uint8_t stalled;       /* a stall was reported and no edge has been accepted since */
    uint32_t stall_t_us;   /* the time of the last accepted edge when it was reported */
    uint32_t cam_wait;     /* control points without the phase since init, a stall or the last cam edge
                              that gave it, up to dg_cal.cam_wait_steps (reached: DG_FAULT_CAM, stop) */
    uint32_t ref_t_us;     /* the check's time at which the reference was last refreshed */
    uint32_t ref_timeouts; /* times the reference timed out (saturating) */
    uint8_t ref_fresh;     /* a valid reference has come since the last check */
    uint8_t ref_clock;     /* ref_t_us has been set (the check has run since init) */
    uint8_t have_ref;      /* a valid reference has come since init */
    uint8_t ramp_started;  /* the target moved since the last step: its first ramp step is from move_t_us */
    uint32_t move_t_us;    /* the last edge before the target moved (the frame's instant, to one tooth) */
    uint32_t trip_us;      /* the overspeed trip's tooth period in force: dg_cal.trip_period_us (the
                              period of overspeed_x) grown by the speed one firing of the fuel last
                              commanded adds (trip_us_per_mg); set at every control point */
    uint32_t trips;        /* overspeed trips by the tooth check (episodes, saturating) */
    int32_t under_x_prev;  /* the speed at the last closed-loop control point, Q DG_F_X */
    uint32_t under_n;      /* closed-loop control points below the underspeed limit, not gaining, up to
                              DG_UNDERSPEED_STEPS (the diagnosis) */
    uint8_t under_armed;   /* the speed has been at or above the underspeed limit since closed loop
                              began (the start's run-up from closed_loop_x is no underspeed) */
    uint32_t underspeeds;  /* underspeed episodes diagnosed (saturating) */
} dg_ecu_t;

/* The closed loop's underspeed (stall) diagnosis: the measured speed below the reference by a
 * quarter (x < ref - ref / 4) and not gaining, DG_UNDERSPEED_STEPS closed-loop control points
 * (one engine cycle); see dg_ecu.c. */
#define DG_UNDERSPEED_STEPS 6U
#define DG_UNDERSPEED_DIV 4  /* the quarter below the reference */

void dg_ecu_init(dg_ecu_t *e, uint8_t select);
/* Right after dg_ecu_init: the ECU takes over an engine already running on u_q (Q DG_F_U) of fuel,
 * closed loop from its first step whatever the speed. */
void dg_ecu_warm_start(dg_ecu_t *e, int32_t u_q);
/* A reference from a valid SpeedReference frame: target and ramp rate in Q DG_F_X (r/min, r/min/s).
 * A negative value, or a ramp of 0 with a target above 0, is refused (DG_FAULT_BAD_INPUT). A target
 * of 0 is a stop request (its ramp may be 0). The reference jumps to the target (no ramp) before the
 * first governor step, after a stop, and for the first frame since init unless the default has
 * already timed out; otherwise it ramps toward it. */
void dg_ecu_set_reference(dg_ecu_t *e, int32_t target_x, int32_t ramp_x);
void dg_ecu_set_boost(dg_ecu_t *e, uint32_t boost_pa);
/* The tooth interrupt past the decoder's short path: the full decoder and, at a control point,
 * the governor step (see dg_ecu_tooth). */
uint32_t dg_ecu_tooth_full(dg_ecu_t *e, uint32_t t_us, dg_injection_t *out);

/* The overspeed trip (dg_ecu_tooth's tooth check): the fuel cut latched at once (the governor's cut,
 * released by its hysteresis below resume_x), DG_FAULT_OVERSPEED, Mode OVERSPEED. */
void dg_ecu_trip(dg_ecu_t *e);

#define DG_ECU_SHORT_DONE 0U /* dg_ecu_tooth_short: the short path took the edge, nothing else to do */
#define DG_ECU_SHORT_TRIP 1U /* it took the edge, and its period trips the overspeed: dg_ecu_trip */
#define DG_ECU_SHORT_FULL 2U /* it did not (nothing changed): dg_ecu_tooth_full */

/* The first part of dg_ecu_tooth, without a call: the decoder's short path and the overspeed trip's
 * comparison. Returns DG_ECU_SHORT_*, what the caller must still do for the edge. For a handler that
 * drains a run of edges in a loop of its own (the port's control point), whose plain teeth then
 * need no call at all. */
static inline uint32_t dg_ecu_tooth_short(dg_ecu_t *e, uint32_t t_us)
{
    if (dg_crank_tooth_fast(&e->crank, t_us) == 0U) {
        return DG_ECU_SHORT_FULL;
    }
    return (DG_LIKELY(e->crank.last_period_us >= e->trip_us) != 0L) ? DG_ECU_SHORT_DONE : DG_ECU_SHORT_TRIP;
}

/* A crank tooth edge. Returns 1 and fills *out when a governor step ran (a control point); *out is
 * written only then. Inline, so that a plain tooth (the decoder's short path) costs the interrupt
 * only its own few instructions: the short path's store, and the overspeed trip's one comparison of
 * the tooth's period against trip_us (synced or not: the short path takes only teeth that fit the
 * decoder's period reference; dg_ecu_tooth_full checks every other accepted tooth).
 * It is dg_ecu_tooth_short, then the trip or the full path, written out: GCC compiles this form to
 * fewer instructions for the per-edge callers (the host bench, the harness). */
static inline uint32_t dg_ecu_tooth(dg_ecu_t *e, uint32_t t_us, dg_injection_t *out)
{
    if (dg_crank_tooth_fast(&e->crank, t_us) != 0U) {
        if (DG_LIKELY(e->crank.last_period_us >= e->trip_us) == 0L) {
            dg_ecu_trip(e);
        }
        return 0U;
    }
    return dg_ecu_tooth_full(e, t_us, out);
}
/* Crank tooth edges t_us[0..n-1] in time order, each as dg_ecu_tooth: returns the number of governor
 * steps they ran; *out is the last one's, written only when one ran. A buffer of captured edges
 * read at once (the host bench hands it one step's edges in one call). */
uint32_t dg_ecu_teeth(dg_ecu_t *e, const uint32_t *t_us, uint32_t n, dg_injection_t *out);
void dg_ecu_cam(dg_ecu_t *e, uint32_t t_us);
/* Background check at now_us (stall detection, the reference's age); returns the status word. Run it
 * periodically, well within dg_cal.ref_timeout_us: a reference's age counts from the first check
 * after it came. */
uint32_t dg_ecu_check(dg_ecu_t *e, uint32_t now_us);

#endif /* DG_ECU_H */
