/* dieselgov firmware: the XCP slave (dg_xcp.c) on the ECU's CAN layer.
 *
 * What the master may address (the A2L's MEMORY_SEGMENTs, addresses the ELF's link addresses):
 *   - the working page: dg_tables, dg_cal, dg_pid_sched (RAM; read, and write through the staged,
 *     range-checked objects of dg_cal_objs);
 *   - the reference page: dg_tables_ref, dg_cal_ref, dg_pid_sched_ref, and dg_speed_axis (flash; read);
 *   - dg_meas (RAM; read, and DAQ).
 * The link address: on the PowerPC build the address itself; on the host (a shared object, built with
 * DG_XCP_LINK_OFFSET) the offset from the object's ELF header, which is what its symbol table says.
 */
#include <stddef.h>
#include <string.h>

#include "dg_cal.h"
#include "dg_can.h"
#include "dg_comm.h"
#include "dg_meas.h"

#define N_SEGS ((2U * DG_CAL_N_SYMS) + 2U)

#if defined(DG_XCP_LINK_OFFSET)
extern const char __ehdr_start[];
static uint32_t link_addr(const uint8_t *p)
{
    return (uint32_t)((uintptr_t)p - (uintptr_t)(const uint8_t *)__ehdr_start);
}
#else
static uint32_t link_addr(const uint8_t *p)
{
    return (uint32_t)(uintptr_t)p;
}
#endif

static dg_xcp_seg_t segs[N_SEGS];
static dg_xcp_obj_t objs[DG_CAL_N_OBJS];
static dg_xcp_cfg_t cfg;

/* The page's cross-field rules (dg_xcp_rule_t), which no value's range can state: resume_x below
 * overspeed_x (the fuel comes back below the cut), and each DOLMMPC table's gain row summing to at
 * least its k_sum_min (half the released row's: the loop keeps its integral gain). */
#define N_RULES (1U + DG_N_TABLES)
#if (DG_P > DG_XCP_RULE_COUNT_MAX)
#error "a gain row is longer than the XCP slave's rule holds"
#endif
static dg_xcp_rule_t rules[N_RULES];

static void make_rules(void)
{
    uint32_t i;
    rules[0].kind = (uint8_t)DG_XCP_RULE_LESS;
    rules[0].count = 1U;
    rules[0].a = link_addr((const uint8_t *)&dg_cal.resume_x);
    rules[0].b = link_addr((const uint8_t *)&dg_cal.overspeed_x);
    rules[0].min = 0;
    for (i = 0U; i < DG_N_TABLES; i++) {
        dg_xcp_rule_t *r = &rules[1U + i];
        r->kind = (uint8_t)DG_XCP_RULE_SUM_MIN;
        r->count = (uint16_t)DG_P;
        r->a = link_addr((const uint8_t *)dg_tables[i].k);
        r->b = 0U;
        r->min = dg_tables_ref[i].k_sum_min;
    }
}

