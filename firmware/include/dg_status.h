/* dieselgov firmware: the fault and status word. Every fault sets a bit; none is fatal (the
 * reactions are listed in firmware/README.md). Bits 0..7 and 9 are sticky: set by the first
 * occurrence, kept until the ECU is reset. Bit 8 is live: set while the condition lasts, cleared by
 * its recovery. The EcuMode frame carries the low 16 bits (FaultWord). */
#ifndef DG_STATUS_H
#define DG_STATUS_H

#include <stdint.h>

#define DG_FAULT_SYNC_LOSS      (1UL << 0)  /* crank: gap at the wrong tooth count, or missing */
#define DG_FAULT_TOOTH_TIME     (1UL << 1)  /* crank: implausible tooth period (noise, too fast/slow) */
#define DG_FAULT_CAM            (1UL << 2)  /* cam: edge missing or at the wrong crank angle, or none since sync */
#define DG_FAULT_OVERSPEED      (1UL << 3)  /* overspeed trip (a tooth, or the step's speed): fuel cut */
#define DG_FAULT_STALL          (1UL << 4)  /* governor: no tooth for the stall time */
#define DG_FAULT_STALE_INPUT    (1UL << 5)  /* an input used by the task is older than allowed */
#define DG_FAULT_ARITH          (1UL << 6)  /* a division by zero was avoided / a value saturated */
#define DG_FAULT_BAD_INPUT      (1UL << 7)  /* an input out of its plausible range was rejected */
#define DG_FAULT_REF_TIMEOUT    (1UL << 8)  /* live: no valid SpeedReference for dg_cal.ref_timeout_us */
#define DG_FAULT_UNDERSPEED     (1UL << 9)  /* closed loop: speed a quarter below the reference, falling */

/* Every bit defined above. */
#define DG_FAULT_ALL (DG_FAULT_SYNC_LOSS | DG_FAULT_TOOTH_TIME | DG_FAULT_CAM | DG_FAULT_OVERSPEED | \
                      DG_FAULT_STALL | DG_FAULT_STALE_INPUT | DG_FAULT_ARITH | DG_FAULT_BAD_INPUT | \
                      DG_FAULT_REF_TIMEOUT | DG_FAULT_UNDERSPEED)

#endif /* DG_STATUS_H */
