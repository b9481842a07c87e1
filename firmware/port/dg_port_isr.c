/* dieselgov port layer: the interrupt handlers of the MPC5644A build and the vector table they are
 * entered through (dg_port_isr.S). The work split is dg_port_hw.h's: the eTPU and eDMA capture the
 * crank and cam edges into RAM rings, and the CPU is interrupted once per 120 deg (the control
 * point), per received telegraph frame, and by the background timer. */
#include <stdint.h>

#include "dg_comm.h"
#include "dg_ecu.h"
#include "dg_port_hw.h"

extern dg_ecu_t dg_b_ecu;   /* the application's state (dg_budget_main.c) */
extern dg_comm_t dg_b_comm;

void dg_isr_crank(void);
void dg_isr_can(void);
void dg_isr_pit(void);

/* the INTC's vector table and the eDMA's rings (24-bit TCR1 captures, written by the eDMA alone)
 * are in dg_port_start.S, aligned as the hardware needs */
volatile uint32_t dg_port_adc_boost; /* the latest eQADC boost result, written by the eDMA */
uint32_t dg_port_steps;              /* governor steps the control handler ran */

static uint32_t tooth_rd;
static uint32_t cam_rd;
static uint32_t tx_next; /* the transmit buffer to try first (round robin over DG_CAN_MB_TX..) */
static dg_frame_t tx[DG_COMM_TX_FRAMES];

/* the STM's 32-bit free-running counter at 1 us (0xFFF3_C004): the firmware's timer */
#define DG_STM_CNT DG_HW_REG(0xFFF3C004UL)

/* A 24-bit capture as the firmware's 32-bit us time: TCR1 and the STM count the same 1 us clock, so
 * the capture lies (now - capture) mod 2^24 before now (edges are drained within 16.7 s). */
static uint32_t extend(uint32_t now, uint32_t raw)
{
    return now - ((now - raw) & 0x00FFFFFFUL);
}

/* How far the eDMA has filled a ring of n words at base: its destination address. */
static uint32_t ring_fill(uint32_t ch, const volatile uint32_t *base, uint32_t n)
{
    return ((DG_EDMA_DADDR(ch) - (uint32_t)(uintptr_t)base) >> 2U) & (n - 1U);
}

/* Frames into FlexCAN A's free transmit buffers: ID, the data as two big-endian words, then the
 * code (CS: TX data, length 8) that starts the transmission. A buffer whose CODE is still TX data
 * (waiting or on the bus) is never overwritten; a frame that finds none free is dropped and
 * counted (dg_port_tx_dropped). */
static void can_tx(const dg_frame_t *f, uint32_t n)
{
    uint32_t i;
    for (i = 0U; i < n; i++) {
        const uint8_t *d = f[i].data;
        uint32_t tries;
        uint32_t mb = DG_CAN_MBS;
        for (tries = 0U; (tries < (DG_CAN_MBS - DG_CAN_MB_TX)) && (mb == DG_CAN_MBS); tries++) {
            uint32_t k = DG_CAN_MB_TX + tx_next;
            tx_next = (tx_next + 1U) % (DG_CAN_MBS - DG_CAN_MB_TX);
            if (DG_CAN_CODE(DG_CAN_MB(k, 0U)) != DG_CAN_CODE_TX_DATA) {
                mb = k;
            }
        }
        if (mb == DG_CAN_MBS) {
            dg_port_tx_dropped++;
        } else {
            DG_CAN_MB(mb, 1U) = f[i].id << 18U; /* standard ID in bits 28-18 */
            DG_CAN_MB(mb, 2U) = ((uint32_t)d[0] << 24U) | ((uint32_t)d[1] << 16U) | ((uint32_t)d[2] << 8U) | d[3];
            DG_CAN_MB(mb, 3U) = ((uint32_t)d[4] << 24U) | ((uint32_t)d[5] << 16U) | ((uint32_t)d[6] << 8U) | d[7];
            DG_CAN_MB(mb, 0U) = (DG_CAN_CODE_TX_DATA << 24U) | (((uint32_t)f[i].len & 0xFUL) << 16U);
        }
    }
}

/* A governor step's outputs: the injector's eTPU channel (cylinder, SOI angle, pulse), the next
 * control point's output compare (one step time ahead), and the status frames. */
static void output(const dg_injection_t *inj)
{
    dg_injection_t none = *inj;
    uint32_t n;
    if (inj->cylinder != 0U) {
        DG_ETPU_INJ_PARAM(0U) = inj->cylinder;
        DG_ETPU_INJ_PARAM(1U) = inj->tdc_deg10 + (uint32_t)inj->soi_deg10;
        DG_ETPU_INJ_PARAM(2U) = inj->pulse_us;
        DG_ETPU_HSRR(DG_ETPU_CH_INJ) = 1U;
    }
    DG_ETPU_CTRL_PARAM(0U) = dg_b_ecu.crank.last_ctrl_t_us + dg_b_ecu.crank.h_us;
    DG_ETPU_HSRR(DG_ETPU_CH_CTRL) = 1U;
    none.cylinder = 0U; /* the injection went to the eTPU, not onto the bus */
    n = dg_comm_step(&dg_b_comm, &dg_b_ecu, &none, tx);
    can_tx(tx, n);
}