/* The tables are the same for every instance (built again at each init: idempotent). */
void dg_comm_xcp_init(dg_xcp_t *x)
{
    uint32_t i;
    uint32_t n = 0U;
    for (i = 0U; i < DG_CAL_N_SYMS; i++) {
        uint32_t size = 0U;
        uint8_t *p = dg_cal_sym(i, &size);
        segs[n].addr = link_addr(p);
        segs[n].size = size;
        segs[n].ptr = p;
        segs[n].flags = DG_XCP_SEG_READ | DG_XCP_SEG_WRITE;
        n++;
    }
    for (i = 0U; i < DG_CAL_N_SYMS; i++) {
        uint32_t size = 0U;
        const uint8_t *p = dg_cal_sym_ref(i, &size);
        segs[n].addr = link_addr(p);
        segs[n].size = size;
        segs[n].ptr = (uint8_t *)(uintptr_t)p; /* read-only segment: never written through */
        segs[n].flags = DG_XCP_SEG_READ;
        n++;
    }
    segs[n].addr = link_addr((const uint8_t *)dg_speed_axis);
    segs[n].size = (uint32_t)sizeof(dg_speed_axis);
    segs[n].ptr = (uint8_t *)(uintptr_t)dg_speed_axis;
    segs[n].flags = DG_XCP_SEG_READ;
    n++;
    segs[n].addr = link_addr((const uint8_t *)&dg_meas);
    segs[n].size = (uint32_t)sizeof(dg_meas);
    segs[n].ptr = (uint8_t *)&dg_meas;
    segs[n].flags = DG_XCP_SEG_READ;
    for (i = 0U; i < DG_CAL_N_OBJS; i++) {
        const dg_cal_obj_t *o = &dg_cal_objs[i];
        objs[i].addr = segs[o->sym].addr + o->offset;
        objs[i].count = o->count;
        objs[i].elem_size = o->elem_size;
        objs[i].is_signed = o->is_signed;
        objs[i].writable = o->writable;
        objs[i].min = o->min;
        objs[i].max = o->max;
    }
    /* the slave wants its objects by address: the symbols lie in the linker's order */
    for (i = 1U; i < DG_CAL_N_OBJS; i++) {
        const dg_xcp_obj_t o = objs[i];
        uint32_t j = i;
        while ((j > 0U) && (objs[j - 1U].addr > o.addr)) {
            objs[j] = objs[j - 1U];
            j--;
        }
        objs[j] = o;
    }
    cfg.segs = segs;
    cfg.n_segs = (uint8_t)N_SEGS;
    cfg.objs = objs;
    cfg.n_objs = (uint16_t)DG_CAL_N_OBJS;
    cfg.id = "dg_ecu";
    make_rules();
    cfg.rules = rules;
    cfg.n_rules = (uint8_t)N_RULES;
    dg_xcp_init(x, &cfg);
}

uint32_t dg_comm_xcp_rx(dg_xcp_t *x, uint32_t now_us, const uint8_t *data, uint32_t len, dg_frame_t *out)
{
    uint8_t resp[DG_XCP_MAX_CTO];
    uint32_t n = dg_xcp_rx(x, data, len, now_us, resp);
    if ((n == 0U) || (n > DG_XCP_MAX_CTO)) {
        return 0U;
    }
    (void)memset(out->data, 0, sizeof(out->data));
    (void)memcpy(out->data, resp, n);
    out->id = DG_CAN_XCP_RES_FRAME_ID;
    out->len = 8U; /* padded: the DBC's length */
    return 1U;
}

/* The switch: staged calibration into the working page, the derived values again. */
static void commit(dg_comm_t *c)
{
    if (dg_xcp_commit(&c->xcp) != 0U) {
        if (dg_cal_derive() != 0U) {
            c->cal_faults++;
        }
        c->cal_changes++;
    }
}

void dg_comm_xcp_background(dg_comm_t *c, const dg_ecu_t *e, uint32_t now_us)
{
    dg_xcp_tick(&c->xcp, now_us); /* the slave's clock: the ECU's own timer, not a frame's time */
    if (e->steps == c->cal_steps) {
        commit(c); /* no step ran since the last background: nothing is computing, nor will be mid-write */
    }
    c->cal_steps = e->steps;
}

uint32_t dg_comm_xcp_step(dg_comm_t *c, const dg_ecu_t *e, dg_frame_t *out, uint32_t room)
{
    uint8_t dto[DG_COMM_DAQ_FRAMES][DG_XCP_MAX_DTO];
    uint8_t dto_len[DG_COMM_DAQ_FRAMES];
    uint32_t i;
    uint32_t n;
    const uint32_t max = (room < DG_COMM_DAQ_FRAMES) ? room : DG_COMM_DAQ_FRAMES;
    commit(c); /* the switch at this step boundary: the next step uses it */
    dg_meas_update(e);
    dg_meas.cal_changes = c->cal_changes;
    n = dg_xcp_event(&c->xcp, 0U, e->crank.last_t_us, dto, dto_len, max);
    for (i = 0U; i < n; i++) {
        (void)memset(out[i].data, 0, sizeof(out[i].data));
        (void)memcpy(out[i].data, dto[i], dto_len[i]);
        out[i].id = DG_CAN_XCP_RES_FRAME_ID;
        out[i].len = 8U;
    }
    return n;
}
