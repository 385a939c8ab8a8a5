/* Minimal Cortex-M4F start-up for QEMU's mps2-an386 board (and any Cortex-M4F).
 *
 * Reset_Handler enables the FPU (CPACR CP10/CP11 full access) before any
 * floating-point instruction can run, copies .data, clears .bss, calls
 * main() and leaves through semihosting SYS_EXIT with main's result.
 * Every fault or unexpected interrupt prints its name over semihosting and
 * exits with a failure status instead of hanging the emulator.
 * Written in assembly so that no compiler-generated code (which might use
 * the FPU) runs before CPACR is set.
 */
    .syntax unified
    .cpu cortex-m4
    .fpu fpv4-sp-d16
    .thumb

    .section .isr_vector, "a", %progbits
    .align 2
    .global __isr_vector
__isr_vector:
    .word __stack_top           /* initial main stack pointer */
    .word Reset_Handler
    .word NMI_Handler
    .word HardFault_Handler
    .word MemManage_Handler
    .word BusFault_Handler
    .word UsageFault_Handler
    .word 0, 0, 0, 0
    .word Default_Handler       /* SVCall */
    .word Default_Handler       /* DebugMonitor */
    .word 0
    .word Default_Handler       /* PendSV */
    .word Default_Handler       /* SysTick */
    .rept 32                    /* external interrupts of the AN386 (UARTs, timers, ...) */
    .word Default_Handler
    .endr
    .size __isr_vector, . - __isr_vector

    .text
    .align 2
    .thumb_func
    .global Reset_Handler
    .type Reset_Handler, %function
Reset_Handler:
    /* SCB->CPACR |= (3 << 20) | (3 << 22): CP10 and CP11 full access. */
    ldr r0, =0xE000ED88
    ldr r1, [r0]
    orr r1, r1, #(0xF << 20)
    str r1, [r0]
    dsb
    isb
    /* copy .data from its load address in flash */
    ldr r0, =__data_load
    ldr r1, =__data_start
    ldr r2, =__data_end
1:  cmp r1, r2
    bhs 2f
    ldr r3, [r0], #4
    str r3, [r1], #4
    b 1b
2:  /* zero .bss */
    ldr r1, =__bss_start
    ldr r2, =__bss_end
    movs r3, #0
3:  cmp r1, r2
    bhs 4f
    str r3, [r1], #4
    b 3b
4:  bl main
    bl semihost_exit            /* does not return */
5:  b 5b
    .size Reset_Handler, . - Reset_Handler

/* A fault prints its name and exits with a failure status. */
    .macro fault name, msg
    .thumb_func
    .weak \name
    .type \name, %function
\name:
    ldr r0, =\msg
    b fault_exit
    .size \name, . - \name
    .endm

    fault NMI_Handler, msg_nmi
    fault HardFault_Handler, msg_hard
    fault MemManage_Handler, msg_mem
    fault BusFault_Handler, msg_bus
    fault UsageFault_Handler, msg_usage
    fault Default_Handler, msg_default

    .thumb_func
    .type fault_exit, %function
fault_exit:
    bl semihost_write0
    movs r0, #99
    bl semihost_exit
6:  b 6b
    .size fault_exit, . - fault_exit
    .ltorg

    .section .rodata.startup_msgs, "a", %progbits
msg_nmi:     .asciz "FAULT NMI\n"
msg_hard:    .asciz "FAULT HardFault\n"
msg_mem:     .asciz "FAULT MemManage\n"
msg_bus:     .asciz "FAULT BusFault\n"
msg_usage:   .asciz "FAULT UsageFault\n"
msg_default: .asciz "FAULT unexpected interrupt\n"
