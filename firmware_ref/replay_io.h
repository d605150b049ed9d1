/* replay_io.h: read (and replay while reading) a golden vector file; see replay_io.c. */
#ifndef REPLAY_IO_H
#define REPLAY_IO_H

#include <stdio.h>

#include "fc.h"

typedef void (*fc_step_fn)(const fc_params_t *p, fc_state_t *s, const fc_input_t *in,
                           fc_output_t *out);

typedef struct {
    fc_params_t params;
    fc_state_t state;
    fc_input_t *inputs;
    long n_inputs;
} vectors_t;

/* Read a vector file into v. With echo != NULL, replay while reading (one pass, any
 * length): every record is printed to echo, each step computed by `step` (fc_step or a
 * wrapper that measures it); without echo the inputs are kept in v->inputs (malloc).
 * Returns 0, or 2 after a one-line "replay: line N: why" on stderr. */
int read_vectors(FILE *in, vectors_t *v, FILE *echo, fc_step_fn step);

#define MAX_WORDS 64
#define LINE_MAX_LEN 1024 /* the longest vector line is under 300 characters */

/* A comma-separated list of decimal integers (up to the line end): count, or -1. */
int replay_parse_words(char *text, long long *w, int max);
/* fc_params_t from its FC_PARAMS_WORDS words in member order: 0, or -1. */
int replay_set_params(fc_params_t *obj, const long long *w, int n);

#endif /* REPLAY_IO_H */
