/*
 * mps2.ld: the memory map of QEMU's mps2-an500 (Cortex-M7) and mps2-an386
 * (Cortex-M4F) boards (ARM's MPS2 FPGA images; `info mtree` of qemu-system-arm 7.2):
 * ZBT SSRAM1 at 0x00000000 (4 MiB) holds the vector table and the code as a board's
 * flash would (QEMU loads the ELF's sections there and boots from the table at 0),
 * ZBT SSRAM2/3 at 0x20000000 (4 MiB) is the RAM: .data (copied from its load address
 * by the startup code), .bss, the heap (newlib's printf of a double takes from it)
 * and, at the top, the main stack.
 */
ENTRY(reset_handler)

MEMORY
{
    FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}

STACK_SIZE = 0x100000;    /* 1 MiB, the lowest 128 KiB of it the MPU's no-access guard
                             (startup.c): the design at initialization takes 125 KiB
                             (docs/embedded.md), a decision 3 */

SECTIONS
{
    .text :
    {
        KEEP(*(.vectors))
        *(.text .text.*)
        *(.rodata .rodata.*)
        . = ALIGN(4);
        KEEP(*(.init))
        KEEP(*(.fini))
        . = ALIGN(8);
    } > FLASH

    .ARM.exidx : { *(.ARM.exidx* .gnu.linkonce.armexidx.*) } > FLASH

    .init_array :
    {
        __init_array_start = .;
        KEEP(*(SORT(.init_array.*)))
        KEEP(*(.init_array))
        __init_array_end = .;
    } > FLASH

    .data : ALIGN(8)
    {
        __data_start = .;
        *(.data .data.*)
        . = ALIGN(8);
        __data_end = .;
    } > RAM AT > FLASH
    __data_load = LOADADDR(.data);

    .bss (NOLOAD) : ALIGN(8)
    {
        __bss_start = .;
        *(.bss .bss.*)
        *(COMMON)
        . = ALIGN(8);
        __bss_end = .;
    } > RAM

    .heap (NOLOAD) : ALIGN(8)
    {
        __heap_start = .;
        . = ORIGIN(RAM) + LENGTH(RAM) - STACK_SIZE;
        __heap_end = .;
    } > RAM

    .stack (NOLOAD) : ALIGN(0x20000)   /* the MPU guard at its base: aligned to its size */
    {
        __stack_limit = .;
        . += STACK_SIZE;
        __stack_top = .;
    } > RAM
}
