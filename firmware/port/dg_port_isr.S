/* dieselgov port layer: the e200z4's external-input interrupt (IVOR4) with the INTC in software
 * vector mode. Saves what the EABI leaves volatile (r0, r3-r12, CR, LR, CTR, XER) and the
 * interrupt's SRR0/SRR1, reads INTC IACKR (the address of the vector table entry; the read also
 * acknowledges the request), calls the handler, writes EOIR, restores and returns with rfi.
 * No nesting: the handlers are short and run with external interrupts masked (MSR[EE] = 0).
 * The start-up (dg_port_start.S) points IVOR4 here and this entry lies in IVPR's page (dg_ppc.ld);
 * the core's own entry (SRR0, SRR1, MSR[EE] cleared, the fetch here) is the emulator's to take
 * (hil/budget/emulator.py Emulator.interrupt). */
    .machine "e500"
    .section .text.dg_isr,"ax",@progbits
    .align 4
    .globl dg_ivor4
    .type dg_ivor4,@function
dg_ivor4:
    stwu 1,-80(1)
    stw 0,8(1)
    stw 3,12(1)
    stw 4,16(1)
    stw 5,20(1)
    stw 6,24(1)
    stw 7,28(1)
    stw 8,32(1)
    stw 9,36(1)
    stw 10,40(1)
    stw 11,44(1)
    stw 12,48(1)
    mfsrr0 0
    stw 0,52(1)
    mfsrr1 0
    stw 0,56(1)
    mflr 0
    stw 0,60(1)
    mfctr 0
    stw 0,64(1)
    mfxer 0
    stw 0,68(1)
    mfcr 0
    stw 0,72(1)
    lis 3,0xFFF4
    ori 3,3,0x8010          /* INTC_IACKR */
    lwz 3,0(3)              /* -> the vector table entry */
    lwz 3,0(3)              /* -> the handler */
    mtctr 3
    bctrl
    mbar 0                  /* the handler's peripheral writes done before the end of interrupt */
    lis 3,0xFFF4
    ori 3,3,0x8018          /* INTC_EOIR */
    li 0,0
    stw 0,0(3)
    lwz 0,72(1)
    mtcr 0
    lwz 0,68(1)
    mtxer 0
    lwz 0,64(1)
    mtctr 0
    lwz 0,60(1)
    mtlr 0
    lwz 0,56(1)
    mtsrr1 0
    lwz 0,52(1)
    mtsrr0 0
    lwz 0,8(1)
    lwz 3,12(1)
    lwz 4,16(1)
    lwz 5,20(1)
    lwz 6,24(1)
    lwz 7,28(1)
    lwz 8,32(1)
    lwz 9,36(1)
    lwz 10,40(1)
    lwz 11,44(1)
    lwz 12,48(1)
    addi 1,1,80
    rfi
    .size dg_ivor4, .-dg_ivor4
