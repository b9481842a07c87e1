/* dieselgov firmware: the XCP slave's cross-field rules (see dg_xcp.h and dg_xcp_cal.c, whose head
 * states them): one rule of the configuration's hook, run on the calibration page as it would be with a
 * set of the stage's runs laid over it (the stage and the commit run every rule, dg_xcp_stage.c); and
 * the check at init that the rules are well formed. */
#include <stddef.h>
#include <string.h>

#include "dg_xcp.h"
#include "dg_xcp_int.h"

/* The bytes [addr, addr + len) as the page would read with the runs marked in view (view[i] != 0) over
 * memory, in the order staged, into buf; 0, or 1 (buf zeroed) when the range is not inside a readable
 * segment. Scaling and overflow: the range lies inside one segment (dg_xcp_seg_find: no wrap), each
 * run inside one object of a segment; their overlap [lo, hi) is taken before any copy, and the last
 * run's bytes end at st_chk (the incomplete element after it is never laid over). */
static uint32_t staged_read(const dg_xcp_t *x, const uint8_t *view, uint32_t addr, uint8_t *buf, uint32_t len)
{
    const int32_t sk = dg_xcp_seg_find(x, addr, len, (uint8_t)DG_XCP_SEG_READ);
    const dg_xcp_seg_t *s;
    uint32_t i;
    (void)memset(buf, 0, len);
    if (sk < 0) {
        return 1U;
    }
    s = &x->cfg->segs[sk];
    (void)memcpy(buf, &s->ptr[addr - s->addr], len);
    for (i = 0U; i < x->n_runs; i++) {
        const dg_xcp_run_t *r = &x->run[i];
        uint32_t rlen = r->len;
        if (((i + 1U) == x->n_runs) && (((uint32_t)r->off + rlen) > x->st_chk)) {
            rlen = (x->st_chk > r->off) ? ((uint32_t)x->st_chk - r->off) : 0U; /* the checked part only */
        }
        if ((view[i] != 0U) && (rlen != 0U)) {
            const uint32_t lo = (r->addr > addr) ? r->addr : addr;
            const uint32_t r_end = r->addr + rlen;
            const uint32_t end = addr + len;
            const uint32_t hi = (r_end < end) ? r_end : end;
            if (lo < hi) {
                (void)memcpy(&buf[lo - addr], &x->stage[(uint32_t)r->off + (lo - r->addr)], hi - lo);
            }
        }
    }
    return 0U;
}

/* The signed 32-bit element at view bytes b[0 .. 4) (in the CPU's byte order, as the page and the stage
 * hold it), as int64. Scaling and overflow: decoded unsigned, offset by 2^31 to keep its order (no
 * conversion of an out-of-range unsigned value to a signed type), then moved back in int64. */
static int64_t elem32(const uint8_t *b)
{
    uint32_t u;
    uint32_t off;
    int64_t v;
#if (DG_XCP_BIG_ENDIAN != 0)
    u = ((uint32_t)b[0] << 24) | ((uint32_t)b[1] << 16) | ((uint32_t)b[2] << 8) | (uint32_t)b[3];
#else
    u = ((uint32_t)b[3] << 24) | ((uint32_t)b[2] << 16) | ((uint32_t)b[1] << 8) | (uint32_t)b[0];
#endif
    off = u ^ 0x80000000U; /* the value plus 2^31, in 0 .. 2^32 - 1 */
    v = (int64_t)off;
    v -= (int64_t)0x80000000UL;
    return v;
}

/* 1 when a run marked in view overlaps [addr, addr + len). */
static uint32_t touched(const dg_xcp_t *x, const uint8_t *view, uint32_t addr, uint32_t len)
{
    uint32_t i;
    for (i = 0U; i < x->n_runs; i++) {
        const dg_xcp_run_t *r = &x->run[i];
        if ((view[i] != 0U) && (r->addr < (addr + len)) && (addr < (r->addr + r->len))) {
            return 1U;
        }
    }
    return 0U;
}

/* 1 when rule r holds on the page with the runs in view over memory (a rule no marked run touches is
 * not read: memory keeps it). Scaling and overflow: a sum of at most DG_XCP_RULE_COUNT_MAX int32 is
 * below 2^36 in magnitude. */
uint32_t dg_xcp_rule_holds(const dg_xcp_t *x, const uint8_t *view, const dg_xcp_rule_t *r)
{
    uint8_t b[4U * DG_XCP_RULE_COUNT_MAX];
    const uint32_t n = 4U * (uint32_t)r->count;
    uint32_t ok = 1U;
    if (r->kind == DG_XCP_RULE_LESS) {
        if ((touched(x, view, r->a, 4U) != 0U) || (touched(x, view, r->b, 4U) != 0U)) {
            int64_t va;
            (void)staged_read(x, view, r->a, b, 4U);
            va = elem32(b);
            (void)staged_read(x, view, r->b, b, 4U);
            if (va >= elem32(b)) {
                ok = 0U;
            }
        }
    } else if (touched(x, view, r->a, n) != 0U) {
        int64_t sum = 0;
        uint32_t j;
        (void)staged_read(x, view, r->a, b, n);
        for (j = 0U; j < n; j += 4U) {
            sum += elem32(&b[j]);
        }
        if (sum < r->min) {
            ok = 0U;
        }
    } else {
        /* untouched */
    }
    return ok;
}

/* 1 when [addr, addr + len) lies inside a readable segment (at init: before cfg_ok is set). */
static uint32_t readable(const dg_xcp_t *x, uint32_t addr, uint32_t len)
{
    uint32_t i;
    for (i = 0U; i < x->cfg->n_segs; i++) {
        const dg_xcp_seg_t *s = &x->cfg->segs[i];
        if (((s->flags & DG_XCP_SEG_READ) != 0U) && (addr >= s->addr) && (len <= s->size) &&
            ((addr - s->addr) <= (s->size - len))) {
            return 1U;
        }
    }
    return 0U;
}

uint32_t dg_xcp_rules_ok(const dg_xcp_t *x)
{
    const dg_xcp_cfg_t *c = x->cfg;
    uint32_t i;
    if ((c->n_rules != 0U) && (c->rules == NULL)) {
        return 0U;
    }
    for (i = 0U; i < c->n_rules; i++) {
        const dg_xcp_rule_t *r = &c->rules[i];
        if ((r->kind == DG_XCP_RULE_LESS) && (r->count == 1U)) {
            if ((readable(x, r->a, 4U) == 0U) || (readable(x, r->b, 4U) == 0U)) {
                return 0U;
            }
        } else if ((r->kind == DG_XCP_RULE_SUM_MIN) && (r->count >= 1U) && (r->count <= DG_XCP_RULE_COUNT_MAX)) {
            if (readable(x, r->a, 4U * (uint32_t)r->count) == 0U) {
                return 0U;
            }
        } else {
            return 0U;
        }
    }
    return 1U;
}
