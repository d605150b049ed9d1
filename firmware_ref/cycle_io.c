/* cycle_io.c: the golden frame vector format (firmware_ref/gen_frame_vectors.py) replayed
 * through fc_cycle, shared by the host CLI (cycle_replay.c) and the Cortex-M replay
 * (target/replay_target.c --frames).
 *
 * Every record but `tx` is echoed as read; at the end of each period (the next `period`
 * line or the end of the file) fc_cycle runs on the period's rx frames, timing flags and
 * reference words, and the frames it returns are printed as `tx` lines. So the output is
 * the file without its comments exactly when fc_cycle sends what the Python node sent.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cycle_io.h"

#define MAX_RX 32
#define MAX_TX 16
#define MAX_REF 4

typedef struct {
    long period;
    int open;
    uint32_t timing;
    int n_rx, n_ref, missing_ref;
    fc_can_frame_t rx[MAX_RX];
    int32_t ref_tick[MAX_REF];
    fc_input_t ref[MAX_REF];
} period_t;

/* static: keeps the stack of the small targets for the cycle itself */
static period_t cur;
static fc_can_frame_t tx[MAX_TX];
static fc_params_t params;
static fc_cycle_t cycle;

static int fail(const char *what, long line)
{
    fprintf(stderr, "replay: line %ld: %s\n", line, what);
    return 2;
}

static void lookup_ref(void *user, int32_t tick, fc_input_t *in)
{
    period_t *p = (period_t *)user;
    int i;
    for (i = 0; i < p->n_ref; i++) {
        if (p->ref_tick[i] == tick) {
            in->xd = p->ref[i].xd;
            in->vd = p->ref[i].vd;
            in->ad = p->ref[i].ad;
            return;
        }
    }
    p->missing_ref = 1;
    in->xd = in->vd = in->ad = 0;
}

static void print_frame(FILE *out, const char *tag, const fc_can_frame_t *f)
{
    int i;
    fprintf(out, "%s,%lu,%u,%u,%u,", tag, (unsigned long)f->id, (unsigned)f->dlc,
            (unsigned)f->len, (unsigned)f->flags);
    for (i = 0; i < 8; i++) fprintf(out, "%02x", (unsigned)f->data[i]);
    fputc('\n', out);
}

static int parse_hex8(const char *s, uint8_t *data)
{
    int i;
    for (i = 0; i < 16; i++) {
        char ch = s[i];
        int v = ch >= '0' && ch <= '9' ? ch - '0' : ch >= 'a' && ch <= 'f' ? ch - 'a' + 10 : -1;
        if (v < 0) return -1;
        data[i / 2] = (uint8_t)((i % 2 == 0) ? v << 4 : data[i / 2] | v);
    }
    return s[16] == '\0' || s[16] == '\n' || s[16] == '\r' ? 0 : -1;
}

static int run_period(FILE *out, fc_cycle_fn fn, long line)
{
    int n, i;
    if (!cur.open) return 0;
    cur.missing_ref = 0;
    n = fn(&cycle, cur.rx, cur.n_rx, cur.timing, lookup_ref, &cur, tx, MAX_TX);
    if (cur.missing_ref) return fail("fc_cycle asked for the reference of a tick the period "
                                     "has no ref record for", line);
    if (cycle.tx_dropped != 0u) return fail("more tx frames than the replay holds", line);
    for (i = 0; i < n; i++) print_frame(out, "tx", &tx[i]);
    cur.open = 0;
    return 0;
}

