/* cycle_replay.c: replay golden frame vectors through fc_cycle on the host.
 *
 *   cycle_replay FILE|-
 *
 * prints the file without its comments when fc_cycle sends, period by period, the frames
 * the Python node sent (firmware_ref/gen_frame_vectors.py; format in cycle_io.c).
 */
#include <stdio.h>
#include <string.h>

#include "cycle_io.h"

int main(int argc, char **argv)
{
    FILE *in;
    int rc;
    if (argc != 2) {
        fprintf(stderr, "usage: cycle_replay FILE|-\n");
        return 2;
    }
    in = strcmp(argv[1], "-") == 0 ? stdin : fopen(argv[1], "r");
    if (in == NULL) {
        fprintf(stderr, "replay: cannot open %s\n", argv[1]);
        return 2;
    }
    rc = cycle_replay(in, stdout, fc_cycle);
    if (in != stdin) fclose(in);
    if (fflush(stdout) != 0) rc = 2;
    return rc;
}
