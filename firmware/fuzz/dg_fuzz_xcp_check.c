/* dieselgov fuzz target: the invariants of an XCP slave (see dg_fuzz_xcp.c), written apart from the
 * firmware's own code (a byte map where the firmware grows an interval, say), so that the two would
 * have to be wrong the same way for a finding to pass. */
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "dg_fuzz.h"
#include "dg_fuzz_xcp.h"
#include "dg_xcp.h"

unsigned long long st_xcp_ecu_frames;

void fx_fail(const char *who, const char *what, unsigned long a, unsigned long b)
{
    char msg[200];
    (void)snprintf(msg, sizeof(msg), "%s: %s", who, what);
    fz_fail(msg, a, b);
}

void fx_tally_response(fx_tally_t *t, uint8_t was_connected, const uint8_t *data, uint32_t len, const uint8_t *resp,
                       uint32_t n, const char *who)
{
    st_xcp_frames++;
    if (n > DG_XCP_MAX_CTO) {
        fx_fail(who, "response longer than MAX_CTO", n, len);
    }
    if ((n != 0U) && (resp[0] == DG_XCP_PID_RES)) {
        t->ok++;
        st_xcp_positive++;
    } else if ((n >= 2U) && (resp[0] == DG_XCP_PID_ERR)) {
        t->err[resp[1]]++;
        st_xcp_refused++;
    } else if (n != 0U) {
        fx_fail(who, "response neither FF nor FE", resp[0], n);
    } else {
        /* no response: before CONNECT, within a block, or a frame of a refused block */
    }
    if ((was_connected == 0U) && (n != 0U) && ((len == 0U) || (data[0] != DG_XCP_CMD_CONNECT))) {
        fx_fail(who, "answered while disconnected", (len != 0U) ? data[0] : 0U, n);
    }
}

void fx_check_counts(const dg_xcp_t *x, const fx_tally_t *t, const char *who)
{
    const unsigned long long refused = (unsigned long long)x->cmd_unknown + x->cmd_syntax + x->out_of_range +
                                       x->write_protected + x->access_denied + x->access_locked + x->sequence +
                                       x->daq_config + x->daq_active + x->memory_overflow + x->synch + x->key_delayed;
    unsigned long long seen = 0U;
    uint32_t c;
    for (c = 0U; c < 256U; c++) {
        seen += t->err[c];
    }
    if ((x->positive != t->ok) || (refused != seen) || (x->access_locked != t->err[DG_XCP_ERR_ACCESS_LOCKED]) ||
        (x->out_of_range != t->err[DG_XCP_ERR_OUT_OF_RANGE]) || (x->access_denied != t->err[DG_XCP_ERR_ACCESS_DENIED]) ||
        (x->sequence != t->err[DG_XCP_ERR_SEQUENCE]) || (x->write_protected != t->err[DG_XCP_ERR_WRITE_PROTECTED]) ||
        (x->synch != t->err[DG_XCP_ERR_CMD_SYNCH]) ||
        (x->key_delayed != t->err[DG_XCP_ERR_RESOURCE_TEMPORARY_NOT_ACCESSIBLE])) {
        fx_fail(who, "a response not counted once under its code", x->positive, (unsigned long)t->ok);
    }
    if ((x->n_daq > DG_XCP_DAQ_LISTS) || (x->n_odt > DG_XCP_ODTS) || (x->n_entry > DG_XCP_ENTRIES)) {
        fx_fail(who, "DAQ pools", x->n_odt, x->n_entry);
    }
}

static uint32_t span_of(const dg_xcp_obj_t *o)
{
    return (uint32_t)o->count * o->elem_size;
}

/* 1 when addr lies inside an object, not at its first byte (a linear search, apart from the firmware's) */
static uint32_t inside_object(const dg_xcp_t *x, uint32_t addr)
{
    uint32_t i;
    for (i = 0U; i < x->cfg->n_objs; i++) {
        const dg_xcp_obj_t *o = &x->cfg->objs[i];
        if ((addr > o->addr) && ((addr - o->addr) < span_of(o))) {
            return 1U;
        }
    }
    return 0U;
}

/* 1 when object k's bytes are all staged (the incomplete element's excluded): a byte map */
static uint32_t staged_whole(const dg_xcp_t *x, uint32_t k)
{
    static uint8_t map[DG_XCP_STAGE_MAX];
    const dg_xcp_obj_t *o = &x->cfg->objs[k];
    const uint32_t span = span_of(o);
    uint32_t i;
    uint32_t b;
    if (span > DG_XCP_STAGE_MAX) {
        return 0U;
    }
    (void)memset(map, 0, span);
    for (i = 0U; i < x->n_runs; i++) {
        const dg_xcp_run_t *r = &x->run[i];
        if (r->obj == k) {
            for (b = 0U; b < r->len; b++) {
                if (((uint32_t)r->off + b) < x->st_chk) {
                    map[r->addr - o->addr + b] = 1U;
                }
            }
        }
    }
    for (b = 0U; b < span; b++) {
        if (map[b] == 0U) {
            return 0U;
        }
    }
    return 1U;
}

uint32_t fx_committable(const dg_xcp_t *x, uint32_t k)
{
    uint32_t i;
    uint32_t any = 0U;
    uint32_t all_rel = 1U;
    for (i = 0U; i < x->n_runs; i++) {
        if (x->run[i].obj == k) {
            any = 1U;
            if ((x->run[i].flags & DG_XCP_RUN_BLOCK) != 0U) {
                return 0U;
            }
            if ((x->run[i].flags & DG_XCP_RUN_REL) == 0U) {
                all_rel = 0U;
            }
        }
    }
    if (any == 0U) {
        return 0U;
    }
    if ((x->n_runs != 0U) && (x->run[x->n_runs - 1U].obj == k) &&
        ((x->run[x->n_runs - 1U].flags & DG_XCP_RUN_XFER) != 0U) &&
        ((x->xfer_open != 0U) || (x->st_chk < x->st_len) || (x->blk_left != 0U)) &&
        (inside_object(x, x->xfer_end) != 0U)) {
        return 0U; /* the transfer is still inside it */
    }
    return ((all_rel != 0U) || (staged_whole(x, k) != 0U)) ? 1U : 0U;
}

