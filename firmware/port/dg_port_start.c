/* dieselgov port layer: the start-up after dg_reset (dg_port_start.S) -- the C run-time, the core's
 * vectors and cache, the peripherals the handlers use, the application -- then interrupts on and
 * the idle loop. Everything the budget's emulator sees set up, this code set up: the emulator
 * acts as the hardware (the eTPU's captures, the eDMA's transfers, FlexCAN's frames, the timers),
 * never as the firmware.
 *
 * Register addresses and fields: MPC5644A Reference Manual (INTC, STM, PIT, eDMA, eTPU and FlexCAN
 * chapters). Values that depend on the board (the CAN bit timing's clock, the eTPU's time base)
 * assume the 150 MHz system clock of the budget and are marked so. */
#include <stdint.h>

#include "dg_comm.h"
#include "dg_ecu.h"
#include "dg_port_hw.h"

extern dg_ecu_t dg_b_ecu;   /* the application's state (dg_budget_main.c) */
extern dg_comm_t dg_b_comm;

/* the linker's symbols (dg_ppc.ld): the .data image in flash and its place in RAM, the .bss */
extern uint32_t __dg_data_load[];
extern uint32_t __dg_data_start[];
extern uint32_t __dg_data_end[];
extern uint32_t __dg_bss_start[];
extern uint32_t __dg_bss_end[];
extern uint32_t __dg_vector_page[];

/* dg_port_start.S */
void dg_port_set_vectors(uint32_t ivpr);
uint32_t dg_port_icache_on(uint32_t polls);
void dg_port_lock_line(uint32_t addr);
void dg_port_irq_on(void);
void dg_port_idle(void);
void dg_port_init(void);
void dg_port_main(void);
void dg_isr_spurious(void);

/* What the flash holds beside the code, written by the flashing tool with the calibration:
 * the law the ECU starts with (a DG_GOV_* selection; a SpeedReference frame's Governor signal
 * changes it at run time), and the code lines to lock in the instruction cache (addresses, 0 ends
 * the list; at most DG_PORT_LOCK_LINES, half the cache, all ways but one of a set -- the lines are
 * chosen from a profile of the shipped build, hil/budget/isr.py locked_lines). */
extern const uint8_t dg_port_boot_law; /* both in dg_port_start.S, in flash */
extern const uint32_t dg_port_lock_table[DG_PORT_LOCK_LINES];

/* the port's counters, for the debugger and the budget */
uint32_t dg_port_spurious;     /* interrupts from a source without a handler */
uint32_t dg_port_tx_dropped;   /* frames dropped: every transmit buffer still busy */
uint32_t dg_port_icache_left;  /* polls left when the cache invalidation ended (0: it never did) */
uint32_t dg_port_trap_srr0;    /* an unexpected exception's address and ESR (dg_ivor_trap) */
uint32_t dg_port_trap_esr;

/* An interrupt from a source the port never enabled (a hardware or set-up error): counted. */
void dg_isr_spurious(void)
{
    dg_port_spurious++;
}

/* The C run-time: .data from flash, .bss to zero, a word at a time (the linker script aligns both
 * to 4 bytes). */
static void crt_init(void)
{
    uint32_t *d = __dg_data_start;
    const uint32_t *s = __dg_data_load;
    while (d < __dg_data_end) {
        *d = *s;
        d++;
        s++;
    }
    d = __dg_bss_start;
    while (d < __dg_bss_end) {
        *d = 0U;
        d++;
    }
}

/* The instruction cache on, then the flash's lock list through icbtls. */
static void cache_init(void)
{
    uint32_t i;
    dg_port_icache_left = dg_port_icache_on(DG_PORT_ICACHE_POLLS);
    for (i = 0U; (i < DG_PORT_LOCK_LINES) && (dg_port_lock_table[i] != 0U); i++) {
        dg_port_lock_line(dg_port_lock_table[i]);
    }
}

