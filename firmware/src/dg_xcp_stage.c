/* dieselgov firmware: the XCP slave's calibration stage (see dg_xcp.h and dg_xcp_cal.c, whose head
 * states the rules): its runs, what the master's moves do to them (a refused frame, moving on, SYNCH,
 * the session's end, the timeout), the page's cross-field rules run over them (each rule's check:
 * dg_xcp_rules.c) and the commit at the control step boundary. */
#include <stddef.h>
#include <string.h>

#include "dg_xcp.h"
#include "dg_xcp_int.h"

#if (DG_XCP_STAGE_MAX < DG_XCP_DOWNLOAD_MAX) || (DG_XCP_STAGE_MAX > 65535U) || (DG_XCP_STAGE_RUNS > 255U)
#error "dg_xcp_cal.c needs DG_XCP_DOWNLOAD_MAX <= DG_XCP_STAGE_MAX <= 65535 and at most 255 runs"
#endif

#define NO_OBJ 0xFFFFFFFFU

/* The object holding addr (binary search over the sorted objects: at most 17 halvings), or -1. */
int32_t dg_xcp_obj_find(const dg_xcp_t *x, uint32_t addr)
{
    const dg_xcp_obj_t *o = x->cfg->objs;
    uint32_t lo = 0U;
    uint32_t hi = x->cfg->n_objs;
    while (lo < hi) {
        const uint32_t mid = lo + ((hi - lo) / 2U);
        if (addr < o[mid].addr) {
            hi = mid;
        } else if ((addr - o[mid].addr) >= xcp_obj_span(&o[mid])) {
            lo = mid + 1U;
        } else {
            return (int32_t)mid;
        }
    }
    return -1;
}

/* --- the stage's runs ------------------------------------------------------------------------------ */

/* Run i removed, its bytes taken out of the stage (the later bytes move down). Scaling and overflow:
 * offsets within the stage (< 2^16). */
static void run_remove(dg_xcp_t *x, uint32_t i)
{
    const dg_xcp_run_t r = x->run[i];
    const uint32_t end = (uint32_t)r.off + r.len;
    uint32_t j;
    for (j = end; j < x->st_len; j++) {
        x->stage[j - r.len] = x->stage[j];
    }
    for (j = i; (j + 1U) < x->n_runs; j++) {
        x->run[j] = x->run[j + 1U];
    }
    x->n_runs--;
    for (j = 0U; j < x->n_runs; j++) {
        if (x->run[j].off > r.off) {
            x->run[j].off = (uint16_t)(x->run[j].off - r.len);
        }
    }
    x->st_chk = (uint16_t)((x->st_chk >= end) ? (x->st_chk - r.len) : r.off);
    x->st_len = (uint16_t)(x->st_len - r.len);
}

/* The runs with one of the flags removed (counted as dropped). */
static void drop_flagged(dg_xcp_t *x, uint8_t flags)
{
    uint32_t i = 0U;
    while (i < x->n_runs) {
        if ((x->run[i].flags & flags) != 0U) {
            xcp_add(&x->stage_dropped, x->run[i].len);
            run_remove(x, i);
        } else {
            i++;
        }
    }
}

/* The stage cut back to its first len bytes (the runs past len removed, the one across it shortened;
 * counted as dropped). */
void dg_xcp_stage_truncate(dg_xcp_t *x, uint32_t len)
{
    while ((x->n_runs != 0U) && (x->st_len > len)) {
        dg_xcp_run_t *r = &x->run[x->n_runs - 1U];
        const uint32_t cut = (r->off >= len) ? r->len : ((uint32_t)r->off + r->len - len);
        xcp_add(&x->stage_dropped, cut);
        r->len = (uint16_t)(r->len - cut);
        x->st_len = (uint16_t)(x->st_len - cut);
        if (r->len == 0U) {
            x->n_runs--;
        }
    }
    if (x->st_chk > x->st_len) {
        x->st_chk = x->st_len;
    }
}

