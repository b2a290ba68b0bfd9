/*
 * quadgen firmware linker script for QEMU's mps2-an386 (Cortex-M4F).
 *
 * QEMU maps 4 MB of ZBT SSRAM at 0x00000000 (used as "flash": code and constants) and 4 MB at
 * 0x20000000 (RAM).  The regions below are deliberately cut to the real target, the Pixhawk 2.1
 * Cube Black's STM32F427 (2 MB flash, 256 KB RAM), so that an image which would not fit the
 * vehicle does not link here either.
 */
ENTRY(Reset_Handler)

MEMORY
{
    FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 2048K
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 256K
}

/* Main stack at the top of RAM; the heap (newlib stdio buffers) grows up from the end of .bss. */
_estack = ORIGIN(RAM) + LENGTH(RAM);
_min_stack_size = 16K;

SECTIONS
{
    .text :
    {
        KEEP(*(.isr_vector))
        *(.text .text.*)
        *(.rodata .rodata.*)
        . = ALIGN(4);
    } > FLASH

    .ARM.extab : { *(.ARM.extab* .gnu.linkonce.armextab.*) } > FLASH
    .ARM.exidx :
    {
        __exidx_start = .;
        *(.ARM.exidx* .gnu.linkonce.armexidx.*)
        __exidx_end = .;
    } > FLASH

    . = ALIGN(4);
    _sidata = LOADADDR(.data);

    .data :
    {
        . = ALIGN(4);
        _sdata = .;
        *(.data .data.*)
        . = ALIGN(4);
        _edata = .;
    } > RAM AT > FLASH

    .bss (NOLOAD) :
    {
        . = ALIGN(4);
        _sbss = .;
        __bss_start__ = _sbss;
        *(.bss .bss.* COMMON)
        . = ALIGN(8);
        _ebss = .;
        __bss_end__ = _ebss;
    } > RAM

    /* Symbols newlib's _sbrk (librdimon) looks for. */
    end = _ebss;
    _end = _ebss;

    ASSERT(_ebss + _min_stack_size <= _estack, "RAM overflow: .data + .bss leave less than 16 KB of stack")
}