/* INTC in software vector mode with 4-byte entries (MCR = 0), the table's base in IACKR (VTBA),
 * each used source's priority (PSRn; the control point above the CAN receive above the timer:
 * with no nesting the order in which pending requests are taken), the current priority 0. */
static void intc_init(void)
{
    DG_HW_REG(DG_INTC_MCR) = 0U;
    DG_HW_REG(DG_INTC_IACKR) = (uint32_t)(uintptr_t)&dg_port_vectors[0];
    DG_INTC_PSR(DG_VEC_CRANK) = 3U;
    DG_INTC_PSR(DG_VEC_CAN) = 2U;
    DG_INTC_PSR(DG_VEC_PIT) = 1U;
    DG_HW_REG(DG_INTC_CPR) = 0U;
}

/* STM: the 1 us free-running counter (CR: prescaler CPS = 149, 150 MHz / 150; TEN). PIT channel 0:
 * the background period (LDVAL = clocks - 1; TCTRL: TIE, TEN). */
static void timers_init(void)
{
    DG_HW_REG(DG_STM_CR) = (149UL << 8U) | 1UL;
    DG_HW_REG(DG_PIT_MCR) = 0U; /* the PIT's clock on */
    DG_HW_REG(DG_PIT_LDVAL0) = DG_PORT_PIT_CLOCKS - 1U;
    DG_HW_REG(DG_PIT_TCTRL0) = 3U;
}

/* One eDMA channel moving a 32-bit word per request from src into a ring at dst of 2^mod bytes
 * (DMOD wraps the destination; mod 0: the same word each time). TCD words: SADDR; SMOD SSIZE DMOD
 * DSIZE SOFF; NBYTES; SLAST; DADDR; CITER DOFF; DLAST_SGA; BITER and CSR (no interrupt). */
static void dma_channel(uint32_t ch, uint32_t src, uint32_t dst, uint32_t mod)
{
    uint32_t base = DG_EDMA_TCD(ch);
    uint32_t doff = (mod != 0U) ? 4U : 0U;
    DG_HW_REG(base + 0x00UL) = src;
    DG_HW_REG(base + 0x04UL) = (2UL << 24U) | (mod << 19U) | (2UL << 16U);
    DG_HW_REG(base + 0x08UL) = 4U;
    DG_HW_REG(base + 0x0CUL) = 0U;
    DG_HW_REG(base + 0x10UL) = dst;
    DG_HW_REG(base + 0x14UL) = (1UL << 16U) | doff;
    DG_HW_REG(base + 0x18UL) = 0U;
    DG_HW_REG(base + 0x1CUL) = 1UL << 16U;
}

/* The captures' and the boost result's channels, their requests enabled (ERQRL). */
static void dma_init(void)
{
    dma_channel(DG_DMA_CH_TOOTH, DG_ETPU_SDM + DG_ETPU_CAPTURE_PARAM(DG_ETPU_CH_TOOTH),
                (uint32_t)(uintptr_t)&dg_port_tooth_ring[0], 8U);
    dma_channel(DG_DMA_CH_CAM, DG_ETPU_SDM + DG_ETPU_CAPTURE_PARAM(DG_ETPU_CH_CAM),
                (uint32_t)(uintptr_t)&dg_port_cam_ring[0], 5U);
    dma_channel(DG_DMA_CH_BOOST, DG_EQADC_RFPR0, (uint32_t)(uintptr_t)&dg_port_adc_boost, 0U);
    DG_HW_REG(DG_EDMA_ERQRL) = (1UL << DG_DMA_CH_TOOTH) | (1UL << DG_DMA_CH_CAM) | (1UL << DG_DMA_CH_BOOST);
}

/* eTPU engine A: the time base (TBCR: TCR1 at 1 us, assumed from the 150 MHz clock), the channels'
 * functions and parameter bases (CxCR: the captures with their DMA request, the control point's
 * output compare with its interrupt, the injector), then the engines started (MCR: GTBE).
 * The eTPU's code (the input capture, output compare and fuel functions, NXP's set or a vendor's)
 * is loaded into its code memory by the production start-up before this; it is not part of this
 * image, and the emulator does not run it: it acts as the eTPU. */
