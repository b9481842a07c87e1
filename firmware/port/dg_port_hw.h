/* dieselgov port layer: the MPC5644A peripherals the interrupt handlers touch, by address (the
 * device's memory map), and how the work is split between them and the CPU.
 *
 * The split (the budget prices everything left to the CPU, hil/budget/):
 *  - crank teeth and cam edges: an eTPU channel in input-capture mode timestamps each edge with
 *    TCR1 (24 bits, prescaled to 1 us) and an eDMA channel copies each capture into a RAM ring
 *    (dg_port_tooth_ring, dg_port_cam_ring); no CPU work per edge. The CPU reads how far each ring
 *    is filled from its eDMA channel's destination address (TCD DADDR).
 *  - the control point: an eTPU output-compare channel, armed by the CPU at each step for the time
 *    of the next control tooth, raises one interrupt per 120 deg; its handler drains both rings in
 *    time order through the firmware's decoder (dg_ecu_tooth, dg_ecu_cam), which runs the governor
 *    task at the control tooth, and programs the injector's eTPU channel with the result.
 *  - boost: eQADC converts the boost sensor and an eDMA channel leaves the latest result word in
 *    RAM (dg_port_adc_boost); the control handler reads it once.
 *  - the telegraph: FlexCAN A interrupts on each received SpeedReference frame; its handler reads
 *    the message buffer and hands the frame to the CAN layer (dg_comm_rx).
 *  - the background: a PIT interrupt every 10 ms runs dg_comm_background and writes the frames it
 *    sends into FlexCAN transmit buffers; a governor step's status frames go out from the control
 *    handler.
 *  - the instruction cache: the port locks the governor's hottest code lines in it at init (cache
 *    line locking, icbtls), at most 4 KB, half the cache; the other software keeps the rest.
 *  - the INTC in software vector mode: every interrupt enters at IVOR4 (dg_port_isr.S), which
 *    saves the volatile context, reads IACKR for the vector table entry, calls the handler, writes
 *    EOIR and restores.
 */
#ifndef DG_PORT_HW_H
#define DG_PORT_HW_H

#include <stdint.h>

#define DG_HW_REG(a) (*(volatile uint32_t *)(a))

/* INTC (MPC5644A: 0xFFF4_8000): module configuration, current priority, interrupt acknowledge
 * (in software vector mode the vector table's base, VTBA, plus 4 x the source), end of interrupt,
 * and the 8-bit priority select registers PSRn at +0x40 + n */
#define DG_INTC_BASE 0xFFF48000UL
#define DG_INTC_MCR (DG_INTC_BASE + 0x00UL)
#define DG_INTC_CPR (DG_INTC_BASE + 0x08UL)
#define DG_INTC_IACKR (DG_INTC_BASE + 0x10UL)
#define DG_INTC_EOIR (DG_INTC_BASE + 0x18UL)
#define DG_INTC_PSR(n) (*(volatile uint8_t *)(DG_INTC_BASE + 0x40UL + (uint32_t)(n)))

/* STM (0xFFF3_C000): control (CPS prescaler in bits 8-15, TEN bit 0), the count at +0x04 */
#define DG_STM_CR 0xFFF3C000UL

/* eDMA (0xFFF4_4000): transfer control descriptors at +0x1000, 32 bytes each; DADDR at +0x10 */
#define DG_EDMA_TCD(n) (0xFFF45000UL + (32UL * (uint32_t)(n)))
#define DG_EDMA_DADDR(n) DG_HW_REG(DG_EDMA_TCD(n) + 0x10UL)
#define DG_DMA_CH_TOOTH 0U /* eTPU channel 0 capture -> dg_port_tooth_ring */
#define DG_DMA_CH_CAM 1U   /* eTPU channel 1 capture -> dg_port_cam_ring */
#define DG_DMA_CH_BOOST 2U /* eQADC result FIFO 0 -> dg_port_adc_boost */
#define DG_EDMA_ERQRL 0xFFF4400CUL /* enable request register, channels 0-31 */
/* eQADC (0xFFF8_0000): result FIFO pop register 0 at +0x30 (the MPC5554/MPC5644A eQADC map) */
#define DG_EQADC_RFPR0 0xFFF80030UL

/* eTPU (0xC3FC_0000): module configuration (GTBE, bit 0: the time bases start), engine A's time
 * base configuration TBCR_A at +0x20, the channel registers of channel n at +0x400 + 16 n (CxCR,
 * CxSCR, CxHSRR at +8); the shared data memory at 0xC3FC_8000 holds the channels' parameters
 * (CxCR's CPBA in 8-byte units). The function numbers are the loaded eTPU image's (assumed). */
