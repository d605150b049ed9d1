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

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fc.h"
#include "replay_io.h"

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
    rc = read_vectors(in, &v, n_bench > 0 ? NULL : stdout, fc_step);
    if (in != stdin) fclose(in);
    if (rc == 0 && n_bench > 0) rc = bench(&v, n_bench);
    free(v.inputs);
    if (fflush(stdout) != 0) rc = 2;
    return rc;
}