/* The control point (once per 120 deg): the latest boost, then every captured edge in time order
 * through the decoder; the tooth that makes a control point runs the governor task. The common
 * path -- no cam edge waiting (one per 720 deg), a run of teeth -- drains the teeth in a loop of
 * their own, the ring positions in registers (written back once, at the end: only this handler
 * and dg_port_init use them); a waiting cam edge goes in its time order among the teeth. */
void dg_isr_crank(void)
{
    const uint32_t now = DG_STM_CNT;
    const uint32_t tw = ring_fill(DG_DMA_CH_TOOTH, dg_port_tooth_ring, DG_PORT_TOOTH_RING);
    const uint32_t cw = ring_fill(DG_DMA_CH_CAM, dg_port_cam_ring, DG_PORT_CAM_RING);
    uint32_t tr = tooth_rd;
    uint32_t cr = cam_rd;
    dg_injection_t inj;
    dg_ecu_set_boost(&dg_b_ecu, (dg_port_adc_boost & 0x0FFFUL) * DG_PORT_BOOST_PA_PER_COUNT);
    while ((tr != tw) || (cr != cw)) {
        if (cr == cw) {
            /* no cam edge waiting: the teeth in their order, each as dg_ecu_tooth; the plain ones
             * (the decoder's short path, no trip) in an inner loop without a call */
            while (tr != tw) {
                uint32_t tt;
                uint32_t r;
                do {
                    tt = extend(now, dg_port_tooth_ring[tr]);
                    r = dg_ecu_tooth_short(&dg_b_ecu, tt);
                    tr = (tr + 1U) & (DG_PORT_TOOTH_RING - 1U);
                } while ((r == DG_ECU_SHORT_DONE) && (tr != tw));
                if (r == DG_ECU_SHORT_TRIP) {
                    dg_ecu_trip(&dg_b_ecu);
                } else if ((r == DG_ECU_SHORT_FULL) && (dg_ecu_tooth_full(&dg_b_ecu, tt, &inj) != 0U)) {
                    dg_port_steps++;
                    output(&inj);
                } else {
                    /* a plain tooth, the run's last */
                }
            }
        } else {
            const uint32_t tc = extend(now, dg_port_cam_ring[cr]);
            uint32_t take_cam = 1U;
            uint32_t tt = 0U;
            if (tr != tw) {
                tt = extend(now, dg_port_tooth_ring[tr]);
                if ((int32_t)(tt - tc) < 0) {
                    take_cam = 0U; /* the tooth came first (else the cam edge, or both at once) */
                }
            }
            if (take_cam != 0U) {
                dg_ecu_cam(&dg_b_ecu, tc);
                cr = (cr + 1U) & (DG_PORT_CAM_RING - 1U);
            } else {
                tr = (tr + 1U) & (DG_PORT_TOOTH_RING - 1U);
                if (dg_ecu_tooth(&dg_b_ecu, tt, &inj) != 0U) {
                    dg_port_steps++;
                    output(&inj);
                }
            }
        }
    }
    tooth_rd = tr;
    cam_rd = cr;
}

/* A received telegraph frame (FlexCAN A, receive buffer): to the CAN layer; what it answers goes out. */
void dg_isr_can(void)
{
    uint8_t d[8];
    uint32_t id = (DG_CAN_MB(DG_CAN_MB_RX, 1U) >> 18U) & 0x7FFUL;
    uint32_t w0 = DG_CAN_MB(DG_CAN_MB_RX, 2U);
    uint32_t w1 = DG_CAN_MB(DG_CAN_MB_RX, 3U);
    uint32_t n;
    uint32_t i;
    for (i = 0U; i < 4U; i++) {
        d[i] = (uint8_t)(w0 >> (24U - (8U * i)));
        d[i + 4U] = (uint8_t)(w1 >> (24U - (8U * i)));
    }
    (void)DG_CAN_MB(DG_CAN_MB_RX, 0U); /* reading CS then the timer unlocks the buffer */
    DG_CAN_IFRL = 1UL << DG_CAN_MB_RX;
    dg_xcp_stir(&dg_b_comm.xcp, DG_STM_CNT); /* the free-running timer at the frame: the XCP seeds' pool */
    n = dg_comm_rx(&dg_b_comm, &dg_b_ecu, id, d, 8U, tx);
    can_tx(tx, n);
}

/* The background timer: the ECU's checks and the frames it sends without a step. */
void dg_isr_pit(void)
{
    uint32_t n;
    DG_PIT_TFLG0 = 1U;
    n = dg_comm_background(&dg_b_comm, &dg_b_ecu, DG_STM_CNT, tx);
    can_tx(tx, n);
}

/* Reset the port's ring read positions (with dg_b_init). */
void dg_port_init(void);
void dg_port_init(void)
{
    tooth_rd = 0U;
    cam_rd = 0U;
    tx_next = 0U;
    dg_port_steps = 0U;
}
