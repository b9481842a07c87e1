/* dieselgov port layer: the MPC5644A firmware from reset. What the core and the boot assist module
 * (BAM) leave, and what this code does before the first interrupt:
 *
 *  - the BAM finds the reset configuration half word (RCHW) at the start of a flash boot block
 *    (0x0001_0000 is one of the blocks it searches) and jumps to the address in the word after it,
 *    dg_reset, with MSR[EE] = 0; its MMU entries map the flash, the SRAM and both peripheral bridges
 *    (MPC5644A RM, chapter "Boot Assist Module": the default TLB entries), so the port sets none;
 *  - the SRAM's ECC is undefined after power-up: every word is written once with 32-register
 *    stores (stmw, 128 bytes a store) before anything reads it (MPC5644A RM, SRAM chapter: "the
 *    SRAM must be initialised ... 64-bit writes", the usual e200 start-up);
 *  - the stack pointer at the top of the SRAM (dg_ppc.ld: __dg_stack_top), a zero back chain;
 *  - dg_port_main (dg_port_start.c): .data from its flash image, .bss cleared, the core's
 *    interrupt vectors (IVPR, IVOR0-15: these helpers), the instruction cache on and the hot lines
 *    locked, the peripherals, the ECU, then MSR[EE] = 1 and the idle loop, dg_port_idle, where
 *    every interrupt returns.
 *
 * The helpers below are the core-register accesses C cannot write (mtspr, icbtls, wrteei), each a
 * leaf function under the EABI (r3 the argument). */
    .machine "e500"

    /* the RCHW: boot identifier 0x5A (bits 8-15 of the first half word), watchdog off; then the
     * reset vector */
    .section .rchw,"a",@progbits
    .globl dg_rchw
dg_rchw:
    .long 0x005A0000
    .long dg_reset

    .section .text.dg_reset,"ax",@progbits
    .align 4
    .globl dg_reset
    .type dg_reset,@function
dg_reset:
    /* the SRAM, 128 bytes a store, from __dg_sram_start to __dg_sram_end (both 128-byte aligned);
     * r0-r31 hold whatever the reset left: the ECC is computed on what is written */
    lis 3,__dg_sram_words128@ha
    addi 3,3,__dg_sram_words128@l
    mtctr 3
    lis 3,__dg_sram_start@ha
    addi 3,3,__dg_sram_start@l
1:  stmw 0,0(3)
    addi 3,3,128
    bdnz 1b
    lis 1,__dg_stack_top@ha
    addi 1,1,__dg_stack_top@l
    li 0,0
    stwu 0,-16(1)           /* the first frame's back chain: 0 */
    bl dg_port_main
2:  b 2b                    /* dg_port_main does not return */
    .size dg_reset, .-dg_reset

    .section .text.dg_core,"ax",@progbits
    .align 2

    /* IVPR <- r3 (the vector page: the upper 16 bits), IVORn <- the offsets of the handlers in
     * that page: external input (4) to dg_ivor4, every other exception to dg_ivor_trap */
    .globl dg_port_set_vectors
    .type dg_port_set_vectors,@function
dg_port_set_vectors:
    mtspr 63,3              /* IVPR */
    lis 4,dg_ivor_trap@ha
    addi 4,4,dg_ivor_trap@l
    sub 4,4,3
    lis 5,dg_ivor4@ha
    addi 5,5,dg_ivor4@l
    sub 5,5,3
    mtspr 400,4             /* IVOR0 critical input */
    mtspr 401,4             /* IVOR1 machine check */
    mtspr 402,4             /* IVOR2 data storage */
    mtspr 403,4             /* IVOR3 instruction storage */
    mtspr 404,5             /* IVOR4 external input: the INTC */
    mtspr 405,4             /* IVOR5 alignment */
    mtspr 406,4             /* IVOR6 program */
    mtspr 407,4             /* IVOR7 floating-point unavailable */
    mtspr 408,4             /* IVOR8 system call */
    mtspr 409,4             /* IVOR9 auxiliary processor unavailable */
    mtspr 410,4             /* IVOR10 decrementer */
    mtspr 411,4             /* IVOR11 fixed-interval timer */
    mtspr 412,4             /* IVOR12 watchdog */
    mtspr 413,4             /* IVOR13 data TLB error */
    mtspr 414,4             /* IVOR14 instruction TLB error */
    mtspr 415,4             /* IVOR15 debug */
    isync
    blr
    .size dg_port_set_vectors, .-dg_port_set_vectors

    /* The instruction cache: invalidate (L1CSR1[ICINV]), wait until the core clears it (at most
     * r3 reads; returns what is left of them, 0: it never cleared), then enable (L1CSR1[ICE]).
     * e200z4 RM, "L1 Cache Control and Status Register 1". */
    .globl dg_port_icache_on
    .type dg_port_icache_on,@function
