/* dieselgov budget build: fixed addresses for the emulator (an MPC5644A has 4 MB flash, 192 KB RAM). */
MEMORY
{
    FLASH (rx)  : ORIGIN = 0x00010000, LENGTH = 4M
    RAM   (rwx) : ORIGIN = 0x40000000, LENGTH = 192K
}
SECTIONS
{
    .text   : { *(.text .text.*) } > FLASH
    .rodata : { *(.rodata .rodata.* .sdata2 .sdata2.*) } > FLASH
    .data   : { *(.data .data.* .sdata .sdata.*) } > RAM AT > FLASH
    .bss    : { *(.bss .bss.* .sbss .sbss.* COMMON) } > RAM
    /DISCARD/ : { *(.comment) *(.note*) *(.eh_frame*) *(.gnu.attributes) }
}