#define DG_ETPU_MCR 0xC3FC0000UL
#define DG_ETPU_MCR_GTBE 1UL
#define DG_ETPU_TBCR_A 0xC3FC0020UL
#define DG_ETPU_TBCR_1US ((2UL << 14U) | 74UL) /* TCR1 from the 150 MHz clock / 2 / 75 (assumed clock) */
#define DG_ETPU_CR(n) DG_HW_REG(0xC3FC0400UL + (16UL * (uint32_t)(n)))
#define DG_ETPU_HSRR(n) DG_HW_REG(0xC3FC0408UL + (16UL * (uint32_t)(n)))
#define DG_ETPU_CR_CIE (1UL << 31U)
#define DG_ETPU_CR_DTRE (1UL << 30U)
#define DG_ETPU_CR_CFS(f) ((uint32_t)(f) << 16U)
#define DG_ETPU_CR_PBA(a) ((uint32_t)(a) & 0x7FFUL)
#define DG_ETPU_FN_CAPTURE 1U
#define DG_ETPU_FN_COMPARE 2U
#define DG_ETPU_FN_FUEL 3U
#define DG_ETPU_SDM 0xC3FC8000UL
#define DG_ETPU_CAPTURE_PARAM(ch) (8UL * (uint32_t)(ch)) /* the capture's parameter (SDM offset) */
#define DG_ETPU_INJ_PARAM(i) DG_HW_REG(DG_ETPU_SDM + 0x100UL + (4UL * (uint32_t)(i)))
#define DG_ETPU_CTRL_PARAM(i) DG_HW_REG(DG_ETPU_SDM + 0x200UL + (4UL * (uint32_t)(i)))
#define DG_ETPU_CH_TOOTH 0U
#define DG_ETPU_CH_CAM 1U
#define DG_ETPU_CH_INJ 4U
#define DG_ETPU_CH_CTRL 2U /* the control-point output compare */

/* FlexCAN A (0xFFFC_0000): MCR (MDIS 31, FRZ 30, HALT 28, NOTRDY 27, SOFTRST 25, MAXMB 5-0), CTRL
 * (bit timing) at +0x04, RXGMASK at +0x10, IMRL (buffer interrupt masks) at +0x28, IFRL (flags,
 * write 1 to clear) at +0x30; message buffers at +0x80, 16 bytes each (CS, ID, data 0-3, data 4-7);
 * CS's CODE in bits 27-24 */
#define DG_CAN_MCR 0xFFFC0000UL
#define DG_CAN_MCR_FRZ (1UL << 30U)
#define DG_CAN_MCR_HALT (1UL << 28U)
#define DG_CAN_MCR_NOTRDY (1UL << 27U)
#define DG_CAN_MCR_SOFTRST (1UL << 25U)
#define DG_CAN_CTRL 0xFFFC0004UL
#define DG_CAN_RXGMASK 0xFFFC0010UL
#define DG_CAN_IMRL DG_HW_REG(0xFFFC0028UL)
#define DG_CAN_MB(n, w) DG_HW_REG(0xFFFC0080UL + (16UL * (uint32_t)(n)) + (4UL * (uint32_t)(w)))
#define DG_CAN_IFRL DG_HW_REG(0xFFFC0030UL)
#define DG_CAN_MB_RX 0U
#define DG_CAN_MB_TX 8U  /* the first transmit buffer */
#define DG_CAN_MBS 32U   /* buffers in use: 0 receive, 8-31 transmit */
#define DG_CAN_CODE(cs) (((cs) >> 24U) & 0xFUL)
#define DG_CAN_CODE_RX_EMPTY (0x4UL << 24U)
#define DG_CAN_CODE_TX_INACTIVE (0x8UL << 24U)
#define DG_CAN_CODE_TX_DATA 0xCUL /* CODE of a buffer waiting to send or sending */

/* PIT (0xC3FF_0000): MCR (MDIS bit 1: the clock off), timer 0's load value LDVAL0 at +0x100,
 * control TCTRL0 at +0x108 (TIE bit 1, TEN bit 0), flag TFLG0 at +0x10C (write 1 to clear); clocked
 * by the 150 MHz system clock (assumed) */
#define DG_PIT_MCR 0xC3FF0000UL
#define DG_PIT_LDVAL0 0xC3FF0100UL
#define DG_PIT_TCTRL0 0xC3FF0108UL
#define DG_PIT_TFLG0 DG_HW_REG(0xC3FF010CUL)
#define DG_PORT_PIT_CLOCKS 1500000UL /* 10 ms */

/* the rings the eDMA fills (power-of-two sizes: the read index wraps by a mask) */
#define DG_PORT_TOOTH_RING 64U
#define DG_PORT_CAM_RING 8U

/* eQADC: 12-bit result, 0..4095 over the sensor's 0..1024 kPa absolute (250 Pa per count) */
#define DG_PORT_BOOST_PA_PER_COUNT 250U

/* the INTC sources the port uses (MPC5644A RM, INTC "Interrupt request sources"): eTPU A channel 2,
 * FlexCAN A buffer 0, PIT channel 0; the table (dg_port_start.S) has 512 entries */
#define DG_VEC_CRANK 70U
#define DG_VEC_CAN 155U
#define DG_VEC_PIT 301U
#define DG_VECTORS 512U

/* the start-up (dg_port_start.c): the flash's lock list, the bounded waits */
#define DG_PORT_LOCK_LINES 128U   /* 4 KB of 32-byte lines */
#define DG_PORT_ICACHE_POLLS 1024U
#define DG_PORT_HW_POLLS 1000U

/* the port's objects defined in dg_port_start.S (their alignment) and dg_port_isr.c */
extern const uint32_t dg_port_vectors[DG_VECTORS];
extern volatile uint32_t dg_port_tooth_ring[DG_PORT_TOOTH_RING];
extern volatile uint32_t dg_port_cam_ring[DG_PORT_CAM_RING];
extern volatile uint32_t dg_port_adc_boost;
extern uint32_t dg_port_tx_dropped;

#endif /* DG_PORT_HW_H */