dg_port_icache_on:
    li 4,2                  /* ICINV */
    msync
    isync
    mtspr 1011,4
    isync
    mtctr 3
1:  mfspr 4,1011
    andi. 4,4,2
    beq 2f
    bdnz 1b
    li 3,0
    blr
2:  mfctr 3
    li 4,1                  /* ICE */
    msync
    isync
    mtspr 1011,4
    isync
    blr
    .size dg_port_icache_on, .-dg_port_icache_on

    /* Lock the instruction cache line holding address r3 (icbtls, CT = 0: the L1 cache); e200z4 RM,
     * "Cache line locking". */
    .globl dg_port_lock_line
    .type dg_port_lock_line,@function
dg_port_lock_line:
    icbtls 0,0,3
    isync
    blr
    .size dg_port_lock_line, .-dg_port_lock_line

    /* MSR[EE] <- 1: external interrupts on, from here to the end (the handlers run with it 0) */
    .globl dg_port_irq_on
    .type dg_port_irq_on,@function
dg_port_irq_on:
    wrteei 1
    blr
    .size dg_port_irq_on, .-dg_port_irq_on

    /* The background: every interrupt returns here (its rfi to SRR0). A production build would
     * run the non-time-critical tasks here; this one has none. */
    .globl dg_port_idle
    .type dg_port_idle,@function
dg_port_idle:
    b dg_port_idle
    .size dg_port_idle, .-dg_port_idle

    /* Every exception but the external input: no handler can repair it. The core's SRR0 and ESR
     * are kept for the debugger (dg_port_trap_srr0, dg_port_trap_esr) and the core stops here with
     * interrupts masked; the software watchdog (not enabled in this build) would reset it. */
    .section .text.dg_isr,"ax",@progbits
    .align 4
    .globl dg_ivor_trap
    .type dg_ivor_trap,@function
dg_ivor_trap:
    mfsrr0 3
    lis 4,dg_port_trap_srr0@ha
    stw 3,dg_port_trap_srr0@l(4)
    mfspr 3,62              /* ESR */
    lis 4,dg_port_trap_esr@ha
    stw 3,dg_port_trap_esr@l(4)
    .globl dg_port_trapped
dg_port_trapped:
    b dg_port_trapped
    .size dg_ivor_trap, .-dg_ivor_trap

    /* The INTC's vector table in software vector mode (4-byte entries): IACKR holds its base
     * (VTBA, 2 KB aligned) plus 4 x the source. The sources (MPC5644A RM, INTC chapter, "Interrupt
     * request sources"; the MPC55xx/56xx family numbering): 70 eTPU A channel 2 (the control-point
     * output compare), 155 FlexCAN A buffer 0 (the receive buffer), 301 PIT channel 0 (the
     * background timer); every other one goes to dg_isr_spurious. */
    .section .rodata.dg_vectors,"a",@progbits
    .align 11
    .globl dg_port_vectors
    .type dg_port_vectors,@object
dg_port_vectors:
    .rept 70
    .long dg_isr_spurious
    .endr
    .long dg_isr_crank      /* 70 */
    .rept 155 - 71
    .long dg_isr_spurious
    .endr
    .long dg_isr_can        /* 155 */
    .rept 301 - 156
    .long dg_isr_spurious
    .endr
    .long dg_isr_pit        /* 301 */
    .rept 512 - 302
    .long dg_isr_spurious
    .endr
    .size dg_port_vectors, .-dg_port_vectors

    /* What the flashing tool writes beside the code (dg_port_start.c): the law the ECU starts
     * with, and the code lines to lock in the instruction cache (0 ends the list) */
    .section .rodata.dg_flash_config,"a",@progbits
    .align 2
    .globl dg_port_lock_table
    .type dg_port_lock_table,@object
dg_port_lock_table:
    .space 4 * 128
    .size dg_port_lock_table, 4 * 128
    .globl dg_port_boot_law
    .type dg_port_boot_law,@object
dg_port_boot_law:
    .byte 0
    .size dg_port_boot_law, 1

    /* The eDMA's capture rings: the destination wraps by DMOD (the TCD's destination modulo), so
     * each ring is aligned to its size (64 and 8 words) */
    .section .bss.dg_rings,"aw",@nobits
    .align 8
    .globl dg_port_tooth_ring
    .type dg_port_tooth_ring,@object
dg_port_tooth_ring:
    .space 256
    .size dg_port_tooth_ring, 256
    .align 5
    .globl dg_port_cam_ring
    .type dg_port_cam_ring,@object
dg_port_cam_ring:
    .space 32
    .size dg_port_cam_ring, 32
