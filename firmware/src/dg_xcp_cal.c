/* dieselgov firmware: the XCP slave's calibration staging (see dg_xcp.h): DOWNLOAD, DOWNLOAD_NEXT
 * and the commit at the control step boundary.
 *
 * The stage: DOWNLOADs append their bytes to stage[] in runs, one run per contiguous transfer
 * (a DOWNLOAD at the end of the last run extends it while no SET_MTA came between; otherwise it
 * starts a run, at the first byte of an element). Within the last run, stage[0 .. st_chk) is made
 * of complete elements that passed their range check; stage[st_chk .. st_len) is an element still
 * incomplete (elements may straddle frames). An open block (blk_left != 0) holds back its bytes from
 * blk_hold on until its last DOWNLOAD_NEXT. Earlier runs are complete. dg_xcp_commit copies
 * stage[0 .. limit) (limit = blk_hold with a block open, st_chk otherwise) into memory and keeps
 * the rest as the only run.
 *
 * A refused DOWNLOAD or DOWNLOAD_NEXT discards the transfer it continues (the last run, when the
 * frame would extend it), nothing of it is written. A DOWNLOAD elsewhere while the last run has an
 * incomplete element or an open block: ERR_SEQUENCE, that element (or block) is discarded and the
 * DOWNLOAD is not executed (the master repeats it). A contiguous DOWNLOAD while a block is open
 * closes the block with what it received and continues the transfer (pyxcp sends the tail of a
 * 7..11-byte block as a DOWNLOAD rather than a DOWNLOAD_NEXT).
 */
#include <stddef.h>
#include <string.h>

#include "dg_xcp.h"
#include "dg_xcp_int.h"

#if (DG_XCP_STAGE_MAX < DG_XCP_DOWNLOAD_MAX) || (DG_XCP_STAGE_MAX > 65535U)
#error "dg_xcp_cal.c needs DG_XCP_DOWNLOAD_MAX <= DG_XCP_STAGE_MAX <= 65535"
#endif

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

/* The stage cut back to cut bytes: cut lies within the last run (the earlier runs are complete and
 * stay); the open block is closed. */
static void stage_cut(dg_xcp_t *x, uint32_t cut)
{
    if ((cut < x->st_len) && (x->n_runs != 0U)) {
        dg_xcp_run_t *r = &x->run[x->n_runs - 1U];
        xcp_add(&x->stage_dropped, (uint32_t)x->st_len - cut);
        if (cut <= r->off) {
            x->n_runs--;
        } else {
            r->len = (uint16_t)(cut - r->off);
        }
        x->st_len = (uint16_t)cut;
    }
    if (x->st_chk > x->st_len) {
        x->st_chk = x->st_len;
    }
    x->blk_left = 0U;
    x->blk_hold = 0U;
}

/* The pending part of the last run (an incomplete element, an open block's bytes) dropped. */
void dg_xcp_stage_drop_pending(dg_xcp_t *x)
{
    stage_cut(x, (x->blk_left != 0U) ? x->blk_hold : x->st_chk);
}

/* The transfer the last run holds dropped whole (a refused frame that continued it). */
static void stage_drop_run(dg_xcp_t *x)
{
    if (x->n_runs != 0U) {
        stage_cut(x, x->run[x->n_runs - 1U].off);
    }
    x->run_open = 0U;
}

/* 1 when the element at stage[pos ..] of object o is within [min, max]: decoded in the CPU's byte
 * order, compared as unsigned words (signed values offset by 2^63 to keep their order: no
 * conversion of an out-of-range unsigned value to a signed type). */
