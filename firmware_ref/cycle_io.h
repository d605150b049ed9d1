/* cycle_io.h: replay a golden frame vector file through fc_cycle (see cycle_io.c). */
#ifndef CYCLE_IO_H
#define CYCLE_IO_H

#include <stdio.h>

#include "fc_cycle.h"
#include "replay_io.h"

typedef int (*fc_cycle_fn)(fc_cycle_t *c, const fc_can_frame_t *rx, int n_rx,
                           uint32_t timing_flags, fc_ref_fn ref, void *user,
                           fc_can_frame_t *tx, int max_tx);

/* Echo `in` (without comments and expected tx lines) to `out`, printing the tx frames of
 * `fn` (fc_cycle or a wrapper measuring it) per period. 0, or 2 after a one-line
 * "replay: line N: why" on stderr. */
int cycle_replay(FILE *in, FILE *out, fc_cycle_fn fn);

#endif /* CYCLE_IO_H */
