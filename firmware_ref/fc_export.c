/* fc_export.c: the fc_q.h helpers and struct sizes with external linkage, for the ctypes
 * tests only (linked into libfc.so, not into libfc.a). */
#include <stddef.h>

#include "fc.h"
#include "fc_q.h"

int32_t fcx_sat_s32(int64_t x) { return fc_sat_s32(x); }
int64_t fcx_rnd(int64_t x, int n) { return fc_rnd(x, n); }
int64_t fcx_mul_q(int32_t a, int32_t b, int n) { return fc_mul_q(a, b, n); }
int64_t fcx_asl(int64_t x, int n) { return fc_asl(x, n); }
int64_t fcx_clamp64(int64_t x, int64_t lo, int64_t hi) { return fc_clamp64(x, lo, hi); }
size_t fcx_sizeof_params(void) { return sizeof(fc_params_t); }
size_t fcx_sizeof_state(void) { return sizeof(fc_state_t); }
size_t fcx_sizeof_input(void) { return sizeof(fc_input_t); }
size_t fcx_sizeof_output(void) { return sizeof(fc_output_t); }
int fcx_max_tones(void) { return FC_MAX_TONES; }

/* the frame layer (fc_cycle.h) */
#include "fc_cycle.h"
size_t fcx_sizeof_can_frame(void) { return sizeof(fc_can_frame_t); }
size_t fcx_sizeof_rx(void) { return sizeof(fc_rx_t); }
size_t fcx_sizeof_rx_info(void) { return sizeof(fc_rx_info_t); }
size_t fcx_sizeof_limits(void) { return sizeof(fc_limits_t); }
size_t fcx_sizeof_cycle(void) { return sizeof(fc_cycle_t); }
