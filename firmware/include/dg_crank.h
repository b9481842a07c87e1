/* dieselgov firmware: crank and cam decoder for a 60-2 crank wheel and a one-edge cam.
 *
 * Angles are tenths of a degree of the 720 deg cycle, 0 = firing TDC of cylinder 1. Tooth k
 * (0 = first tooth after the gap) sits at first_tooth_deg10 + k * pitch in each revolution;
 * the cam edge tells the revolution. Times are a free-running 32-bit microsecond timer that
 * wraps at 2^32 (differences are taken modulo 2^32).
 */
#ifndef DG_CRANK_H
#define DG_CRANK_H

#include <stdint.h>

typedef struct {
    uint32_t teeth;              /* teeth of the full wheel (60) */
    uint32_t missing;            /* missing teeth at the gap (2) */
    uint32_t first_tooth_deg10;  /* angle of tooth 0 in revolution 0 (780 = 78.0 deg) */
    uint32_t cam_tooth;          /* the last tooth before the cam edge, in revolution 1 */
    uint32_t ctrl_phase_deg10;   /* control points at ctrl_phase + k * ctrl_interval (600) */
    uint32_t ctrl_interval_deg10;/* 1200: one firing of six cylinders */
    uint32_t min_period_us;      /* shortest plausible tooth period (overspeed sensor limit) */
    uint32_t max_period_us;      /* longest plausible tooth period (below cranking speed) */
} dg_crank_cal_t;

/* Events returned by dg_crank_tooth (bit set). */
#define DG_CRANK_EV_TOOTH    (1UL << 0)  /* a tooth was accepted */
#define DG_CRANK_EV_SYNC     (1UL << 1)  /* crank synchronised on this tooth (gap seen) */
#define DG_CRANK_EV_CONTROL  (1UL << 2)  /* this tooth is a control point; h_us and angle are fresh */
#define DG_CRANK_EV_REJECTED (1UL << 3)  /* the edge was rejected as noise */

typedef struct {
    dg_crank_cal_t cal;
    uint32_t last_t_us;       /* time of the last accepted edge */
    uint32_t last_period_us;  /* period of the last normal tooth */
    uint32_t tooth;           /* index of the last accepted tooth, 0..teeth-missing-1 (while not synced:
                                 0 = period reference provisional, 1 = confirmed) */
    uint32_t edges;           /* accepted edges since init */
    uint8_t have_edge;        /* at least one edge seen */
    uint8_t synced;           /* tooth index known (a gap has been seen) */
    uint8_t phase_known;      /* revolution known (cam seen at the right tooth) */
    uint8_t rev;              /* 0 or 1: revolution of the 720 deg cycle */
    uint32_t last_ctrl_t_us;  /* time of the last control point */
    uint8_t have_ctrl;        /* at least one control point seen since sync */
    uint8_t pending_ctrl;     /* a skipped control point is reported on the next edge */
    uint32_t lost_edges;      /* edges known to be lost before the next one (dg_crank_lost) */
    uint32_t h_us;            /* time between the last two control points (the paper's h(k)) */
    uint32_t angle_deg10;     /* cycle angle of the last accepted tooth (valid if phase_known) */
    uint32_t teeth_since_cam; /* accepted teeth since the last cam edge */
    uint32_t status;          /* DG_FAULT_* bits (dg_status.h), sticky until cleared */
    uint32_t rejected;        /* edges rejected as noise */
    uint32_t sync_losses;     /* times the sync was lost */
} dg_crank_t;

void dg_crank_init(dg_crank_t *c, const dg_crank_cal_t *cal);
/* A crank tooth edge at t_us. Returns DG_CRANK_EV_* bits. */
uint32_t dg_crank_tooth(dg_crank_t *c, uint32_t t_us);
/* The next edge comes after n lost edges (e.g. frames lost, told by the frames' tooth count). */
void dg_crank_lost(dg_crank_t *c, uint32_t n);
/* A cam edge at t_us. */
void dg_crank_cam(dg_crank_t *c, uint32_t t_us);
/* Microseconds since the last accepted edge at time now_us (modulo 2^32). */
uint32_t dg_crank_age_us(const dg_crank_t *c, uint32_t now_us);

#endif /* DG_CRANK_H */
