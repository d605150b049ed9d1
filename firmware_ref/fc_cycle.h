/* fc_cycle.h: the controller's cyclic entry on the wire of dbc/friction_hil.dbc.
 *
 * fc_cycle takes the CAN frames received in one control period and returns the frames to
 * send: each frame is validated as controller/bus/own/receiver.py does (own IDs ignored; ID,
 * DLC, CRC-8, reserved bits, ranges, then the per-ID counter), an accepted FEEDBACK runs
 * the cycle of controller/node.py with the friction-hil profile (controller/drives/own.py):
 * limits (position, velocity) -> fc_step -> force limit, a latched fault commanding zero
 * force, FORCE_CMD echoing the tick, CTRL_TELEMETRY pages and CTRL_STATUS on their phases.
 * Pack / unpack is cantools' (fc_can.c), the constants are generated (fc_can_profile.h).
 *
 * Time is counted in periods (one fc_cycle call each) where the Python node uses its
 * clock: FEEDBACK_STALE latches after `stale_cycles` periods without a valid FEEDBACK
 * (once one came), and a faulted node with no feedback sends CTRL_STATUS every
 * FC_STATUS_PERIOD periods. What only the platform knows (a command sent past its
 * deadline, a feedback that waited a period in the queue) comes in as `timing_flags`.
 * The re-sync of the tick after a silence of 128 periods (wall clock) is not here.
 */
#ifndef FC_CYCLE_H
#define FC_CYCLE_H

#include <stddef.h>
#include <stdint.h>

#include "fc.h"
#include "fc_can_profile.h"

/* fc_can_frame_t.flags */
#define FC_CAN_EXTENDED 1u /* 29-bit ID */
#define FC_CAN_REMOTE 2u
#define FC_CAN_ERROR 4u /* error frame */
#define FC_CAN_FD 8u

typedef struct {
    uint32_t id;
    uint8_t dlc;  /* the DLC field as received */
    uint8_t len;  /* data bytes present (0..8) */
    uint8_t flags; /* FC_CAN_* */
    uint8_t data[8];
} fc_can_frame_t;

/* What the receiver decided (reason names of controller/bus/own/frames.py / receiver.py) */
typedef enum {
    FC_RX_ACCEPTED = 0,
    FC_RX_IGNORED_OWN,
    FC_RX_UNKNOWN_ID,
    FC_RX_NOT_CLASSIC_CAN,
    FC_RX_WRONG_DLC,
    FC_RX_BAD_CRC,
    FC_RX_RESERVED_BITS,
    FC_RX_OUT_OF_RANGE,
    FC_RX_REPEATED,
    FC_RX_OLDER,
    FC_RX_N_VERDICTS
} fc_rx_verdict_t;

/* Counter continuity (controller/bus/own/counters.py Continuity) */
typedef enum { FC_SEQ_FIRST = 0, FC_SEQ_OK, FC_SEQ_REPEATED, FC_SEQ_SKIPPED, FC_SEQ_OLDER } fc_seq_t;

/* The receivable messages (the counters kept per ID) */
enum { FC_RX_FEEDBACK = 0, FC_RX_DRIVE_STATUS = 1, FC_RX_N_IDS = 2 };

typedef struct {
    uint8_t has_last[FC_RX_N_IDS];
    uint8_t last[FC_RX_N_IDS];
    uint32_t flags; /* FC_FAULT_* raised since fc_rx_take_flags */
    uint32_t received, accepted, ignored_own, lost, skips;
    uint32_t rejected[FC_RX_N_VERDICTS]; /* by verdict */
} fc_rx_t;

/* An accepted frame, decoded (raw words) */
typedef struct {
    int kind; /* FC_RX_FEEDBACK or FC_RX_DRIVE_STATUS */
    fc_seq_t seq;
    uint32_t lost;    /* SKIPPED: frames missing before this one */
    uint32_t advance; /* counter steps from the previous one: 1 + lost (0 for FIRST) */
    int32_t position, velocity; /* FEEDBACK, Q2.21 */
    uint32_t tick;              /* FEEDBACK / DRIVE_STATUS Tick */
    uint32_t mode, faults, alive; /* DRIVE_STATUS */
} fc_rx_info_t;