void fx_check_stage(const dg_xcp_t *x, const char *who)
{
    uint32_t off = 0U;
    uint32_t block = 0U;
    uint32_t i;
    if ((x->st_chk > x->st_len) || (x->st_len > DG_XCP_STAGE_MAX) || (x->n_runs > DG_XCP_STAGE_RUNS)) {
        fx_fail(who, "stage indices", x->st_len, x->st_chk);
    }
    for (i = 0U; i < x->n_runs; i++) {
        const dg_xcp_run_t *r = &x->run[i];
        const dg_xcp_obj_t *o;
        const dg_xcp_seg_t *s;
        if ((r->off != off) || (r->len == 0U) || (r->obj >= x->cfg->n_objs) || (r->seg >= x->cfg->n_segs) ||
            ((r->flags & (uint8_t)~(DG_XCP_RUN_XFER | DG_XCP_RUN_BLOCK | DG_XCP_RUN_REL)) != 0U)) {
            fx_fail(who, "a run out of place in the stage", i, r->off);
            return;
        }
        o = &x->cfg->objs[r->obj];
        s = &x->cfg->segs[r->seg];
        if ((o->writable == 0U) || (r->addr < o->addr) || ((r->addr - o->addr) + r->len > span_of(o)) ||
            ((s->flags & DG_XCP_SEG_WRITE) == 0U) || (r->addr < s->addr) || ((r->addr - s->addr) + r->len > s->size)) {
            fx_fail(who, "a run outside its writable object and segment", r->addr, r->len);
        }
        if ((r->flags & DG_XCP_RUN_BLOCK) != 0U) {
            block = 1U;
        }
        off += r->len;
    }
    if (off != x->st_len) {
        fx_fail(who, "the runs do not add up to the stage", off, x->st_len);
    }
    if (x->st_chk < x->st_len) {
        const dg_xcp_run_t *r = &x->run[x->n_runs - 1U];
        const dg_xcp_obj_t *o = &x->cfg->objs[r->obj];
        const uint32_t at = r->addr + (x->st_chk - r->off) - o->addr;
        if ((x->st_chk < r->off) || ((x->st_len - x->st_chk) >= o->elem_size) || ((at % o->elem_size) != 0U)) {
            fx_fail(who, "an incomplete element that is not one element's start in the last run", x->st_chk, x->st_len);
        }
    }
    if ((x->blk_left != 0U) && (block == 0U)) {
        fx_fail(who, "an open block without its runs", x->blk_left, x->xfer_open);
    }
    if (x->connected == 0U) {
        if ((x->blk_left != 0U) || (x->st_chk != x->st_len) || (block != 0U)) {
            fx_fail(who, "disconnected with an open block or an incomplete element", x->blk_left, x->st_len);
        }
        for (i = 0U; i < x->n_runs; i++) {
            if (((x->run[i].flags & DG_XCP_RUN_REL) == 0U) && (staged_whole(x, x->run[i].obj) == 0U)) {
                fx_fail(who, "disconnected, an object half written and not released is still staged", x->run[i].addr,
                        x->run[i].obj);
            }
        }
    }
}

/* An element of an object's memory: the CPU's byte order. */
static uint64_t element(const uint8_t *p, uint32_t n)
{
    uint64_t u = 0U;
    uint32_t i;
    for (i = 0U; i < n; i++) {
#if (DG_XCP_BIG_ENDIAN != 0)
        u = (u << 8) | p[i];
#else
        u = (u << 8) | p[n - 1U - i];
#endif
    }
    return u;
}

void fx_check_ranges(const dg_xcp_t *x, const char *who)
{
    uint32_t i;
    if (x->cfg_ok == 0U) {
        return;
    }
    for (i = 0U; i < x->cfg->n_objs; i++) {
        const dg_xcp_obj_t *o = &x->cfg->objs[i];
        const dg_xcp_seg_t *s = NULL;
        uint32_t j;
        if (o->writable == 0U) {
            continue;
        }
        for (j = 0U; j < x->cfg->n_segs; j++) {
            const dg_xcp_seg_t *c = &x->cfg->segs[j];
            if (((c->flags & DG_XCP_SEG_WRITE) != 0U) && (o->addr >= c->addr) && ((o->addr - c->addr) < c->size)) {
                s = c;
            }
        }
        if (s == NULL) {
            fx_fail(who, "a writable object outside the writable segments", o->addr, 0U);
            return;
        }
        for (j = 0U; j < o->count; j++) {
            uint64_t u = element(&s->ptr[o->addr - s->addr + j * o->elem_size], o->elem_size);
            if (o->is_signed != 0U) {
                if (o->elem_size < 8U) {
                    const uint64_t sign = (uint64_t)1U << (8U * o->elem_size - 1U);
                    u = (u ^ sign) - sign;
                }
                if (((int64_t)u < o->min) || ((int64_t)u > o->max)) {
                    fx_fail(who, "a signed calibration value outside its range", o->addr + j * o->elem_size,
                            (unsigned long)u);
                }
            } else if ((u < (uint64_t)o->min) || (u > (uint64_t)o->max)) {
                fx_fail(who, "an unsigned calibration value outside its range", o->addr + j * o->elem_size,
                        (unsigned long)u);
            }
        }
    }
}