static uint32_t value_ok(const dg_xcp_t *x, const dg_xcp_obj_t *o, uint32_t pos)
{
    const uint32_t es = o->elem_size;
    const uint64_t top = 0x8000000000000000ULL;
    uint64_t u = 0U;
    uint32_t i;
    for (i = 0U; i < es; i++) {
#if (DG_XCP_BIG_ENDIAN != 0)
        u = (u << 8) | (uint64_t)x->stage[pos + i];
#else
        u = (u << 8) | (uint64_t)x->stage[pos + es - 1U - i];
#endif
    }
    if (o->is_signed != 0U) {
        if (es < 8U) {
            const uint32_t bits = (8U * es) - 1U;
            const uint64_t sign = (uint64_t)1U << bits;
            u = (u ^ sign) - sign; /* sign-extended, modulo 2^64 */
        }
        return (((u ^ top) >= ((uint64_t)o->min ^ top)) && ((u ^ top) <= ((uint64_t)o->max ^ top))) ? 1U : 0U;
    }
    /* unsigned: 0 <= min <= max (dg_xcp_init) */
    return ((u >= (uint64_t)o->min) && (u <= (uint64_t)o->max)) ? 1U : 0U;
}

/* The elements of the last run completed by the bytes staged since st_chk, checked; st_chk moves past
 * each one in range. Returns 0 or ERR_OUT_OF_RANGE. At most DG_XCP_DOWNLOAD_MAX elements per frame. */
static uint8_t stage_check(dg_xcp_t *x)
{
    const dg_xcp_run_t *r = &x->run[x->n_runs - 1U];
    while (x->st_chk < x->st_len) {
        const uint32_t pos = x->st_chk;
        const uint32_t addr = r->addr + (pos - r->off);
        const int32_t k = dg_xcp_obj_find(x, addr); /* found: every staged byte is inside an object */
        const dg_xcp_obj_t *o;
        if (k < 0) {
            return DG_XCP_ERR_WRITE_PROTECTED;
        }
        o = &x->cfg->objs[k];
        if ((pos + o->elem_size) > x->st_len) {
            break; /* incomplete: the next frame completes it */
        }
        if (value_ok(x, o, pos) == 0U) {
            return DG_XCP_ERR_OUT_OF_RANGE;
        }
        x->st_chk = (uint16_t)(pos + o->elem_size);
    }
    return 0U;
}

/* 0 when every byte of [addr, addr + n) is inside a writable object, else ERR_WRITE_PROTECTED (a
 * read-only object or padding). O(n) lookups. */
static uint8_t writable(const dg_xcp_t *x, uint32_t addr, uint32_t n)
{
    uint32_t done = 0U;
    while (done < n) {
        const uint32_t a = addr + done;
        const int32_t k = dg_xcp_obj_find(x, a);
        const dg_xcp_obj_t *o;
        if (k < 0) {
            return DG_XCP_ERR_WRITE_PROTECTED;
        }
        o = &x->cfg->objs[k];
        if (o->writable == 0U) {
            return DG_XCP_ERR_WRITE_PROTECTED;
        }
        done += xcp_obj_span(o) - (a - o->addr); /* to the object's end (>= 1 byte) */
    }
    return 0U;
}

/* 1 when addr is the first byte of an element of a (writable) object. */
static uint32_t elem_start(const dg_xcp_t *x, uint32_t addr)
{
    const int32_t k = dg_xcp_obj_find(x, addr);
    uint32_t ok = 0U;
    if (k >= 0) {
        const dg_xcp_obj_t *o = &x->cfg->objs[k];
        if (((addr - o->addr) % (uint32_t)o->elem_size) == 0U) {
            ok = 1U;
        }
    }
    return ok;
}

/* Stage a DOWNLOAD (next = 0) or DOWNLOAD_NEXT (next = 1) frame: nb bytes from data at the MTA, of
 * total bytes announced (DOWNLOAD: the whole block, checked at once; DOWNLOAD_NEXT: the frame).
 * Returns 0 or the error code; on an error nothing of the frame stays staged and the transfer it
 * continued is dropped. */
