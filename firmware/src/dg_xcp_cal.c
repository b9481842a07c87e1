/* dieselgov firmware: the XCP slave's calibration writes (see dg_xcp.h): DOWNLOAD and DOWNLOAD_NEXT,
 * the checks of their frames and the bytes they stage; the stage itself, what the master's moves do
 * to it and the commit at the control step boundary are in dg_xcp_stage.c. The rules of both:
 *
 * The unit of a commit is the object (dg_xcp_obj_t: a value, or an array such as a table's gain row):
 * nothing of an object reaches memory until it is staged whole, or until the master has clearly
 * moved on from it; what is half written when the master goes away is dropped. In detail:
 *
 * - A transfer is a DOWNLOAD at an element's first byte and the DOWNLOADs and DOWNLOAD_NEXTs that
 *   continue it, each at the address where the one before ended (xfer_end), with no SET_MTA between,
 *   or with a SET_MTA to that very address while it lies inside an object (an object written
 *   element by element, in order, is one transfer). Its bytes are staged in runs, one per object it
 *   crosses (DG_XCP_RUN_XFER), each element checked against [min, max] once complete.
 * - Whole elements only: a DOWNLOAD of fewer than 6 bytes, and a block (DOWNLOAD n > 6) of fewer
 *   than DG_XCP_BLOCK_MAX bytes, must end at an element's end (ERR_OUT_OF_RANGE otherwise: the
 *   master's data ends there). Only a frame or block of full length may end inside an element,
 *   which the next DOWNLOAD of the transfer completes.
 * - A block's bytes (DG_XCP_RUN_BLOCK) are held until its last frame. An error inside a block is
 *   answered once; the block's remaining frames (DOWNLOAD_NEXT with the count still owed, or
 *   pyxcp's DOWNLOAD of the tail of a 7..11-byte block) are dropped unanswered (blk_skip), so that
 *   a master that sent the whole block before reading the answer stays in step.
 * - The commit copies, run by run in the order they were staged, every object that is staged whole
 *   (the union of its runs covers it) or released, and that neither an open block nor the transfer
 *   still in progress inside it holds. What remains stays staged.
 * - The master moved on from what it staged (released: DG_XCP_RUN_REL) when it sends a command
 *   that is no calibration write (anything but SET_MTA, DOWNLOAD, DOWNLOAD_NEXT, SYNCH, CONNECT,
 *   DISCONNECT), or starts a transfer in another object: its objects then commit as they are, whole
 *   elements only. An incomplete element and an open block are dropped then (never half written).
 * - Dropped, with what is half written of each object they touched (an object not staged whole
 *   loses its runs not yet released): the transfer a refused frame continued (the frame's own
 *   block whole); on DISCONNECT, CONNECT and a wrong key, and after DG_XCP_TRANSFER_TIMEOUT_US
 *   without a command (dg_xcp_tick), everything half written and not released. SYNCH drops an
 *   incomplete element and an open block only (the master repeats the command it lost).
 * - A DOWNLOAD elsewhere while an element is incomplete or a block open: ERR_SEQUENCE, the transfer
 *   dropped as above, the DOWNLOAD not executed (the master repeats it).
 */
#include <stddef.h>
#include <string.h>

#include "dg_xcp.h"
#include "dg_xcp_int.h"

#if (DG_XCP_STAGE_MAX < DG_XCP_DOWNLOAD_MAX) || (DG_XCP_STAGE_MAX > 65535U) || (DG_XCP_STAGE_RUNS > 255U)
#error "dg_xcp_cal.c needs DG_XCP_DOWNLOAD_MAX <= DG_XCP_STAGE_MAX <= 65535 and at most 255 runs"
#endif

/* --- checks of a frame ------------------------------------------------------------------------------- */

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

/* The elements completed by the bytes staged since st_chk, checked; st_chk moves past each one in
 * range. Returns 0 or ERR_OUT_OF_RANGE. The unchecked bytes lie in the last runs (one per object a
 * frame crossed); an element never crosses an object's end. */
