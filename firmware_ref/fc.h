/* fc.h: adaptive friction compensator step (Misovec 1997, eq. 2.17, 3.2-3.10), integer only.
 *
 * Mirrored line by line by controller/fixed/step.py. The structs fc_params_t, fc_state_t,
 * fc_input_t, fc_output_t, the typedefs of every number format (fc_acc_t = Q23.40, ...),
 * the shifts and the limits are generated into fc_formats.h from controller/fixed/ (the
 * one source); the C side never computes a float: every parameter arrives as an integer,
 * converted once by controller.fixed.compensator.fixed_params().
 */
#ifndef FC_H
#define FC_H

#include <stdint.h>

#include "fc_formats.h"

void fc_init(const fc_params_t *p, fc_state_t *s);
void fc_step(const fc_params_t *p, fc_state_t *s, const fc_input_t *in, fc_output_t *out);

/* The nominal reference plus the p.e. tones, saturated; advances the phases one step. */
void fc_pe_reference(const fc_params_t *p, fc_phase_t *phase, fc_x_t *xd, fc_x_t *vd,
                     fc_x_t *ad);

/* Table lookups of the step: sin(2 pi phase / 2^32) and exp(-(v/v0)^2), Q1.30. */
fc_unit_t fc_sin_q30(fc_phase_t phase);
fc_unit_t fc_exp_q30(fc_x_t v, fc_inv_t inv_v0);

#endif /* FC_H */