static uint8_t stage_frame(dg_xcp_t *x, const uint8_t *data, uint32_t nb, uint32_t total, uint32_t next)
{
    uint32_t pend = 0U;
    const int32_t seg = dg_xcp_seg_find(x, x->mta, total, (uint8_t)DG_XCP_SEG_WRITE);
    uint32_t cont = 0U;
    uint8_t code;
    uint32_t i;
    if ((x->st_chk < x->st_len) || (x->blk_left != 0U)) {
        pend = 1U;
    }
    if ((x->n_runs != 0U) && (x->txt == NULL) && ((x->run_open != 0U) || (pend != 0U))) {
        const dg_xcp_run_t *r = &x->run[x->n_runs - 1U];
        /* at the run's end and not in another segment (one that starts there: a new transfer); a
         * range past every segment continues the transfer, to be refused with it */
        if ((x->mta == (r->addr + r->len)) && ((seg < 0) || (seg == (int32_t)r->seg))) {
            cont = 1U;
        }
    }
    if ((pend != 0U) && (cont == 0U)) {
        dg_xcp_stage_drop_pending(x);
        return DG_XCP_ERR_SEQUENCE;
    }
    if ((next == 0U) && (cont != 0U)) {
        x->blk_left = 0U; /* a contiguous DOWNLOAD closes an open block (pyxcp, see above) */
    }
    if ((seg < 0) || (x->txt != NULL)) {
        code = DG_XCP_ERR_ACCESS_DENIED;
    } else {
        code = writable(x, x->mta, total);
    }
    if ((code == 0U) && (cont == 0U)) {
        if (x->n_runs >= DG_XCP_STAGE_RUNS) {
            code = DG_XCP_ERR_MEMORY_OVERFLOW;
        } else if (elem_start(x, x->mta) == 0U) {
            code = DG_XCP_ERR_OUT_OF_RANGE; /* a transfer starts at an element's first byte */
        } else {
            dg_xcp_run_t *r = &x->run[x->n_runs];
            r->addr = x->mta;
            r->off = x->st_len;
            r->len = 0U;
            r->seg = (uint8_t)seg;
        }
    }
    if ((code == 0U) && (((uint32_t)x->st_len + total) > DG_XCP_STAGE_MAX)) {
        code = DG_XCP_ERR_MEMORY_OVERFLOW;
    }
    if (code != 0U) {
        if (cont != 0U) {
            stage_drop_run(x);
        }
        return code;
    }
    if (cont == 0U) {
        x->n_runs++; /* the run set up above */
    }
    for (i = 0U; i < nb; i++) {
        x->stage[x->st_len + i] = data[i];
    }
    x->st_len = (uint16_t)(x->st_len + nb);
    x->run[x->n_runs - 1U].len = (uint16_t)(x->run[x->n_runs - 1U].len + nb);
    x->run_open = 1U;
    code = stage_check(x);
    if (code != 0U) {
        stage_drop_run(x); /* the transfer, this frame included */
        return code;
    }
    x->mta += nb;
    return 0U;
}

/* The frame of a DOWNLOAD or DOWNLOAD_NEXT: *n its count byte, *nb the data bytes it carries. Returns
 * 0, or the length of the refusal written to resp: the frame shorter than the bytes it announces
 * (ERR_CMD_SYNTAX), calibration locked (ERR_ACCESS_LOCKED). */
static uint32_t data_frame(dg_xcp_t *x, const uint8_t *d, uint32_t len, uint8_t *resp, uint32_t *n, uint32_t *nb)
{
    *n = (len < 2U) ? 0U : d[1];
    *nb = (*n < DG_XCP_DOWNLOAD_MAX) ? *n : DG_XCP_DOWNLOAD_MAX;
    if (len < (2U + *nb)) {
        return dg_xcp_refuse(x, DG_XCP_ERR_CMD_SYNTAX, resp); /* the length byte and the bytes it announces */
    }
    if ((x->locked & DG_XCP_RES_CAL_PAG) != 0U) {
        return dg_xcp_refuse(x, DG_XCP_ERR_ACCESS_LOCKED, resp);
    }
    return 0U;
}

/* DOWNLOAD n data: n <= 6 bytes in this frame; n > 6 opens a block (this frame's 6 bytes, the rest by
 * DOWNLOAD_NEXT, no response until its last frame). */
