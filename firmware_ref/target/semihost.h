/* semihost.h: the few Arm semihosting calls the start-up code and the replay need
 * (everything else, files and stdio, goes through newlib's librdimon). */
#ifndef SEMIHOST_H
#define SEMIHOST_H

#include <stdint.h>

#define SEMIHOST_SYS_WRITE0 0x04u
#define SEMIHOST_SYS_GET_CMDLINE 0x15u
#define SEMIHOST_SYS_EXIT_EXTENDED 0x20u
#define SEMIHOST_APPLICATION_EXIT 0x20026u

/* BKPT 0xAB with r0 = operation, r1 = argument block; r0 holds the result. */
static inline uint32_t semihost_call(uint32_t op, const void *arg)
{
    register uint32_t r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

/* Leave QEMU with exit status `code` (SYS_EXIT_EXTENDED keeps the code). */
static inline void semihost_exit(int code)
{
    uint32_t block[2];
    block[0] = SEMIHOST_APPLICATION_EXIT;
    block[1] = (uint32_t)code;
    (void)semihost_call(SEMIHOST_SYS_EXIT_EXTENDED, block);
    for (;;) {
    }
}

#endif /* SEMIHOST_H */
