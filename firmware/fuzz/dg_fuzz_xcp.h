/* dieselgov fuzz target: what the XCP parts of the harness share (dg_fuzz_xcp.c: the operations and
 * the harness's own slave; dg_fuzz_xcp_ecu.c: the ECU's slave through dg_comm_rx; dg_fuzz_xcp_check.c:
 * the invariants both are held to). */
#ifndef DG_FUZZ_XCP_H
#define DG_FUZZ_XCP_H

#include <stdint.h>

#include "dg_xcp.h"

/* a slave the operations drive: rx sends one packet and returns the response's length (in fx_resp) */
typedef struct {
    uint32_t (*rx)(const uint8_t *data, uint32_t len);
    dg_xcp_t *x;
    const uint32_t *addrs;  /* interesting addresses for SET_MTA and WRITE_DAQ */
    uint32_t n_addrs;
} fx_target_t;

/* the responses the harness saw from one slave: positive, and by error code */
typedef struct {
    unsigned long long ok;
    unsigned long long err[256];
} fx_tally_t;

extern uint8_t fx_resp[DG_XCP_MAX_CTO];
extern fx_target_t fx_ecu;
extern unsigned long long st_xcp_ecu_frames;

/* dg_fuzz_xcp_check.c */
void fx_fail(const char *who, const char *what, unsigned long a, unsigned long b);
void fx_tally_response(fx_tally_t *t, uint8_t was_connected, const uint8_t *data, uint32_t len, const uint8_t *resp,
                       uint32_t n, const char *who);
void fx_check_counts(const dg_xcp_t *x, const fx_tally_t *t, const char *who);
void fx_check_stage(const dg_xcp_t *x, const char *who);
void fx_check_ranges(const dg_xcp_t *x, const char *who);
/* the model of the commit's rule: 1 when object k may commit now */
uint32_t fx_committable(const dg_xcp_t *x, uint32_t k);

/* dg_fuzz_xcp_ecu.c */
void fz_xcp_ecu_reset(void);
void fz_xcp_ecu_finish(void);
void fz_xcp_ecu_after_frame(void);

#endif /* DG_FUZZ_XCP_H */