/* The bytes of an incomplete element (the stage's end) dropped. */
static void drop_incomplete(dg_xcp_t *x)
{
    dg_xcp_stage_truncate(x, x->st_chk);
}

/* 1 when object k's runs cover it whole (the incomplete element excluded). O(runs^2). */
static uint32_t obj_whole(const dg_xcp_t *x, uint32_t k)
{
    const dg_xcp_obj_t *o = &x->cfg->objs[k];
    const uint32_t span = xcp_obj_span(o);
    uint32_t done = 0U; /* bytes covered from the object's start */
    uint32_t grew = 1U;
    while ((grew != 0U) && (done < span)) {
        uint32_t i;
        grew = 0U;
        for (i = 0U; i < x->n_runs; i++) {
            const dg_xcp_run_t *r = &x->run[i];
            if (r->obj == k) {
                const uint32_t s = r->addr - o->addr;
                const uint32_t len = ((i + 1U) == x->n_runs) ? ((uint32_t)x->st_chk - r->off) : (uint32_t)r->len;
                if ((s <= done) && ((s + len) > done)) {
                    done = s + len;
                    grew = 1U;
                }
            }
        }
    }
    return (done >= span) ? 1U : 0U;
}

/* What is half written of object k dropped: unless its runs cover it whole, those not released. */
static void obj_settle(dg_xcp_t *x, uint32_t k)
{
    if (obj_whole(x, k) == 0U) {
        uint32_t i = 0U;
        while (i < x->n_runs) {
            if ((x->run[i].obj == k) && ((x->run[i].flags & DG_XCP_RUN_REL) == 0U)) {
                xcp_add(&x->stage_dropped, x->run[i].len);
                run_remove(x, i);
            } else {
                i++;
            }
        }
    }
}

/* The objects the current transfer wrote (its runs' objects), at most one per run. */
static uint32_t xfer_objects(const dg_xcp_t *x, uint16_t *objs)
{
    uint32_t n = 0U;
    uint32_t i;
    for (i = 0U; i < x->n_runs; i++) {
        if ((x->run[i].flags & DG_XCP_RUN_XFER) != 0U) {
            uint32_t j;
            uint32_t seen = 0U;
            for (j = 0U; j < n; j++) {
                if (objs[j] == x->run[i].obj) {
                    seen = 1U;
                }
            }
            if (seen == 0U) {
                objs[n] = x->run[i].obj;
                n++;
            }
        }
    }
    return n;
}

/* The current transfer ends (its runs stay). */
void dg_xcp_xfer_close(dg_xcp_t *x)
{
    uint32_t i;
    for (i = 0U; i < x->n_runs; i++) {
        x->run[i].flags = (uint8_t)(x->run[i].flags & (uint8_t)~DG_XCP_RUN_XFER);
    }
    x->xfer_open = 0U;
    x->blk_left = 0U;
}

/* A frame of the current transfer refused: the incomplete element, the block's runs, and what is
 * half written of every object the transfer wrote, dropped; the transfer ends. */
void dg_xcp_xfer_refused(dg_xcp_t *x)
{
    uint16_t objs[DG_XCP_STAGE_RUNS];
    uint32_t n;
    uint32_t i;
    drop_incomplete(x);
    drop_flagged(x, DG_XCP_RUN_BLOCK);
    n = xfer_objects(x, objs);
    for (i = 0U; i < n; i++) {
        obj_settle(x, objs[i]);
    }
    dg_xcp_xfer_close(x);
}

void dg_xcp_stage_abandon(dg_xcp_t *x)
{
    uint32_t i = 0U;
    drop_incomplete(x);
    drop_flagged(x, DG_XCP_RUN_BLOCK);
    while (i < x->n_runs) {
        const uint32_t before = x->n_runs;
        obj_settle(x, x->run[i].obj);
        if (x->n_runs == before) {
            i++; /* kept (whole or released); a settled object's runs are gone: look at i again */
        }
    }
    dg_xcp_xfer_close(x);
    x->blk_skip = 0U;
}

