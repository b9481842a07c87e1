/* dieselgov fuzz target: the ECU's own XCP slave under the fuzzer (see dg_fuzz_xcp.c): XcpCmd frames
 * through dg_comm_rx, among the engine's frames, over the ECU's real configuration (dg_comm_xcp.c).
 *
 * Its master connects at the start of every input; its commits come at the control steps and in the
 * background check, its DAQ at the steps, its clock is the background check's (the harness clock).
 * After every one of its frames: the answer is one XcpRes frame or none (dg_fuzz.c checks the
 * frames), counted once under its code, the stage well formed; after every frame that switched the
 * calibration (cal_changes moved), every writable value within its range. At the end of the input the
 * master disconnects, what is staged whole or released commits, and the working page returns to the
 * reference page (dg_cal_reset): the clean stream that follows must govern again, and a calibration
 * the fuzz wrote (within its ranges) may legitimately keep an engine from governing (an overspeed
 * limit below the speed, a closed-loop threshold above it).
 */
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "dg_cal.h"
#include "dg_can.h"
#include "dg_comm.h"
#include "dg_fuzz.h"
#include "dg_fuzz_xcp.h"
#include "dg_meas.h"
#include "dg_tables.h"
#include "dg_xcp.h"

#define FE_ADDRS 160U
#define FE_WHO "XCP (ECU)"

static uint32_t fe_addrs[FE_ADDRS];
static fx_tally_t fe_tally;
static uint8_t fe_cal_changes;

static uint32_t fe_rx(const uint8_t *data, uint32_t len);

fx_target_t fx_ecu = { fe_rx, &fz.comm.xcp, fe_addrs, 1U };

static void fe_check(void)
{
    fx_check_counts(&fz.comm.xcp, &fe_tally, FE_WHO);
    fx_check_stage(&fz.comm.xcp, FE_WHO);
}

/* One XcpCmd frame of len bytes (a heap buffer of exactly that) through dg_comm_rx; its answer (the
 * XcpRes frame's 8 bytes) in fx_resp, and 8, or 0 for none. */
static uint32_t fe_rx(const uint8_t *data, uint32_t len)
{
    uint8_t *buf = (uint8_t *)malloc((len != 0U) ? len : 1U);
    const uint8_t was = fz.comm.xcp.connected;
    fz_rx_t r;
    uint32_t n = 0U;
    if (buf == NULL) {
        abort();
    }
    if (len != 0U) {
        (void)memcpy(buf, data, len);
    }
    (void)memset(fx_resp, 0xA5, sizeof(fx_resp));
    fz.xcp_cmd = 1U;
    r = fz_feed(DG_CAN_XCP_CMD_FRAME_ID, buf, len, 0);
    fz.xcp_cmd = 0U;
    free(buf);
    st_xcp_ecu_frames++;
    if (r.n == 1U) {
        (void)memcpy(fx_resp, fz_out[0].data, sizeof(fx_resp));
        n = DG_XCP_MAX_CTO;
    }
    fx_tally_response(&fe_tally, was, data, len, fx_resp, n, FE_WHO);
    fe_check();
    return n;
}

void fz_xcp_ecu_after_frame(void)
{
    if (fz.comm.cal_changes != fe_cal_changes) {
        fe_cal_changes = fz.comm.cal_changes;
        fx_check_ranges(&fz.comm.xcp, FE_WHO);
        fx_check_stage(&fz.comm.xcp, FE_WHO);
    }
}

/* The XCP address of p, through the configuration's segments (0 for none). */
static uint32_t fe_link(const uint8_t *p)
{
    const dg_xcp_cfg_t *c = fz.comm.xcp.cfg;
    uint32_t i;
    for (i = 0U; i < c->n_segs; i++) {
        const dg_xcp_seg_t *g = &c->segs[i];
        if ((p >= g->ptr) && (p < (g->ptr + g->size))) {
            return g->addr + (uint32_t)(p - g->ptr);
        }
    }
    return 0U;
}

void fz_xcp_ecu_reset(void)
{
    const dg_xcp_cfg_t *c = fz.comm.xcp.cfg;
    const uint8_t connect[2] = { DG_XCP_CMD_CONNECT, 0U };
    uint32_t n = 0U;
    uint32_t i;
    (void)memset(&fe_tally, 0, sizeof(fe_tally));
    fe_cal_changes = fz.comm.cal_changes;
    if ((c == NULL) || (fz.comm.xcp.cfg_ok == 0U)) {
        fz_fail("XCP (ECU): the ECU's configuration was refused", 0U, 0U);
        return;
    }
    /* anchors first (the seeds name them by index): the last table's gain row and its k_dx, u_max, Kp,
     * dg_meas; then every segment's edges and every writable object */
    fe_addrs[0] = fe_link((const uint8_t *)&dg_tables[DG_N_TABLES - 1U].k[0]);
    fe_addrs[1] = fe_link((const uint8_t *)&dg_tables[DG_N_TABLES - 1U].k_dx);
    fe_addrs[2] = fe_link((const uint8_t *)&dg_cal.u_max);
    fe_addrs[3] = fe_link((const uint8_t *)&dg_cal.pid_kp);
    fe_addrs[4] = fe_link((const uint8_t *)&dg_meas);
    n = 5U;
    for (i = 0U; (i < c->n_segs) && ((n + 2U) <= FE_ADDRS); i++) {
        fe_addrs[n] = c->segs[i].addr;
        fe_addrs[n + 1U] = c->segs[i].addr + c->segs[i].size;
        n += 2U;
    }
    for (i = 0U; (i < c->n_objs) && (n < FE_ADDRS); i++) {
        if (c->objs[i].writable != 0U) {
            fe_addrs[n] = c->objs[i].addr;
            n++;
        }
    }
    fx_ecu.n_addrs = n;
    fx_check_ranges(&fz.comm.xcp, FE_WHO); /* the reference page within the ranges */
    (void)fe_rx(connect, 2U);
}

void fz_xcp_ecu_finish(void)
{
    const uint8_t disconnect[1] = { DG_XCP_CMD_DISCONNECT };
    const dg_xcp_t *x = &fz.comm.xcp;
    if (fz_trace != 0) {
        (void)fprintf(stderr,
                      "dg_fuzz: the ECU's XCP slave: %lu frames, %lu positive, refused %lu (out of range %lu, "
                      "sequence %lu, delayed %lu), wrong keys %lu, calibration switches %u, DAQ packets %lu, block "
                      "frames dropped %lu, staged bytes dropped %lu\n",
                      (unsigned long)x->frames, (unsigned long)x->positive,
                      (unsigned long)(x->cmd_unknown + x->cmd_syntax + x->out_of_range + x->write_protected +
                                      x->access_denied + x->access_locked + x->sequence + x->daq_config +
                                      x->daq_active + x->memory_overflow + x->key_delayed),
                      (unsigned long)x->out_of_range, (unsigned long)x->sequence, (unsigned long)x->key_delayed,
                      (unsigned long)x->bad_key, (unsigned)fz.comm.cal_changes, (unsigned long)x->daq_sent,
                      (unsigned long)x->blk_skipped, (unsigned long)x->stage_dropped);
    }
    if (fz.comm.xcp.connected != 0U) {
        (void)fe_rx(disconnect, 1U);
    }
    (void)dg_xcp_commit(&fz.comm.xcp); /* what is whole or released: the master meant it */
    fx_check_ranges(&fz.comm.xcp, FE_WHO);
    dg_cal_reset();                    /* the clean stream runs on the released calibration */
}