static void etpu_init(void)
{
    DG_HW_REG(DG_ETPU_TBCR_A) = DG_ETPU_TBCR_1US;
    DG_ETPU_CR(DG_ETPU_CH_TOOTH) = DG_ETPU_CR_DTRE | DG_ETPU_CR_CFS(DG_ETPU_FN_CAPTURE) | DG_ETPU_CR_PBA(0U);
    DG_ETPU_CR(DG_ETPU_CH_CAM) = DG_ETPU_CR_DTRE | DG_ETPU_CR_CFS(DG_ETPU_FN_CAPTURE) | DG_ETPU_CR_PBA(1U);
    DG_ETPU_CR(DG_ETPU_CH_CTRL) = DG_ETPU_CR_CIE | DG_ETPU_CR_CFS(DG_ETPU_FN_COMPARE) | DG_ETPU_CR_PBA(0x40U);
    DG_ETPU_CR(DG_ETPU_CH_INJ) = DG_ETPU_CR_CFS(DG_ETPU_FN_FUEL) | DG_ETPU_CR_PBA(0x20U);
    DG_HW_REG(DG_ETPU_MCR) = DG_ETPU_MCR_GTBE;
}

/* FlexCAN A at 500 kbit/s (the DBC's Baudrate): soft reset, freeze, 16 buffers; the bit timing
 * (assumed: the 150 MHz bus clock, PRESDIV 14: 10 MHz quanta, 20 a bit: sync 1, PROPSEG 8, PSEG1 6,
 * PSEG2 5, RJW 4); buffer 0 receives every standard frame (RXGMASK 0) with its interrupt; the
 * transmit buffers inactive; then out of freeze. Each wait is bounded. */
static void can_init(void)
{
    uint32_t n;
    DG_HW_REG(DG_CAN_MCR) = DG_CAN_MCR_SOFTRST;
    for (n = DG_PORT_HW_POLLS; (n != 0U) && ((DG_HW_REG(DG_CAN_MCR) & DG_CAN_MCR_SOFTRST) != 0U); n--) {
    }
    DG_HW_REG(DG_CAN_MCR) = DG_CAN_MCR_FRZ | DG_CAN_MCR_HALT | (DG_CAN_MBS - 1U);
    DG_HW_REG(DG_CAN_CTRL) = (14UL << 24U) | (3UL << 22U) | (5UL << 19U) | (4UL << 16U) | (1UL << 13U) | 7UL;
    DG_HW_REG(DG_CAN_RXGMASK) = 0U;
    for (n = 0U; n < DG_CAN_MBS; n++) {
        DG_CAN_MB(n, 1U) = 0U;
        DG_CAN_MB(n, 0U) = (n == DG_CAN_MB_RX) ? DG_CAN_CODE_RX_EMPTY : DG_CAN_CODE_TX_INACTIVE;
    }
    DG_CAN_IMRL = 1UL << DG_CAN_MB_RX;
    DG_HW_REG(DG_CAN_MCR) = DG_CAN_MBS - 1U;
    for (n = DG_PORT_HW_POLLS; (n != 0U) && ((DG_HW_REG(DG_CAN_MCR) & DG_CAN_MCR_NOTRDY) != 0U); n--) {
    }
}

/* From dg_reset: the run-time, the core, the peripherals, the application (the law the flash
 * names), interrupts on; then the background for good. */
void dg_port_main(void)
{
    crt_init();
    dg_port_set_vectors((uint32_t)(uintptr_t)__dg_vector_page);
    cache_init();
    intc_init();
    timers_init();
    dma_init();
    etpu_init();
    can_init();
    dg_port_init();
    dg_ecu_init(&dg_b_ecu, dg_port_boot_law);
    dg_comm_init(&dg_b_comm);
    dg_b_comm.governor = dg_port_boot_law;
    dg_port_irq_on();
    dg_port_idle();
}
