/*
 * quadgen bare-metal startup for Cortex-M4F under QEMU (mps2-an386), newlib + rdimon semihosting.
 *
 * Reset_Handler: enable the FPU (CPACR) before any floating-point instruction, copy .data from
 * flash, zero .bss, open the semihosting stdio handles, run main() and hand its return value to the
 * host as QEMU's exit status (SYS_EXIT_EXTENDED).  Any fault exits with a distinctive status
 * instead of hanging the emulator.
 *
 * Link with: -nostartfiles --specs=rdimon.specs -T link.ld
 */
#include <stdint.h>

#include "semihost.h"

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;

extern int main(void);
extern void initialise_monitor_handles(void);

void Reset_Handler(void);
void Fault_Handler(void);
void Default_Handler(void);

#define CPACR (*(volatile uint32_t *)0xE000ED88u)

/* ARM semihosting: operation number in r0, parameter (block) pointer in r1, bkpt 0xAB (Thumb). */
static uint32_t semihost_call(uint32_t op, const void *arg)
{
    register uint32_t r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

void qg_semihost_exit(int status)
{
    /* SYS_EXIT_EXTENDED (0x20) with ADP_Stopped_ApplicationExit: the status reaches the host.  Plain
     * SYS_EXIT on AArch32 only knows "success" or "failure". */
    const uint32_t block[2] = {0x20026u, (uint32_t)status};
    (void)semihost_call(0x20u, block);
    (void)semihost_call(0x18u, (const void *)0x20026u); /* fallback: SYS_EXIT */
    for (;;) {
    }
}

void Reset_Handler(void)
{
    uint32_t *src;
    uint32_t *dst;

    /* Full access to CP10 and CP11 (the single-precision FPU), then synchronise. */
    CPACR |= (0xFu << 20);
    __asm__ volatile("dsb\n\tisb" ::: "memory");

    src = &_sidata;
    for (dst = &_sdata; dst < &_edata;) {
        *dst++ = *src++;
    }
    for (dst = &_sbss; dst < &_ebss;) {
        *dst++ = 0u;
    }

    initialise_monitor_handles();
    qg_semihost_exit(main());
}

void Fault_Handler(void)
{
    qg_semihost_exit(QG_EXIT_FAULT);
}

void Default_Handler(void)
{
    qg_semihost_exit(QG_EXIT_UNEXPECTED_IRQ);
}

/* Cortex-M4 core exception vectors; the device interrupts of the board are not used. */
__attribute__((section(".isr_vector"), used))
static void (*const vector_table[16])(void) = {
    (void (*)(void))(&_estack), /* initial main stack pointer */
    Reset_Handler,
    Default_Handler, /* NMI */
    Fault_Handler,   /* HardFault */
    Fault_Handler,   /* MemManage */
    Fault_Handler,   /* BusFault */
    Fault_Handler,   /* UsageFault */
    0, 0, 0, 0,      /* reserved */
    Default_Handler, /* SVCall */
    Default_Handler, /* DebugMonitor */
    0,               /* reserved */
    Default_Handler, /* PendSV */
    Default_Handler, /* SysTick */
};