static uint8_t stage_check(dg_xcp_t *x)
{
    while (x->st_chk < x->st_len) {
        const uint32_t pos = x->st_chk;
        uint32_t i = x->n_runs;
        const dg_xcp_run_t *r;
        const dg_xcp_obj_t *o;
        do {
            i--;
        } while ((i > 0U) && (x->run[i].off > pos));
        r = &x->run[i];
        o = &x->cfg->objs[r->obj];
        if ((pos + o->elem_size) > ((uint32_t)r->off + r->len)) {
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
 * read-only object or padding); *objs: the objects it crosses. O(objects crossed) lookups. */
static uint8_t writable(const dg_xcp_t *x, uint32_t addr, uint32_t n, uint32_t *objs)
{
    uint32_t done = 0U;
    *objs = 0U;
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
        (*objs)++;
    }
    return 0U;
}

/* 1 when at is on an element boundary of the (writable) object that holds the byte in_obj. */
static uint32_t elem_boundary(const dg_xcp_t *x, uint32_t in_obj, uint32_t at)
{
    const int32_t k = dg_xcp_obj_find(x, in_obj);
    uint32_t ok = 0U;
    if (k >= 0) {
        const dg_xcp_obj_t *o = &x->cfg->objs[k];
        if (((at - o->addr) % (uint32_t)o->elem_size) == 0U) {
            ok = 1U;
        }
    }
    return ok;
}

/* 1 when addr is the first byte of an element of a (writable) object; elem_end: end is the byte after
 * the last of one (the range before it is writable, checked). */
static uint32_t elem_start(const dg_xcp_t *x, uint32_t addr)
{
    return elem_boundary(x, addr, addr);
}

static uint32_t elem_end(const dg_xcp_t *x, uint32_t end)
{
    return elem_boundary(x, end - 1U, end);
}

/* nb bytes from data into the stage at the MTA, a run per object crossed (flags for new runs). */
static void stage_bytes(dg_xcp_t *x, const uint8_t *data, uint32_t nb, uint8_t seg, uint8_t flags)
{
    uint32_t i = 0U;
    while (i < nb) {
        const uint32_t a = x->mta + i;
        const uint32_t k = (uint32_t)dg_xcp_obj_find(x, a); /* found: the range is writable */
        const dg_xcp_obj_t *o = &x->cfg->objs[k];
        const uint32_t room = xcp_obj_span(o) - (a - o->addr);
        const uint32_t m = ((nb - i) < room) ? (nb - i) : room;
        dg_xcp_run_t *r = (x->n_runs != 0U) ? &x->run[x->n_runs - 1U] : NULL;
        uint32_t j;
        if ((r == NULL) || ((r->flags & DG_XCP_RUN_XFER) == 0U) || (r->obj != k) || ((r->addr + r->len) != a)) {
            r = &x->run[x->n_runs]; /* room checked by the caller */
            r->addr = a;
            r->off = x->st_len;
            r->len = 0U;
            r->obj = (uint16_t)k;
            r->seg = seg;
            r->flags = DG_XCP_RUN_XFER;
            x->n_runs++;
        }
        r->flags = (uint8_t)(r->flags | flags);
        for (j = 0U; j < m; j++) {
            x->stage[x->st_len + j] = data[i + j];
        }
        x->st_len = (uint16_t)(x->st_len + m);
        r->len = (uint16_t)(r->len + m);
        i += m;
    }
}

/* Stage a DOWNLOAD (next = 0) or DOWNLOAD_NEXT (next = 1) frame: nb bytes from data at the MTA, of
 * total bytes announced (DOWNLOAD: the whole block, checked at once; DOWNLOAD_NEXT: the frame);
 * must_end: the data must end at an element's end; block: the frame belongs to a block. Returns 0
 * or the error code; on an error nothing of the frame stays staged, and when the frame continued the
 * transfer, the transfer is dropped (dg_xcp_xfer_refused). */
static uint8_t stage_frame(dg_xcp_t *x, const uint8_t *data, uint32_t nb, uint32_t total, uint32_t must_end,
                           uint8_t block)
{
    const int32_t seg = dg_xcp_seg_find(x, x->mta, total, (uint8_t)DG_XCP_SEG_WRITE);
    uint32_t pend = 0U;
    uint32_t cont = 0U;
    uint32_t objs = 0U;
    uint32_t before;
    uint8_t code;
    if ((x->st_chk < x->st_len) || (x->blk_left != 0U)) {
        pend = 1U;
    }
    if (((x->xfer_open != 0U) || (pend != 0U)) && (x->txt == NULL) && (x->mta == x->xfer_end) &&
        ((seg < 0) || (seg == (int32_t)x->xfer_seg))) {
        cont = 1U; /* a range past every segment continues the transfer, to be refused with it */
    }
    if ((pend != 0U) && (cont == 0U)) {
        dg_xcp_xfer_refused(x);
        return DG_XCP_ERR_SEQUENCE;
    }
    if ((seg < 0) || (x->txt != NULL)) {
        code = DG_XCP_ERR_ACCESS_DENIED;
    } else {
        code = writable(x, x->mta, total, &objs);
    }
    if ((code == 0U) && (cont == 0U) && (elem_start(x, x->mta) == 0U)) {
        code = DG_XCP_ERR_OUT_OF_RANGE; /* a transfer starts at an element's first byte */
    }
    if ((code == 0U) && (must_end != 0U) && (elem_end(x, x->mta + total) == 0U)) {
        code = DG_XCP_ERR_OUT_OF_RANGE; /* the data ends inside an element */
    }
    if (code == 0U) {
        uint32_t append = 0U; /* the frame's first bytes extend the last run */
        if ((cont != 0U) && (x->n_runs != 0U) && ((x->run[x->n_runs - 1U].flags & DG_XCP_RUN_XFER) != 0U) &&
            ((x->run[x->n_runs - 1U].addr + x->run[x->n_runs - 1U].len) == x->mta)) {
            append = 1U;
        }
        if ((((uint32_t)x->st_len + total) > DG_XCP_STAGE_MAX) ||
            (((uint32_t)x->n_runs + objs - append) > DG_XCP_STAGE_RUNS)) {
            code = DG_XCP_ERR_MEMORY_OVERFLOW;
        }
    }
    if (code != 0U) {
        if (cont != 0U) {
            dg_xcp_xfer_refused(x);
        }
        return code;
    }
    if (cont == 0U) {
        /* a new transfer: the one before ends, and the master moved on from the objects it staged
         * but the one this transfer starts in */
        const uint32_t k = (uint32_t)dg_xcp_obj_find(x, x->mta);
        uint32_t i;
        dg_xcp_xfer_close(x);
        for (i = 0U; i < x->n_runs; i++) {
            if (x->run[i].obj != k) {
                x->run[i].flags = (uint8_t)(x->run[i].flags | DG_XCP_RUN_REL);
            }
        }
        x->xfer_seg = (uint8_t)seg;
    }
    before = x->st_len;
    stage_bytes(x, data, nb, (uint8_t)seg, block);
    x->xfer_open = 1U;
    x->xfer_end = x->mta + nb;
    code = stage_check(x);
    if (code != 0U) {
        dg_xcp_stage_truncate(x, before); /* nothing of the frame stays */
        dg_xcp_xfer_refused(x);           /* and the transfer it continued goes with it */
        return code;
    }
    x->mta += nb;
    return 0U;
}

/* --- DOWNLOAD and DOWNLOAD_NEXT ------------------------------------------------------------------------- */

/* The frame of a DOWNLOAD or DOWNLOAD_NEXT: *n its count byte, *nb the data bytes it carries. Returns
 * 0 to go on; DG_XCP_MAX_CTO + 1 for a frame of a refused block, dropped unanswered; or the length
 * of the refusal written to resp: the frame shorter than the bytes it announces (ERR_CMD_SYNTAX),
 * calibration locked (ERR_ACCESS_LOCKED). */
static uint32_t data_frame(dg_xcp_t *x, const uint8_t *d, uint32_t len, uint8_t *resp, uint32_t *n, uint32_t *nb)
{
    *n = (len < 2U) ? 0U : d[1];
    *nb = (*n < DG_XCP_DOWNLOAD_MAX) ? *n : DG_XCP_DOWNLOAD_MAX;
    if (len < (2U + *nb)) {
        x->blk_skip = 0U;
        return dg_xcp_refuse(x, DG_XCP_ERR_CMD_SYNTAX, resp); /* the length byte and the bytes it announces */
    }
    if (x->blk_skip != 0U) {
        if ((*n == x->blk_skip) && ((d[0] == DG_XCP_CMD_DOWNLOAD_NEXT) || (*n <= *nb))) {
            x->blk_skip = (uint16_t)(x->blk_skip - *nb);
            xcp_count(&x->blk_skipped);
            return DG_XCP_MAX_CTO + 1U;
        }
        x->blk_skip = 0U;
    }
    if ((x->locked & DG_XCP_RES_CAL_PAG) != 0U) {
        x->blk_skip = (uint16_t)((*n > *nb) ? (*n - *nb) : 0U); /* a locked block: its frames go unanswered */
        return dg_xcp_refuse(x, DG_XCP_ERR_ACCESS_LOCKED, resp);
    }
    return 0U;
}

/* A refusal inside a block: the frames that still follow it (the master's count after this one)
 * are dropped unanswered. */
static uint32_t block_refused(dg_xcp_t *x, uint32_t n, uint32_t nb, uint32_t r)
{
    x->blk_skip = (uint16_t)((n > nb) ? (n - nb) : 0U);
    return r;
}

/* The answer to a calibration write once its bytes are staged: positive when the page's cross-field
 * rules hold for what would commit (dg_xcp_rules_hold), else ERR_OUT_OF_RANGE and the transfer dropped
 * whole (the objects it staged whole with it; what earlier writes staged stays). */
static uint32_t answer(dg_xcp_t *x, uint8_t *resp)
{
    if (dg_xcp_rules_hold(x) == 0U) {
        dg_xcp_xfer_drop(x);
        return dg_xcp_refuse(x, DG_XCP_ERR_OUT_OF_RANGE, resp);
    }
    return xcp_positive(x, resp, 1U);
}

/* DOWNLOAD n data: n <= 6 bytes in this frame; n > 6 opens a block (this frame's 6 bytes, the rest by
 * DOWNLOAD_NEXT, no response until its last frame). */
uint32_t dg_xcp_download(dg_xcp_t *x, const uint8_t *d, uint32_t len, uint8_t *resp)
{
    uint32_t n;
    uint32_t nb;
    uint32_t r;
    uint32_t must_end;
    uint32_t closing;
    uint8_t code;
    r = data_frame(x, d, len, resp, &n, &nb);
    if (r > DG_XCP_MAX_CTO) {
        return 0U;
    }
    if (r != 0U) {
        return r;
    }
    if ((n == 0U) || (n > DG_XCP_BLOCK_MAX)) {
        return block_refused(x, n, nb, dg_xcp_refuse(x, DG_XCP_ERR_OUT_OF_RANGE, resp));
    }
    /* a contiguous DOWNLOAD closes an open block and continues the transfer (pyxcp sends the tail of
     * a 7..11-byte block so): its bytes belong to the block */
    must_end = 0U;
    if (((n > nb) && (n < DG_XCP_BLOCK_MAX)) || ((n <= nb) && (n < DG_XCP_DOWNLOAD_MAX))) {
        must_end = 1U; /* not of full length: the master's data ends here */
    }
    closing = 0U;
    if ((x->blk_left != 0U) && (x->mta == x->xfer_end) && (x->txt == NULL)) {
        closing = 1U;
        x->blk_left = 0U;
    }
    code = stage_frame(x, &d[2], nb, n, must_end, ((n > nb) || (closing != 0U)) ? DG_XCP_RUN_BLOCK : 0U);
    if (code != 0U) {
        return block_refused(x, n, nb, dg_xcp_refuse(x, code, resp));
    }
    if (n > nb) {
        x->blk_left = (uint16_t)(n - nb);
        return 0U;
    }
    if (closing != 0U) {
        dg_xcp_block_done(x);
    }
    return answer(x, resp);
}

/* DOWNLOAD_NEXT n data: the next frame of the open block, n = the bytes it still owes (else
 * ERR_SEQUENCE with the expected count, and the block is dropped); the response after the last. */
uint32_t dg_xcp_download_next(dg_xcp_t *x, const uint8_t *d, uint32_t len, uint8_t *resp)
{
    uint32_t n;
    uint32_t nb;
    uint32_t r;
    uint8_t code;
    r = data_frame(x, d, len, resp, &n, &nb);
    if (r > DG_XCP_MAX_CTO) {
        return 0U;
    }
    if (r != 0U) {
        return r;
    }
    if ((x->blk_left == 0U) || (n != x->blk_left)) {
        const uint32_t expected = x->blk_left;
        if (expected != 0U) {
            dg_xcp_xfer_refused(x); /* the block is broken (a frame lost) */
        }
        r = dg_xcp_refuse(x, DG_XCP_ERR_SEQUENCE, resp);
        resp[2] = (uint8_t)expected; /* the count the slave expected (0: no block open) */
        return block_refused(x, n, nb, r + 1U);
    }
    code = stage_frame(x, &d[2], nb, nb, 0U, DG_XCP_RUN_BLOCK);
    if (code != 0U) {
        return block_refused(x, n, nb, dg_xcp_refuse(x, code, resp));
    }
    x->blk_left = (uint16_t)(x->blk_left - nb);
    if (x->blk_left != 0U) {
        return 0U;
    }
    dg_xcp_block_done(x);
    return answer(x, resp);
}