void dg_xcp_stage_release(dg_xcp_t *x)
{
    uint32_t i;
    x->blk_skip = 0U;
    if ((x->n_runs == 0U) && (x->xfer_open == 0U)) {
        return;
    }
    drop_incomplete(x);
    drop_flagged(x, DG_XCP_RUN_BLOCK);
    for (i = 0U; i < x->n_runs; i++) {
        x->run[i].flags = (uint8_t)(x->run[i].flags | DG_XCP_RUN_REL);
    }
    dg_xcp_xfer_close(x);
}

void dg_xcp_stage_synch(dg_xcp_t *x)
{
    x->blk_skip = 0U;
    if ((x->st_chk < x->st_len) || (x->blk_left != 0U)) {
        drop_incomplete(x);
        drop_flagged(x, DG_XCP_RUN_BLOCK);
        x->blk_left = 0U;
        x->xfer_open = 0U;
        if ((x->n_runs != 0U) && ((x->run[x->n_runs - 1U].flags & DG_XCP_RUN_XFER) != 0U)) {
            x->xfer_end = x->run[x->n_runs - 1U].addr + x->run[x->n_runs - 1U].len;
        }
    }
}

/* 1 when addr lies inside an object (not at its first byte): a transfer ending there is mid-object. */
uint32_t dg_xcp_mid_object(const dg_xcp_t *x, uint32_t addr)
{
    const int32_t k = dg_xcp_obj_find(x, addr);
    return ((k >= 0) && (addr != x->cfg->objs[k].addr)) ? 1U : 0U;
}

void dg_xcp_stage_set_mta(dg_xcp_t *x, uint32_t addr)
{
    x->blk_skip = 0U;
    /* the transfer goes on only at its own end inside an object it is writing */
    x->xfer_open = ((x->xfer_open != 0U) && (addr == x->xfer_end) && (x->cfg_ok != 0U) &&
                    (dg_xcp_mid_object(x, addr) != 0U)) ? 1U : 0U;
    if ((x->xfer_open == 0U) && (x->n_runs != 0U) && (addr == x->xfer_end) && (x->cfg_ok != 0U) &&
        ((x->run[x->n_runs - 1U].flags & DG_XCP_RUN_XFER) != 0U) && (dg_xcp_mid_object(x, addr) != 0U)) {
        x->xfer_open = 1U; /* after SYNCH: back at the transfer's end */
    }
}

uint32_t dg_xcp_stage_pending(const dg_xcp_t *x)
{
    uint32_t i;
    uint32_t p = 0U;
    if ((x->st_chk < x->st_len) || (x->blk_left != 0U)) {
        p = 1U;
    }
    for (i = 0U; (p == 0U) && (i < x->n_runs); i++) {
        if (((x->run[i].flags & DG_XCP_RUN_REL) == 0U) && (obj_whole(x, x->run[i].obj) == 0U)) {
            p = 1U;
        }
    }
    return p;
}

/* The block's last frame came: its bytes are released from the hold. */
void dg_xcp_block_done(dg_xcp_t *x)
{
    uint32_t i;
    for (i = 0U; i < x->n_runs; i++) {
        x->run[i].flags = (uint8_t)(x->run[i].flags & (uint8_t)~DG_XCP_RUN_BLOCK);
    }
}

/* --- the cross-field rules (each rule: dg_xcp_rules.c) ------------------------------------------------ */

/* 1 when every rule holds with the runs in view over memory. O(rules x (count + runs)). */
static uint32_t rules_hold(const dg_xcp_t *x, const uint8_t *view)
{
    uint32_t i;
    for (i = 0U; i < x->cfg->n_rules; i++) {
        if (dg_xcp_rule_holds(x, view, &x->cfg->rules[i]) == 0U) {
            return 0U;
        }
    }
    return 1U;
}

