/*
 * m4_startup.h -- what a vendor's startup file does, reduced to the minimum,
 * for the Cortex-M images (main_m4.c, main_m4_run.c, main_m4_learn.c, which
 * make m3-learn builds for a Cortex-M3 too): their default
 * OBS_DIM / ACT_DIM, the vector table (initial stack pointer and reset
 * handler) and the memory set-up the reset handler runs before main. The symbols come from the linker scripts that
 * csrc/Makefile writes.
 */
#ifndef HDPG_M4_STARTUP_H
#define HDPG_M4_STARTUP_H

#include <stdint.h>

/* The observation and action sizes the image is built for (firmware sizes its
 * buffers at compile time; the Makefile passes -DOBS_DIM=17 -DACT_DIM=6). */
#ifndef OBS_DIM
#define OBS_DIM 17
#endif
#ifndef ACT_DIM
#define ACT_DIM 6
#endif

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
void Reset_Handler(void);

/* .data copied from flash, .bss zeroed, the FPU (CP10, CP11) given full access
 * when the image uses one (not on a Cortex-M3, -mfloat-abi=soft: make m3-learn). */
static inline void hdpg_m4_startup(void)
{
    uint32_t *src = &_sidata, *dst = &_sdata;
    while (dst < &_edata)
        *dst++ = *src++;
    for (dst = &_sbss; dst < &_ebss;)
        *dst++ = 0;
#ifdef __ARM_FP
    *(volatile uint32_t *)0xE000ED88u |= 0xFu << 20;
#endif
}

__attribute__((section(".isr_vector"), used))
void (*const vector_table[2])(void) = {
    (void (*)(void))(uintptr_t)&_estack,  /* initial stack pointer */
    Reset_Handler,
};

#endif