uint32_t dg_xcp_download(dg_xcp_t *x, const uint8_t *d, uint32_t len, uint8_t *resp)
{
    uint32_t n;
    uint32_t nb;
    uint32_t refused;
    uint16_t hold;
    uint8_t code;
    refused = data_frame(x, d, len, resp, &n, &nb);
    if (refused != 0U) {
        return refused;
    }
    if ((n == 0U) || (n > DG_XCP_BLOCK_MAX)) {
        return dg_xcp_refuse(x, DG_XCP_ERR_OUT_OF_RANGE, resp);
    }
    hold = x->st_chk;
    code = stage_frame(x, &d[2], nb, n, 0U);
    if (code != 0U) {
        return dg_xcp_refuse(x, code, resp);
    }
    if (n > nb) {
        x->blk_hold = (hold < x->st_chk) ? hold : x->st_chk; /* the last element boundary before the block */
        x->blk_left = (uint16_t)(n - nb);
        return 0U;
    }
    return xcp_positive(x, resp, 1U);
}

/* DOWNLOAD_NEXT n data: the next frame of the open block, n = the bytes it still owes (else
 * ERR_SEQUENCE with the expected count, and the block is dropped); the response after the last. */
uint32_t dg_xcp_download_next(dg_xcp_t *x, const uint8_t *d, uint32_t len, uint8_t *resp)
{
    uint32_t n;
    uint32_t nb;
    uint32_t refused;
    uint8_t code;
    refused = data_frame(x, d, len, resp, &n, &nb);
    if (refused != 0U) {
        return refused;
    }
    if ((x->blk_left == 0U) || (n != x->blk_left)) {
        const uint32_t expected = x->blk_left;
        uint32_t r;
        if (expected != 0U) {
            dg_xcp_stage_drop_pending(x); /* the block is broken (a frame lost) */
        }
        r = dg_xcp_refuse(x, DG_XCP_ERR_SEQUENCE, resp);
        resp[2] = (uint8_t)expected; /* the count the slave expected (0: no block open) */
        return r + 1U;
    }
    code = stage_frame(x, &d[2], nb, nb, 1U);
    if (code != 0U) {
        return dg_xcp_refuse(x, code, resp);
    }
    x->blk_left = (uint16_t)(x->blk_left - nb);
    if (x->blk_left != 0U) {
        return 0U;
    }
    x->blk_hold = 0U;
    return xcp_positive(x, resp, 1U);
}

uint32_t dg_xcp_commit(dg_xcp_t *x)
{
    const uint32_t limit = (x->blk_left != 0U) ? x->blk_hold : x->st_chk;
    uint32_t rem;
    uint32_t i;
    if ((limit == 0U) || (x->cfg_ok == 0U)) {
        return 0U;
    }
    for (i = 0U; i < x->n_runs; i++) {
        const dg_xcp_run_t *r = &x->run[i];
        if (r->off < limit) {
            const uint32_t end = (((uint32_t)r->off + r->len) < limit) ? ((uint32_t)r->off + r->len) : limit;
            const dg_xcp_seg_t *s = &x->cfg->segs[r->seg];
            (void)memcpy(&s->ptr[r->addr - s->addr], &x->stage[r->off], end - r->off);
        }
    }
    /* what stays: stage[limit .. st_len), the tail of the last run (an incomplete element, an open
     * block), moved to the front */
    rem = (uint32_t)x->st_len - limit;
    if (rem != 0U) {
        dg_xcp_run_t *r = &x->run[x->n_runs - 1U];
        const dg_xcp_run_t tail = { r->addr + (limit - r->off), 0U, (uint16_t)rem, r->seg };
        for (i = 0U; i < rem; i++) {
            x->stage[i] = x->stage[limit + i];
        }
        x->run[0] = tail;
        x->n_runs = 1U;
    } else {
        x->n_runs = 0U;
        x->run_open = 0U;
    }
    x->st_len = (uint16_t)rem;
    x->st_chk = (uint16_t)(x->st_chk - limit);
    x->blk_hold = 0U; /* an open block's bytes start the stage now */
    xcp_count(&x->commits);
    xcp_add(&x->committed, limit);
    return 1U;
}

