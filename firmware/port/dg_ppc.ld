/* dieselgov MPC5644A link: 4 MB flash, 192 KB SRAM. The boot block at 0x0001_0000 starts with the
 * RCHW (dg_port_start.S); the exception handlers follow it within the 64 KB vector page that IVPR
 * names (__dg_vector_page); the stack is the top 8 KB of the SRAM. */
ENTRY(dg_reset)
MEMORY
{
    FLASH (rx)  : ORIGIN = 0x00010000, LENGTH = 4M - 64K
    RAM   (rwx) : ORIGIN = 0x40000000, LENGTH = 192K
}
__dg_stack_bytes = 8K;
SECTIONS
{
    .text : {
        __dg_vector_page = .;
        KEEP(*(.rchw))
        . = ALIGN(16);
        *(.text.dg_isr)
        *(.text .text.*)
    } > FLASH
    .rodata : { *(.rodata .rodata.* .sdata2 .sdata2.*) } > FLASH
    .data : ALIGN(4) {
        __dg_data_start = .;
        *(.data .data.* .sdata .sdata.*)
        . = ALIGN(4);
        __dg_data_end = .;
    } > RAM AT > FLASH
    __dg_data_load = LOADADDR(.data);
    .bss (NOLOAD) : ALIGN(4) {
        __dg_bss_start = .;
        *(.bss .bss.* .sbss .sbss.* COMMON)
        . = ALIGN(4);
        __dg_bss_end = .;
    } > RAM
    __dg_sram_start = ORIGIN(RAM);
    __dg_sram_end = ORIGIN(RAM) + LENGTH(RAM);
    __dg_sram_words128 = LENGTH(RAM) / 128;
    __dg_stack_top = __dg_sram_end;
    __dg_stack_base = __dg_stack_top - __dg_stack_bytes;
    ASSERT(__dg_bss_end <= __dg_stack_base, "RAM: .data and .bss run into the 8 KB stack")
    ASSERT(dg_ivor4 - __dg_vector_page < 0x10000, "the interrupt entry lies outside IVPR's 64 KB page")
    /DISCARD/ : { *(.comment) *(.note*) *(.eh_frame*) *(.gnu.attributes) }
}