uint8_t fc_crc8_j1850(const uint8_t *data, size_t n);
/* E2E CRC of a frame: CRC-8 over [id & 0xFF, data[0..6]] */
uint8_t fc_frame_crc(uint32_t id, const uint8_t *data);

void fc_rx_init(fc_rx_t *rx);
/* Validate one received frame; `info` (may be NULL) is filled when accepted. */
fc_rx_verdict_t fc_rx_frame(fc_rx_t *rx, const fc_can_frame_t *f, fc_rx_info_t *info);
/* The fault flags raised since the last call (for the next CTRL_STATUS). */
uint32_t fc_rx_take_flags(fc_rx_t *rx);
/* Forget one ID's counter (FC_RX_FEEDBACK / FC_RX_DRIVE_STATUS): its next frame is FIRST. */
void fc_rx_reset(fc_rx_t *rx, int which);

/* Hard limits in wire words, inclusive: x_min <= x <= x_max, |v| <= v_max, |u| <= u_max
 * pass (controller.node.Limits converted exactly: ceil / floor of limit * 2^frac). */
typedef struct {
    int32_t x_min, x_max, v_max; /* Q2.21 */
    int32_t u_max;               /* Q15.16 */
    int32_t stale_cycles;
} fc_limits_t;

/* The nominal reference of tick `tick` into in->xd, in->vd, in->ad (Q10.21 words). */
typedef void (*fc_ref_fn)(void *user, int32_t tick, fc_input_t *in);

typedef struct {
    const fc_params_t *params;
    fc_limits_t lim;
    fc_state_t state;
    fc_output_t out; /* of the newest step */
    fc_rx_t rx;
    int32_t tick; /* newest valid FEEDBACK tick, unwrapped (-1: none yet) */
    uint32_t mode, latched, flags;
    uint32_t alive_cmd, alive_status, alive_tele;
    int32_t snap[4], snap_tick; /* telemetry snapshot (Q7.24, Q7.24, Q7.24, Q15.16) */
    int has_snapshot;
    uint32_t silent; /* periods since the newest valid FEEDBACK */
    uint32_t periods;
    int32_t heartbeat_at; /* period of the next faulted CTRL_STATUS (-1: none) */
    int32_t last_valid_period; /* -1: none */
    uint32_t tx_dropped; /* frames that did not fit the caller's tx array */
    /* where the current call writes */
    fc_can_frame_t *tx;
    int n_tx, max_tx;
} fc_cycle_t;

void fc_cycle_init(fc_cycle_t *c, const fc_params_t *p, const fc_limits_t *lim);
/* One control period: the frames received in it, in order. Returns the number of frames
 * written to tx (at most max_tx; more are counted in tx_dropped). */
int fc_cycle(fc_cycle_t *c, const fc_can_frame_t *rx, int n_rx, uint32_t timing_flags,
             fc_ref_fn ref, void *user, fc_can_frame_t *tx, int max_tx);
/* Clear a latched fault and start the law afresh (controller.node.ControllerNode.rearm). */
void fc_cycle_rearm(fc_cycle_t *c);
/* A fault the platform's supervision found (a silence measured on its clock, the task's
 * room at the first FEEDBACK, the bus failing): latched as fc_cycle latches its own,
 * CTRL_STATUS at once into tx. Returns the frames written (0 if already latched). */
int fc_cycle_latch(fc_cycle_t *c, uint32_t flag, fc_can_frame_t *tx, int max_tx);
/* The node is leaving (controller/drives/own.py OwnDrive.close): mode SAFE_STOP, a
 * zero-force FORCE_CMD for the next tick and CTRL_STATUS into tx. Returns the count. */
int fc_cycle_leave(fc_cycle_t *c, fc_can_frame_t *tx, int max_tx);

#endif /* FC_CYCLE_H */
