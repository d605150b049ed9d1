/* replay.c: vector replay and bench CLI for the compensator step.
 *
 *   replay FILE|-              replay a vector file, print every output and state word
 *   replay --bench N FILE|-    run N steps over the file's inputs, print ns per step
 *
 * Vector file (CSV of integers, '#' lines are comments):
 *   params,<44 words of fc_params_t in member order>
 *   state,<8 words of fc_state_t: integ, theta[3], phase[4]>
 *   step,<x,v,xd,vd,ad>[,...]      one per control period; further columns are ignored
 * Output: the params and state lines, then per step
 *   step,x,v,xd,vd,ad,force,f_hat,s,integ,theta0,theta1,theta2,phase0..phase3
 * (the words after the step), i.e. exactly the golden vector format of
 * firmware_ref/gen_vectors.py. The state line, when given, replaces fc_init's state.
 */
#define _POSIX_C_SOURCE 199309L

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fc.h"

#define MAX_WORDS 64
#define LINE_MAX_LEN 4096

static int parse_words(char *text, long long *w, int max)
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

static int set_params(fc_params_t *obj, const long long *w, int n)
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

typedef struct {
    fc_params_t params;
    fc_state_t state;
    fc_input_t *inputs;
    long n_inputs;
} vectors_t;

/* Read a vector file; when echo != NULL replay while reading (one pass, any length). */
static int read_vectors(FILE *in, vectors_t *v, FILE *echo)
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
        n = parse_words(comma + 1, w, MAX_WORDS);
        if (n < 0) return fail("bad integer list", lineno);
        if (strcmp(line, "params") == 0) {
            if (have_params || set_params(&v->params, w, n) != 0)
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
                fc_step(&v->params, &v->state, &inp, &out);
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

static long long now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (long long)ts.tv_sec * 1000000000LL + (long long)ts.tv_nsec;
}

static int bench(const vectors_t *v, long long n_steps)
{
    fc_state_t s = v->state;
    fc_output_t out;
    long long k, t0, t1, ps;
    long i = 0;
    uint32_t check = 0;
    if (v->n_inputs == 0) {
        fprintf(stderr, "replay: --bench needs step records\n");
        return 2;
    }
    t0 = now_ns();
    for (k = 0; k < n_steps; k++) {
        fc_step(&v->params, &s, &v->inputs[i], &out);
        check = check * 31u + (uint32_t)out.force;
        if (++i == v->n_inputs) i = 0;
    }
    t1 = now_ns();
    ps = (t1 - t0) * 1000LL / (n_steps > 0 ? n_steps : 1);
    printf("steps=%lld total_ns=%lld ps_per_step=%lld checksum=%lu\n", n_steps, t1 - t0, ps,
           (unsigned long)check);
    return 0;
}

int main(int argc, char **argv)
{
    vectors_t v;
    FILE *in;
    long long n_bench = -1;
    const char *path;
    int rc;
    memset(&v, 0, sizeof v);
    if (argc == 4 && strcmp(argv[1], "--bench") == 0) {
        char *end;
        n_bench = strtoll(argv[2], &end, 10);
        if (*end != '\0' || n_bench <= 0) {
            fprintf(stderr, "replay: --bench N needs N > 0\n");
            return 2;
        }
        path = argv[3];
    } else if (argc == 2) {
        path = argv[1];
    } else {
        fprintf(stderr, "usage: replay [--bench N] FILE|-\n");
        return 2;
    }
    in = strcmp(path, "-") == 0 ? stdin : fopen(path, "r");
    if (in == NULL) {
        fprintf(stderr, "replay: cannot open %s\n", path);
        return 2;
    }
    rc = read_vectors(in, &v, n_bench > 0 ? NULL : stdout);
    if (in != stdin) fclose(in);
    if (rc == 0 && n_bench > 0) rc = bench(&v, n_bench);
    free(v.inputs);
    if (fflush(stdout) != 0) rc = 2;
    return rc;
}
