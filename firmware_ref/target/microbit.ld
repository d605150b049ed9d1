/* microbit.ld: BBC micro:bit, nRF51822 (Cortex-M0, ARMv6-M as the M0+), qemu-system-arm
 * -M microbit: 256 KiB flash at 0, 16 KiB RAM at 0x20000000 (QEMU has no M0+ board; the
 * M0+ build runs here unchanged, same instruction set). */
MEMORY
{
    FLASH (rx) : ORIGIN = 0x00000000, LENGTH = 256K
    RAM (rwx) : ORIGIN = 0x20000000, LENGTH = 16K
}
STACK_SIZE = 4K; /* heap (stdio buffers) grows from .bss up to the stack pointer */
INCLUDE common.ld