int cycle_replay(FILE *in, FILE *out, fc_cycle_fn fn)
{
    static char line[LINE_MAX_LEN];
    long long w[MAX_WORDS];
    long lineno = 0;
    int have_params = 0, have_limits = 0, rc;
    while (fgets(line, sizeof line, in) != NULL) {
        char *comma;
        lineno++;
        if (strchr(line, '\n') == NULL && !feof(in)) return fail("line too long", lineno);
        if (line[0] == '#' || line[0] == '\n' || line[0] == '\r') continue;
        comma = strchr(line, ',');
        if (comma == NULL) return fail("no ',' after the record tag", lineno);
        *comma = '\0';
        if (strcmp(line, "rx") == 0 || strcmp(line, "tx") == 0) {
            fc_can_frame_t f;
            char *hex;
            int n;
            int is_rx = line[0] == 'r';
            /* id,dlc,len,flags then the 16 hex digits */
            hex = comma + 1;
            for (n = 0; n < 4 && (hex = strchr(hex, ',')) != NULL; n++) hex++;
            if (n != 4 || hex == NULL) return fail("bad frame record", lineno);
            hex[-1] = '\0';
            if (replay_parse_words(comma + 1, w, 4) != 4 || w[0] < 0 || w[0] > 0x1FFFFFFF ||
                w[1] < 0 || w[1] > 255 || w[2] < 0 || w[2] > 8 || w[3] < 0 || w[3] > 15)
                return fail("bad frame record", lineno);
            memset(&f, 0, sizeof f);
            f.id = (uint32_t)w[0];
            f.dlc = (uint8_t)w[1];
            f.len = (uint8_t)w[2];
            f.flags = (uint8_t)w[3];
            if (parse_hex8(hex, f.data) != 0) return fail("bad frame data", lineno);
            if (!is_rx) continue; /* the expected output: what this replay prints */
            if (!cur.open || cur.n_rx == MAX_RX) return fail("rx outside a period or too many",
                                                             lineno);
            cur.rx[cur.n_rx++] = f;
            print_frame(out, "rx", &f);
            continue;
        }
        rc = replay_parse_words(comma + 1, w, MAX_WORDS);
        if (rc < 0) return fail("bad integer list", lineno);
        if (strcmp(line, "params") == 0) {
            if (have_params || replay_set_params(&params, w, rc) != 0)
                return fail("bad params record", lineno);
            have_params = 1;
            fprintf(out, "params");
            {
                int i;
                for (i = 0; i < rc; i++) fprintf(out, ",%lld", w[i]);
            }
            fputc('\n', out);
        } else if (strcmp(line, "limits") == 0) {
            fc_limits_t lim;
            int i;
            if (!have_params || have_limits || rc != 5) return fail("bad limits record", lineno);
            for (i = 0; i < 5; i++)
                if (w[i] < INT32_MIN || w[i] > INT32_MAX) return fail("bad limits record", lineno);
            lim.x_min = (int32_t)w[0];
            lim.x_max = (int32_t)w[1];
            lim.v_max = (int32_t)w[2];
            lim.u_max = (int32_t)w[3];
            lim.stale_cycles = (int32_t)w[4];
            fc_cycle_init(&cycle, &params, &lim);
            have_limits = 1;
            fprintf(out, "limits,%ld,%ld,%ld,%ld,%ld\n", (long)lim.x_min, (long)lim.x_max,
                    (long)lim.v_max, (long)lim.u_max, (long)lim.stale_cycles);
        } else if (strcmp(line, "period") == 0) {
            if (!have_limits || rc != 1) return fail("bad period record", lineno);
            if ((rc = run_period(out, fn, lineno)) != 0) return rc;
            memset(&cur, 0, sizeof cur);
            cur.open = 1;
            cur.period = (long)w[0];
            fprintf(out, "period,%ld\n", cur.period);
        } else if (strcmp(line, "ref") == 0) {
            int i;
            if (!cur.open || rc != 4 || cur.n_ref == MAX_REF) return fail("bad ref record", lineno);
            for (i = 0; i < 4; i++)
                if (w[i] < INT32_MIN || w[i] > INT32_MAX) return fail("bad ref record", lineno);
            cur.ref_tick[cur.n_ref] = (int32_t)w[0];
            cur.ref[cur.n_ref].xd = (int32_t)w[1];
            cur.ref[cur.n_ref].vd = (int32_t)w[2];
            cur.ref[cur.n_ref].ad = (int32_t)w[3];
            cur.n_ref++;
            fprintf(out, "ref,%ld,%ld,%ld,%ld\n", (long)w[0], (long)w[1], (long)w[2], (long)w[3]);
        } else if (strcmp(line, "timing") == 0) {
            if (!cur.open || rc != 1 || w[0] < 0 || w[0] > 0xFFFF)
                return fail("bad timing record", lineno);
            cur.timing = (uint32_t)w[0];
            fprintf(out, "timing,%lu\n", (unsigned long)cur.timing);
        } else {
            return fail("unknown record tag", lineno);
        }
    }
    if (ferror(in)) return fail("read error", lineno);
    if (!have_limits) return fail("no params and limits records", lineno);
    return run_period(out, fn, lineno);
}
