/* dieselgov firmware: the CAN side of the ECU application.
 *
 * Frames are packed and unpacked by the code cantools generates from candb/engine.dbc
 * (build/generated/dg_can.[ch]); this module adds the end-to-end protection in the manner of
 * AUTOSAR E2E profile 1 (CRC-8 SAE J1850 over the data ID and bytes 1..7, a 4-bit alive
 * counter 0..14) and dispatches what it accepts to the ECU. A frame with an unknown ID, a wrong
 * length, a bad CRC, a repeated counter or a counter jump above DG_COMM_MAX_DELTA is dropped
 * and counted, never acted on: it is a missing frame, reported by the watchdog of the data it
 * would have carried (firmware/README.md). A SpeedReference with a value outside the DBC's range
 * is dropped, counted (bad_value) and flagged (DG_FAULT_BAD_INPUT).
 */
#ifndef DG_COMM_H
#define DG_COMM_H

#include <stdint.h>
#include "dg_ecu.h"
#include "dg_xcp.h"

#define DG_COMM_RX_FRAMES 4U  /* CrankTooth, CamEdge, EngineSensors, SpeedReference */
#define DG_COMM_STEP_FRAMES 3U  /* a step's own: InjectorCommand (twice), EcuStatus (EcuMode: the background's) */
#define DG_COMM_DAQ_FRAMES 8U   /* XCP DAQ packets at most per step (more ODTs: counted as overruns) */
#define DG_COMM_TX_FRAMES (DG_COMM_STEP_FRAMES + DG_COMM_DAQ_FRAMES)
#define DG_COMM_MAX_DELTA 2U  /* a counter jump of 2 is accepted (one frame lost), more is refused */
#define DG_COMM_MAX_DELTA_TOOTH 6U  /* CrankTooth: up to five lost, bridged by the tooth count */
#define DG_COMM_MAX_DELTA_CAM 14U   /* CamEdge: any step (one edge per 720 deg: frames lost in a row are a rare
                                       edge each, and the decoder takes one only at the cam tooth) */

/* The data on a word boundary (after the ID, before the length): the pack functions clear it and the
 * port copies it to a transmit buffer as two words. */
typedef struct {
    uint32_t id;
    uint8_t data[8];
    uint8_t len;
} dg_frame_t;

typedef struct {
    uint8_t have[DG_COMM_RX_FRAMES];     /* a counter has been seen */
    uint8_t counter[DG_COMM_RX_FRAMES];  /* last accepted counter */
    uint8_t tx_counter[DG_COMM_TX_FRAMES];
    uint8_t governor;                    /* SpeedReference.Governor as received (dg_can_map.h: its law) */
    uint8_t tooth_count;                 /* ToothCount of the last accepted CrankTooth */
    uint8_t have_tooth_count;
    uint32_t accepted;
    uint32_t lost;                       /* frames missing per the counters of accepted frames */
    uint32_t bad_id;
    uint32_t bad_length;
    uint32_t bad_crc;
    uint32_t bad_counter;                /* repeated, 15, or jumped too far */
    uint32_t bad_value;                  /* unpacked but out of range */
    uint32_t mode_t_us;                  /* background clock: the last EcuMode sent */
    uint16_t fault_sent;                 /* what it carried: FaultWord, */
    uint8_t mode_sent;                   /* Mode, */
    uint8_t model_sent;                  /* ActiveModel */
    uint8_t have_mode;                   /* the background has sent one */
    uint8_t cal_changes;                 /* calibration switches at a step boundary (mod 256) */
    uint32_t cal_faults;                 /* dg_cal_derive refusals after a switch (none while XCP's ranges hold) */
    uint32_t cal_steps;                  /* the ECU's step count at the last background: no step since, the
                                            background switches staged calibration (a stopped engine) */
    dg_xcp_t xcp;                        /* the XCP slave on XcpCmd / XcpRes (dg_comm_xcp.c) */
} dg_comm_t;

uint8_t dg_crc8_j1850(const uint8_t *data, uint32_t len, uint8_t start);
void dg_comm_init(dg_comm_t *c);
/* A received frame. Returns how many frames to send (0..DG_COMM_TX_FRAMES) written to out. */
uint32_t dg_comm_rx(dg_comm_t *c, dg_ecu_t *e, uint32_t id, const uint8_t *data, uint32_t len, dg_frame_t *out);
/* The frames of a governor step that ran outside the CAN layer (a port's control-point handler): the
 * injection, when inj->cylinder is not 0, EcuStatus and the XCP DAQ packets (EcuMode: the background's).
 * Returns how many it wrote to out (at most DG_COMM_TX_FRAMES). */
uint32_t dg_comm_step(dg_comm_t *c, const dg_ecu_t *e, const dg_injection_t *inj, dg_frame_t *out);
/* The background task at now_us, every 10 ms on the port (its PIT): dg_ecu_check, then EcuMode every
 * its DBC cycle time and at once after a change of mode, model or fault word. Returns how many frames
 * to send (0 or 1) written to out. */
uint32_t dg_comm_background(dg_comm_t *c, dg_ecu_t *e, uint32_t now_us, dg_frame_t *out);
/* XCP on CAN (dg_comm_xcp.c): the slave's configuration (the calibration pages, their reference pages,
 * the speed axis and dg_meas as segments; dg_cal_objs as its objects), an XcpCmd frame's answer (0 or 1
 * XcpRes frame, padded to 8 bytes), and a step's boundary: dg_meas filled, staged calibration switched
 * (then re-derived), DAQ sampled into at most room frames. */
void dg_comm_xcp_init(dg_xcp_t *x);
uint32_t dg_comm_xcp_rx(dg_xcp_t *x, uint32_t now_us, const uint8_t *data, uint32_t len, dg_frame_t *out);
uint32_t dg_comm_xcp_step(dg_comm_t *c, const dg_ecu_t *e, dg_frame_t *out, uint32_t room);
/* The background's part at now_us (its own timer): the XCP slave's clock (the delay after wrong keys,
 * the transfer timeout), and with no step since its last call (engine stopped, no sync) the switch
 * of the staged calibration, so that a stopped engine can be calibrated too. */
void dg_comm_xcp_background(dg_comm_t *c, const dg_ecu_t *e, uint32_t now_us);
/* Fill CRC and counter of an outgoing E2E frame (data[0] CRC, low nibble of data[1] counter). */
void dg_comm_protect(uint32_t id, uint8_t counter, uint8_t *data);

#endif /* DG_COMM_H */
