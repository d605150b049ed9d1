/* replay_io.c: the golden vector format (firmware_ref/gen_vectors.py) read and echoed,
 * shared by the host replay (replay.c) and the Cortex-M replay (target/replay_target.c).
 * Portable C99 and stdio only: on the targets stdio is newlib over semihosting.
 */
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "replay_io.h"


int replay_parse_words(char *text, long long *w, int max)
{
    int n = 0;
    char *p = text;
    while (*p != '\0' && *p != '\n' && *p != '\r') {
        char *end;
        long long value;
        if (n >= max) {
            return -1;
        }
        errno = 0;
        value = strtoll(p, &end, 10);
        if (end == p || errno != 0) {
            return -1;
        }
        w[n++] = value;
        p = end;
        if (*p == ',') {
            p++;
        } else if (*p != '\0' && *p != '\n' && *p != '\r') {
            return -1;
        }
    }
    return n;
}

static int fits_i32(long long v) { return v >= INT32_MIN && v <= INT32_MAX; }
static int fits_u32(long long v) { return v >= 0 && v <= (long long)UINT32_MAX; }

/* Words <-> struct members, by the member lists of the generated fc_formats.h
 * (FC_<STRUCT>_MEMBERS(X): X(name, count, kind)), so this file knows no layout. */
static int get_I64(int64_t *dst, int count, const long long *w, int *k)
{
    int i;
    for (i = 0; i < count; i++) dst[i] = (int64_t)w[(*k)++];
    return 0;
}

static int get_I32(int32_t *dst, int count, const long long *w, int *k)
{
    int i;
    for (i = 0; i < count; i++) {
        if (!fits_i32(w[*k])) return -1;
        dst[i] = (int32_t)w[(*k)++];
    }
    return 0;
}

static int get_U32(uint32_t *dst, int count, const long long *w, int *k)
{
    int i;
    for (i = 0; i < count; i++) {
        if (!fits_u32(w[*k])) return -1;
        dst[i] = (uint32_t)w[(*k)++];
    }
    return 0;
}

static void put_I64(FILE *f, const int64_t *src, int count)
{
    int i;
    for (i = 0; i < count; i++) fprintf(f, ",%lld", (long long)src[i]);
}

static void put_I32(FILE *f, const int32_t *src, int count)
{
    int i;
    for (i = 0; i < count; i++) fprintf(f, ",%ld", (long)src[i]);
}

static void put_U32(FILE *f, const uint32_t *src, int count)
{
    int i;
    for (i = 0; i < count; i++) fprintf(f, ",%lu", (unsigned long)src[i]);
}

#define KIND_I64 int64_t
#define KIND_I32 int32_t
#define KIND_U32 uint32_t
#define GET_MEMBER(name, count, kind)                                                       \
    if (get_##kind((KIND_##kind *)(void *)&obj->name, count, w, &k) != 0) return -1;
#define PUT_MEMBER(name, count, kind)                                                       \
    put_##kind(f, (const KIND_##kind *)(const void *)&obj->name, count);

int replay_set_params(fc_params_t *obj, const long long *w, int n)
{
    int k = 0;
    if (n != FC_PARAMS_WORDS) return -1;
    FC_PARAMS_MEMBERS(GET_MEMBER)
    return 0;
}

static int set_state(fc_state_t *obj, const long long *w, int n)
{
    int k = 0;
    if (n != FC_STATE_WORDS) return -1;
    FC_STATE_MEMBERS(GET_MEMBER)
    return 0;
}

static int set_input(fc_input_t *obj, const long long *w, int n)
{
    int k = 0;
    if (n < FC_INPUT_WORDS) return -1;
    FC_INPUT_MEMBERS(GET_MEMBER)
    return 0;
}

static void print_params(FILE *f, const fc_params_t *obj)
{
    fprintf(f, "params");
    FC_PARAMS_MEMBERS(PUT_MEMBER)
    fprintf(f, "\n");
}

static void print_state_words(FILE *f, const fc_state_t *obj) { FC_STATE_MEMBERS(PUT_MEMBER) }
static void print_input_words(FILE *f, const fc_input_t *obj) { FC_INPUT_MEMBERS(PUT_MEMBER) }
static void print_output_words(FILE *f, const fc_output_t *obj)
{
    FC_OUTPUT_MEMBERS(PUT_MEMBER)
}

static int fail(const char *what, long line)
{
    fprintf(stderr, "replay: line %ld: %s\n", line, what);
    return 2;
}

int read_vectors(FILE *in, vectors_t *v, FILE *echo, fc_step_fn step)
{
    char line[LINE_MAX_LEN];
    long long w[MAX_WORDS];
    long lineno = 0, cap = 0;
    int have_params = 0, have_state = 0;
    while (fgets(line, sizeof line, in) != NULL) {
        char *comma;
        int n;
        lineno++;
        if (strchr(line, '\n') == NULL && !feof(in)) return fail("line too long", lineno);
        if (line[0] == '#' || line[0] == '\n' || line[0] == '\r') continue;
        comma = strchr(line, ',');
        if (comma == NULL) return fail("no ',' after the record tag", lineno);
        *comma = '\0';
        n = replay_parse_words(comma + 1, w, MAX_WORDS);
        if (n < 0) return fail("bad integer list", lineno);
        if (strcmp(line, "params") == 0) {
            if (have_params || replay_set_params(&v->params, w, n) != 0)
                return fail("bad params record", lineno);
            have_params = 1;
            fc_init(&v->params, &v->state);
            if (echo != NULL) print_params(echo, &v->params);
        } else if (strcmp(line, "state") == 0) {
            if (!have_params || have_state || set_state(&v->state, w, n) != 0)
                return fail("bad state record (must follow params, once)", lineno);
            have_state = 1;
            if (echo != NULL) {
                fprintf(echo, "state");
                print_state_words(echo, &v->state);
                fprintf(echo, "\n");
            }
        } else if (strcmp(line, "step") == 0) {
            fc_input_t inp;
            if (!have_params || set_input(&inp, w, n) != 0)
                return fail("bad step record (must follow params)", lineno);
            if (echo != NULL) {
                fc_output_t out;
                step(&v->params, &v->state, &inp, &out);
                fprintf(echo, "step");
                print_input_words(echo, &inp);
                print_output_words(echo, &out);
                print_state_words(echo, &v->state);
                fprintf(echo, "\n");
            } else {
                if (v->n_inputs == cap) {
                    fc_input_t *grown;
                    cap = cap > 0 ? 2 * cap : 1024;
                    grown = realloc(v->inputs, (size_t)cap * sizeof *grown);
                    if (grown == NULL) return fail("out of memory", lineno);
                    v->inputs = grown;
                }
                v->inputs[v->n_inputs++] = inp;
            }
        } else {
            return fail("unknown record tag", lineno);
        }
    }
    if (ferror(in)) return fail("read error", lineno);
    if (!have_params) return fail("no params record", lineno);
    return 0;
}

