/* mps2_an385.ld: Arm MPS2 with the AN385 FPGA image (Cortex-M3), qemu-system-arm -M
 * mps2-an385: 4 MiB SSRAM1 at 0 stands in for flash, 4 MiB SSRAM2/3 at 0x20000000. */
MEMORY
{
    FLASH (rx) : ORIGIN = 0x00000000, LENGTH = 4M
    RAM (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}
STACK_SIZE = 16K;
INCLUDE common.ld