uint32_t dg_xcp_rules_hold(const dg_xcp_t *x)
{
    uint8_t view[DG_XCP_STAGE_RUNS];
    if ((x->cfg->n_rules == 0U) || (x->n_runs == 0U)) {
        return 1U;
    }
    (void)memset(view, 1, sizeof(view)); /* every complete element staged: what commits if the master moves on now */
    return rules_hold(x, view);
}

void dg_xcp_xfer_drop(dg_xcp_t *x)
{
    drop_incomplete(x);
    drop_flagged(x, (uint8_t)(DG_XCP_RUN_XFER | DG_XCP_RUN_BLOCK));
    dg_xcp_xfer_close(x);
}

/* --- the commit ------------------------------------------------------------------------------------------ */

/* 1 when object k may commit: staged whole or every run of it released, no run of an open block, and
 * not the object the transfer is still inside. */
static uint32_t committable(const dg_xcp_t *x, uint32_t k, uint32_t cur)
{
    uint32_t i;
    uint32_t all_rel = 1U;
    if (k == cur) {
        return 0U;
    }
    for (i = 0U; i < x->n_runs; i++) {
        if (x->run[i].obj == k) {
            if ((x->run[i].flags & DG_XCP_RUN_BLOCK) != 0U) {
                return 0U;
            }
            if ((x->run[i].flags & DG_XCP_RUN_REL) == 0U) {
                all_rel = 0U;
            }
        }
    }
    return ((all_rel != 0U) || (obj_whole(x, k) != 0U)) ? 1U : 0U;
}

uint32_t dg_xcp_commit(dg_xcp_t *x)
{
    uint8_t take[DG_XCP_STAGE_RUNS];
    uint32_t cur = NO_OBJ;
    uint32_t bytes = 0U;
    uint32_t i;
    if ((x->n_runs == 0U) || (x->cfg_ok == 0U)) {
        return 0U;
    }
    if ((x->xfer_open != 0U) || (x->st_chk < x->st_len) || (x->blk_left != 0U)) {
        const dg_xcp_run_t *last = &x->run[x->n_runs - 1U];
        if (((last->flags & DG_XCP_RUN_XFER) != 0U) && (dg_xcp_mid_object(x, x->xfer_end) != 0U)) {
            cur = last->obj; /* the transfer is inside this object: it is still being written */
        }
    }
    for (i = 0U; i < x->n_runs; i++) {
        uint32_t j;
        take[i] = 2U; /* undecided */
        for (j = 0U; j < i; j++) {
            if (x->run[j].obj == x->run[i].obj) {
                take[i] = take[j];
            }
        }
        if (take[i] == 2U) {
            take[i] = (uint8_t)committable(x, x->run[i].obj, cur);
        }
    }
    for (i = 0U; i < x->n_runs; i++) {
        if (take[i] != 0U) {
            bytes += x->run[i].len;
        }
    }
    if (bytes == 0U) {
        return 0U;
    }
    if (rules_hold(x, take) == 0U) {
        /* the cross-field rules on the page this commit would make: refused, nothing is copied and
         * what it would have copied is dropped (no command to answer: counted) */
        i = x->n_runs;
        while (i > 0U) {
            i--;
            if (take[i] != 0U) {
                xcp_add(&x->stage_dropped, x->run[i].len);
                run_remove(x, i);
            }
        }
        xcp_count(&x->rule_refused);
        return 0U;
    }
    for (i = 0U; i < x->n_runs; i++) {
        if (take[i] != 0U) {
            const dg_xcp_run_t *r = &x->run[i];
            const dg_xcp_seg_t *s = &x->cfg->segs[r->seg];
            (void)memcpy(&s->ptr[r->addr - s->addr], &x->stage[r->off], r->len);
        }
    }
    i = x->n_runs;
    while (i > 0U) {
        i--;
        if (take[i] != 0U) {
            run_remove(x, i);
        }
    }
    xcp_count(&x->commits);
    xcp_add(&x->committed, bytes);
    return 1U;
}
