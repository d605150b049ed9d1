/* replay_target.c: the vector replay on a Cortex-M board under qemu-system-arm, with
 * semihosting (files and stdout are the host's).
 *
 *   replay_target FILE [COST]            step vectors (firmware_ref/vectors)
 *   replay_target --frames FILE [COST]   frame vectors (firmware_ref/frame_vectors)
 *
 * prints exactly what the host `replay FILE` (firmware_ref/replay_io.c) or `cycle_replay
 * FILE` (cycle_io.c) prints and, with COST, writes one line of cost figures of each
 * fc_step (fc_cycle: each period) call to the host file COST:
 *
 *   steps=N insn_sum=S insn_min=A insn_max=B stack_max=D tick_empty=E tick_256nop=T
 *   sizeof_params=.. sizeof_state=.. sizeof_input=.. sizeof_output=.. sizeof_cycle=..
 * (one line)
 *
 * Instructions are counted with SysTick (processor clock, polled) around each fc_step
 * call. They are instructions only when QEMU runs with -icount (virtual time advances a
 * fixed 2^shift ns per instruction): a straight run of 256 NOPs calibrates ticks per
 * instruction and an empty measurement the cost of the two counter reads, so
 * insn = round((ticks - E) * 256 / (T - E)), exact while T - E >> 256. stack_max is the
 * deepest stack use of one fc_step call (bytes, the call's own pushes included), from a
 * painted window below the caller's stack pointer.
 */
#include <stdio.h>
#include <string.h>

#include "cycle_io.h"
#include "fc.h"
#include "replay_io.h"

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define SYST_MASK 0x00FFFFFFu
#define STEP_STACK_WINDOW 2048u
#define PAINT 0x5AA5C33Cu

typedef struct {
    uint32_t tick_empty, tick_nop;
    uint64_t sum;
    uint32_t n, min, max, stack_max;
} cost_t;

static cost_t cost;

static uint32_t now(void) { return SYST_CVR; }

/* SysTick counts down modulo 2^24 */
static uint32_t elapsed(uint32_t t0, uint32_t t1) { return (t0 - t1) & SYST_MASK; }

#define NOP8 "nop\n nop\n nop\n nop\n nop\n nop\n nop\n nop\n"
#define NOP64 NOP8 NOP8 NOP8 NOP8 NOP8 NOP8 NOP8 NOP8

static void calibrate(void)
{
    uint32_t t0, t1;
    SYST_CSR = 0u;
    SYST_RVR = SYST_MASK;
    SYST_CVR = 0u;
    SYST_CSR = 5u; /* enable, processor clock, no interrupt */
    t0 = now();
    t1 = now();
    cost.tick_empty = elapsed(t0, t1);
    t0 = now();
    __asm__ volatile(NOP64 NOP64 NOP64 NOP64);
    t1 = now();
    cost.tick_nop = elapsed(t0, t1);
    cost.min = UINT32_MAX;
}

/* the caller's stack pointer (always inlined: read in the measuring function's frame) */
static inline __attribute__((always_inline)) uintptr_t stack_pointer(void)
{
    uintptr_t sp;
    __asm__ volatile("mov %0, sp" : "=r"(sp));
    return sp;
}

/* Paint the window below the caller's stack pointer `sp`, sparing the top 64 bytes where
 * this function's own frame lies (the measured calls use more than that). */
static void paint_window(uintptr_t sp)
{
    volatile uint32_t *w = (volatile uint32_t *)(sp - STEP_STACK_WINDOW);
    while ((uintptr_t)w < sp - 64u) *w++ = PAINT;
}

/* One measured call: instructions from the SysTick ticks, stack from the painted window:
 * the deepest word no longer painted. */
static void account(uint32_t t0, uint32_t t1, uintptr_t sp)
{
    volatile const uint32_t *w = (volatile const uint32_t *)(sp - STEP_STACK_WINDOW);
    uint32_t ticks, insn, used;
    uint32_t net = cost.tick_nop - cost.tick_empty;
    while ((uintptr_t)w < sp - 64u && *w == PAINT) w++;
    used = (uint32_t)(sp - (uintptr_t)w);
    ticks = elapsed(t0, t1);
    ticks = ticks > cost.tick_empty ? ticks - cost.tick_empty : 0u;
    insn = net > 0u ? (uint32_t)(((uint64_t)ticks * 256u + net / 2u) / net) : 0u;
    cost.sum += insn;
    cost.n++;
    if (insn < cost.min) cost.min = insn;
    if (insn > cost.max) cost.max = insn;
    if (used > cost.stack_max) cost.stack_max = used;
}

static void measured_step(const fc_params_t *p, fc_state_t *s, const fc_input_t *in,
                          fc_output_t *out)
{
    uintptr_t sp = stack_pointer();
    uint32_t t0, t1;
    paint_window(sp);
    t0 = now();
    fc_step(p, s, in, out);
    t1 = now();
    account(t0, t1, sp);
}

static int measured_cycle(fc_cycle_t *c, const fc_can_frame_t *rx, int n_rx,
                          uint32_t timing_flags, fc_ref_fn ref, void *user,
                          fc_can_frame_t *tx, int max_tx)
{
    uintptr_t sp = stack_pointer();
    uint32_t t0, t1;
    int n;
    paint_window(sp);
    t0 = now();
    n = fc_cycle(c, rx, n_rx, timing_flags, ref, user, tx, max_tx);
    t1 = now();
    account(t0, t1, sp);
    return n;
}

int main(int argc, char **argv)
{
    vectors_t v;
    FILE *in;
    int rc, frames = argc >= 2 && strcmp(argv[1], "--frames") == 0;
    if (frames) {
        argc--;
        argv++;
    }
    if (argc < 2 || argc > 3) {
        fprintf(stderr, "usage: replay_target [--frames] FILE [COST]\n");
        return 2;
    }
    memset(&v, 0, sizeof v);
    calibrate();
    in = fopen(argv[1], "r");
    if (in == NULL) {
        fprintf(stderr, "replay: cannot open %s\n", argv[1]);
        return 2;
    }
    rc = frames ? cycle_replay(in, stdout, measured_cycle)
                : read_vectors(in, &v, stdout, measured_step);
    fclose(in);
    if (fflush(stdout) != 0) rc = 2;
    if (rc == 0 && argc == 3) {
        FILE *f = fopen(argv[2], "w");
        if (f == NULL) {
            fprintf(stderr, "replay: cannot write %s\n", argv[2]);
            return 2;
        }
        fprintf(f, "steps=%lu insn_sum=%llu insn_min=%lu insn_max=%lu stack_max=%lu "
                   "tick_empty=%lu tick_256nop=%lu sizeof_params=%lu sizeof_state=%lu "
                   "sizeof_input=%lu sizeof_output=%lu sizeof_cycle=%lu\n",
                (unsigned long)cost.n, (unsigned long long)cost.sum,
                (unsigned long)(cost.n > 0u ? cost.min : 0u), (unsigned long)cost.max,
                (unsigned long)cost.stack_max, (unsigned long)cost.tick_empty,
                (unsigned long)cost.tick_nop, (unsigned long)sizeof(fc_params_t),
                (unsigned long)sizeof(fc_state_t), (unsigned long)sizeof(fc_input_t),
                (unsigned long)sizeof(fc_output_t), (unsigned long)sizeof(fc_cycle_t));
        if (fclose(f) != 0) rc = 2;
    }
    return rc;
}
