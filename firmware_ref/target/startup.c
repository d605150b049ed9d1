/* startup.c: reset and fault handling for the Cortex-M replay images (M0+, M3, M4).
 *
 * The board's linker script (mps2_an386.ld, mps2_an385.ld, microbit.ld, each including
 * common.ld) places the vector table at the start of flash and defines the symbols used
 * here. Reset: copy .data from flash, zero .bss, open the semihosting stdio handles, fetch the
 * command line from the host (SYS_GET_CMDLINE), call main(argc, argv), flush, and leave
 * QEMU with main's return value. A fault prints one line and exits with status 3.
 */
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "semihost.h"

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
extern void initialise_monitor_handles(void);
extern int main(int argc, char **argv);

#define MAX_ARGS 8
#define CMDLINE_LEN 512

static char cmdline[CMDLINE_LEN];
static char *argv_buf[MAX_ARGS + 1];

void Reset_Handler(void);
void Fault_Handler(void);

static int split_cmdline(void)
{
    struct {
        char *buf;
        uint32_t len;
    } block = {cmdline, CMDLINE_LEN - 1u};
    int argc = 0;
    char *p = cmdline;
    if (semihost_call(SEMIHOST_SYS_GET_CMDLINE, &block) != 0u) {
        return 0;
    }
    cmdline[block.len < CMDLINE_LEN ? block.len : CMDLINE_LEN - 1u] = '\0';
    while (*p != '\0' && argc < MAX_ARGS) {
        while (*p == ' ') *p++ = '\0';
        if (*p == '\0') break;
        argv_buf[argc++] = p;
        while (*p != '\0' && *p != ' ') p++;
    }
    argv_buf[argc] = NULL;
    return argc;
}

void Reset_Handler(void)
{
    uint32_t *dst = &_sdata;
    const uint32_t *src = &_sidata;
    int argc, rc;
    while (dst < &_edata) *dst++ = *src++;
    for (dst = &_sbss; dst < &_ebss; dst++) *dst = 0u;
    initialise_monitor_handles();
    argc = split_cmdline();
    rc = main(argc, argv_buf);
    (void)fflush(NULL);
    semihost_exit(rc);
}

void Fault_Handler(void)
{
    (void)semihost_call(SEMIHOST_SYS_WRITE0, "fault: hard fault or unhandled exception\n");
    semihost_exit(3);
}

/* Core exceptions only: the replay enables no peripheral interrupt. */
__attribute__((section(".isr_vector"), used)) static void (*const vectors[16])(void) = {
    (void (*)(void))(uintptr_t)&_estack, /* initial main stack pointer */
    Reset_Handler,
    Fault_Handler, /* NMI */
    Fault_Handler, /* HardFault */
    Fault_Handler, /* MemManage (M3/M4) */
    Fault_Handler, /* BusFault (M3/M4) */
    Fault_Handler, /* UsageFault (M3/M4) */
    0, 0, 0, 0,
    Fault_Handler, /* SVCall */
    Fault_Handler, /* DebugMonitor */
    0,
    Fault_Handler, /* PendSV */
    Fault_Handler, /* SysTick (polled, never enabled as an interrupt) */
};
