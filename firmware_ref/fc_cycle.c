/* fc_cycle.c: receive validation, counters, CRC-8 and the controller's cycle on the wire
 * of dbc/friction_hil.dbc (see fc_cycle.h). Mirrors controller/bus/own/receiver.py,
 * frames.py, counters.py, crc.py, controller/node.py and controller/drives/own.py in
 * that order of checks; pack / unpack by cantools (fc_can.c). Integers only.
 */
#include "fc_cycle.h"

#include <string.h>

#include "fc_can.h"
#include "fc_crc_table.h"
#include "fc_q.h"

/* the wire words are the step's words (FEEDBACK -> fc_input_t, fc_output_t -> FORCE_CMD) */
#if FC_WIRE_Q_FEEDBACK_POSITION != FC_Q_X || FC_WIRE_Q_FEEDBACK_VELOCITY != FC_Q_X || \
    FC_WIRE_Q_FORCE_CMD_FORCE != FC_Q_F || FC_WIRE_Q_CTRL_TELEMETRY_FHAT != FC_Q_F || \
    FC_WIRE_Q_CTRL_TELEMETRY_BHAT != FC_WIRE_Q_CTRL_TELEMETRY_ALPHA0HAT || \
    FC_WIRE_Q_CTRL_TELEMETRY_BHAT != FC_WIRE_Q_CTRL_TELEMETRY_ALPHA1HAT
#error "the DBC's Q formats differ from the step's: fc_cycle.c needs conversions"
#endif
/* counters wrap by masking (no divide: the M0+ has none) */
#if (FC_TICK_MODULUS & (FC_TICK_MODULUS - 1u)) != 0u || (FC_ALIVE_MODULUS & (FC_ALIVE_MODULUS - 1u)) != 0u
#error "counter moduli must be powers of two"
#endif

/* ------------------------------------------------------------------ CRC-8 J1850 */

uint8_t fc_crc8_j1850(const uint8_t *data, size_t n)
{
    uint8_t crc = FC_CRC_INIT;
    size_t i;
    for (i = 0; i < n; i++) crc = fc_crc8_table[crc ^ data[i]];
    return (uint8_t)(crc ^ FC_CRC_XOROUT);
}

uint8_t fc_frame_crc(uint32_t id, const uint8_t *data)
{
    uint8_t buf[8];
    buf[0] = (uint8_t)(id & 0xFFu);
    memcpy(&buf[1], data, 7);
    return fc_crc8_j1850(buf, 8);
}

/* ------------------------------------------------------------------ receiver */

void fc_rx_init(fc_rx_t *rx) { memset(rx, 0, sizeof *rx); }

static fc_rx_verdict_t reject(fc_rx_t *rx, fc_rx_verdict_t why, uint32_t flag)
{
    rx->rejected[why]++;
    rx->flags |= flag;
    return why;
}

static int is_own(uint32_t id)
{
    return id == FC_CAN_FORCE_CMD_FRAME_ID || id == FC_CAN_CTRL_STATUS_FRAME_ID ||
           id == FC_CAN_CTRL_TELEMETRY_FRAME_ID;
}

static uint64_t le64(const uint8_t *d)
{
    uint64_t v = 0;
    int i;
    for (i = 7; i >= 0; i--) v = (v << 8) | d[i];
    return v;
}

#define STATUS_FLAG_IN_RANGE(flag, field) ok = ok && fc_can_drive_status_##field##_is_in_range(m.field);
#define STATUS_FLAG_GET(flag, field) faults |= m.field != 0u ? (uint32_t)(flag) : 0u;

fc_rx_verdict_t fc_rx_frame(fc_rx_t *rx, const fc_can_frame_t *f, fc_rx_info_t *info)
{
    int which;
    uint32_t modulus, counter, delta;
    uint32_t len = (f->flags & FC_CAN_REMOTE) != 0u ? 0u : f->len;
    fc_rx_info_t got;
    fc_seq_t seq;
    memset(&got, 0, sizeof got);
    rx->received++;
    if ((f->flags & FC_CAN_EXTENDED) == 0u && is_own(f->id)) {
        rx->ignored_own++;
        return FC_RX_IGNORED_OWN;
    }
    if ((f->flags & (FC_CAN_ERROR | FC_CAN_FD)) != 0u)
        return reject(rx, FC_RX_NOT_CLASSIC_CAN, FC_FAULT_DLC_ERROR);
    if ((f->flags & FC_CAN_EXTENDED) != 0u) return reject(rx, FC_RX_UNKNOWN_ID, 0u);
    if (f->id == FC_CAN_FEEDBACK_FRAME_ID) {
        which = FC_RX_FEEDBACK;
    } else if (f->id == FC_CAN_DRIVE_STATUS_FRAME_ID) {
        which = FC_RX_DRIVE_STATUS;
    } else {
        return reject(rx, FC_RX_UNKNOWN_ID, 0u);
    }
    if (len != 8u || f->dlc != len) return reject(rx, FC_RX_WRONG_DLC, FC_FAULT_DLC_ERROR);
    if (f->data[7] != fc_frame_crc(f->id, f->data))
        return reject(rx, FC_RX_BAD_CRC, FC_FAULT_CRC_ERROR);
    got.kind = which;
    if (which == FC_RX_FEEDBACK) {
        struct fc_can_feedback_t m;
        if ((le64(f->data) & ~FC_USED_FEEDBACK) != 0u)
            return reject(rx, FC_RX_RESERVED_BITS, FC_FAULT_RANGE_ERROR);
        (void)fc_can_feedback_unpack(&m, f->data, 8);
        if (!fc_can_feedback_position_is_in_range(m.position) ||
            !fc_can_feedback_velocity_is_in_range(m.velocity) ||
            !fc_can_feedback_tick_is_in_range(m.tick))
            return reject(rx, FC_RX_OUT_OF_RANGE, FC_FAULT_RANGE_ERROR);
        got.position = m.position;
        got.velocity = m.velocity;
        got.tick = m.tick;
        modulus = FC_TICK_MODULUS;
        counter = m.tick;
    } else {
        struct fc_can_drive_status_t m;
        uint32_t faults = 0u;
        bool ok;
        if ((le64(f->data) & ~FC_USED_DRIVE_STATUS) != 0u)
            return reject(rx, FC_RX_RESERVED_BITS, FC_FAULT_RANGE_ERROR);
        (void)fc_can_drive_status_unpack(&m, f->data, 8);
        ok = fc_can_drive_status_mode_is_in_range(m.mode);
        FC_FAULT_FIELDS(STATUS_FLAG_IN_RANGE)
        ok = ok && fc_can_drive_status_alive_is_in_range(m.alive) &&
             fc_can_drive_status_tick_is_in_range(m.tick);
        if (!ok) return reject(rx, FC_RX_OUT_OF_RANGE, FC_FAULT_RANGE_ERROR);
        FC_FAULT_FIELDS(STATUS_FLAG_GET)
        got.mode = m.mode;
        got.faults = faults;
        got.tick = m.tick;
        got.alive = m.alive;
        modulus = FC_ALIVE_MODULUS;
        counter = m.alive;
    }
    /* counter continuity (counters.AliveChecker) */
    if (rx->has_last[which] == 0u) {
        seq = FC_SEQ_FIRST;
    } else {
        delta = (counter - rx->last[which]) & (modulus - 1u);
        seq = delta == 0u ? FC_SEQ_REPEATED
            : delta == 1u ? FC_SEQ_OK
            : delta < modulus / 2u ? FC_SEQ_SKIPPED
            : FC_SEQ_OLDER;
        if (seq == FC_SEQ_SKIPPED) got.lost = delta - 1u;
    }
    if (seq == FC_SEQ_REPEATED) return reject(rx, FC_RX_REPEATED, FC_FAULT_COUNTER_ERROR);
    if (seq == FC_SEQ_OLDER) return reject(rx, FC_RX_OLDER, FC_FAULT_COUNTER_ERROR);
    rx->has_last[which] = 1u;
    rx->last[which] = (uint8_t)counter;
    if (seq == FC_SEQ_SKIPPED) {
        rx->lost += got.lost;
        rx->skips++;
        rx->flags |= FC_FAULT_COUNTER_ERROR;
    }
    got.seq = seq;
    got.advance = seq == FC_SEQ_FIRST ? 0u : 1u + got.lost;
    rx->accepted++;
    if (info != NULL) *info = got;
    return FC_RX_ACCEPTED;
}

uint32_t fc_rx_take_flags(fc_rx_t *rx)
{
    uint32_t flags = rx->flags;
    rx->flags = 0u;
    return flags;
}

void fc_rx_reset(fc_rx_t *rx, int which)
{
    if (which >= 0 && which < FC_RX_N_IDS) rx->has_last[which] = 0u;
}

/* ------------------------------------------------------------------ sending */

static void emit(fc_cycle_t *c, uint32_t id, const uint8_t *data)
{
    fc_can_frame_t *f;
    if (c->n_tx >= c->max_tx) {
        c->tx_dropped++;
        return;
    }
    f = &c->tx[c->n_tx++];
    memset(f, 0, sizeof *f);
    f->id = id;
    f->dlc = 8u;
    f->len = 8u;
    memcpy(f->data, data, 8);
    f->data[7] = fc_frame_crc(id, f->data);
}

static uint8_t wrap(uint32_t *counter, uint32_t modulus)
{
    uint32_t v = *counter & (modulus - 1u);
    *counter = v + 1u;
    return (uint8_t)v;
}

static uint8_t tick_byte(int32_t tick) { return (uint8_t)((uint32_t)tick & (FC_TICK_MODULUS - 1u)); }

#define STATUS_FLAG_SET(flag, field) m.field = (faults & (uint32_t)(flag)) != 0u ? 1u : 0u;

static void send_status(fc_cycle_t *c, int32_t tick)
{
    struct fc_can_ctrl_status_t m;
    uint8_t data[8];
    uint32_t faults = c->latched | c->flags | fc_rx_take_flags(&c->rx);
    c->flags = 0u;
    (void)fc_can_ctrl_status_init(&m);
    m.mode = (uint8_t)c->mode;
    FC_FAULT_FIELDS(STATUS_FLAG_SET)
    m.alive = wrap(&c->alive_status, FC_ALIVE_MODULUS);
    m.tick = tick_byte(tick);
    (void)fc_can_ctrl_status_pack(data, &m, sizeof data);
    emit(c, FC_CAN_CTRL_STATUS_FRAME_ID, data);
}

static int32_t wire_s32(int64_t raw, int64_t lo, int64_t hi)
{
    return (int32_t)fc_clamp64(raw, lo, hi);
}

static void send_command(fc_cycle_t *c, int32_t tick, int32_t force)
{
    struct fc_can_force_cmd_t m;
    uint8_t data[8];
    (void)fc_can_force_cmd_init(&m);
    m.force = wire_s32(force, FC_RAW_FORCE_CMD_FORCE_MIN, FC_RAW_FORCE_CMD_FORCE_MAX);
    m.alive = wrap(&c->alive_cmd, FC_ALIVE_MODULUS);
    m.tick = tick_byte(tick);
    (void)fc_can_force_cmd_pack(data, &m, sizeof data);
    emit(c, FC_CAN_FORCE_CMD_FRAME_ID, data);
}

static void send_page(fc_cycle_t *c, uint32_t page)
{
    struct fc_can_ctrl_telemetry_t m;
    uint8_t data[8];
    (void)fc_can_ctrl_telemetry_init(&m);
    m.page = (uint8_t)page;
    m.b_hat = page == FC_PAGE_B_HAT ? c->snap[0] : 0;
    m.alpha0_hat = page == FC_PAGE_ALPHA0_HAT ? c->snap[1] : 0;
    m.alpha1_hat = page == FC_PAGE_ALPHA1_HAT ? c->snap[2] : 0;
    m.f_hat = page == FC_PAGE_F_HAT ? c->snap[3] : 0;
    m.alive = wrap(&c->alive_tele, FC_ALIVE_MODULUS);
    m.tick = tick_byte(c->snap_tick);
    (void)fc_can_ctrl_telemetry_pack(data, &m, sizeof data);
    emit(c, FC_CAN_CTRL_TELEMETRY_FRAME_ID, data);
}

/* ------------------------------------------------------------------ the cycle */

void fc_cycle_init(fc_cycle_t *c, const fc_params_t *p, const fc_limits_t *lim)
{
    memset(c, 0, sizeof *c);
    c->params = p;
    c->lim = *lim;
    fc_init(p, &c->state);
    fc_rx_init(&c->rx);
    c->tick = -1;
    c->mode = FC_MODE_INIT;
    c->heartbeat_at = -1;
    c->last_valid_period = -1;
}

/* controller.node.ControllerNode.latch + OwnDrive.on_fault */
static void latch(fc_cycle_t *c, uint32_t flag, int send)
{
    if (c->latched != 0u) return;
    c->latched = flag;
    c->mode = FC_MODE_FAULT;
    if (send) send_status(c, c->tick > 0 ? c->tick : 0);
    c->heartbeat_at = (int32_t)c->periods - 1 + (int32_t)FC_STATUS_PERIOD; /* this period + 10 */
}

static int32_t telemetry_word(int64_t acc_q40)
{
    return wire_s32(fc_rnd(acc_q40, FC_Q_ACC - FC_WIRE_Q_CTRL_TELEMETRY_BHAT),
                    FC_RAW_CTRL_TELEMETRY_BHAT_MIN,
                    FC_RAW_CTRL_TELEMETRY_BHAT_MAX);
}

/* ControllerNode._on_sample with OwnDrive.command and after_cycle */
static void on_sample(fc_cycle_t *c, const fc_rx_info_t *fb, fc_ref_fn ref, void *user)
{
    int32_t tick = c->tick < 0 ? (int32_t)fb->tick : c->tick + (int32_t)fb->advance;
    int32_t force = 0;
    int was_latched = c->latched != 0u;
    int64_t v = fb->velocity;
    c->tick = tick;
    c->last_valid_period = (int32_t)c->periods - 1;
    if (c->mode == FC_MODE_INIT) c->mode = FC_MODE_RUN;
    if (c->latched == 0u) {
        if (!(c->lim.x_min <= fb->position && fb->position <= c->lim.x_max)) {
            latch(c, FC_FAULT_LIMIT_POSITION, 0);
        } else if ((v < 0 ? -v : v) > c->lim.v_max) {
            latch(c, FC_FAULT_LIMIT_VELOCITY, 0);
        }
    }
    if (c->latched == 0u) {
        fc_input_t in = {0, 0, 0, 0, 0};
        int64_t u;
        ref(user, tick, &in);
        in.x = fb->position;
        in.v = fb->velocity;
        fc_step(c->params, &c->state, &in, &c->out);
        u = c->out.force;
        if ((u < 0 ? -u : u) > c->lim.u_max) latch(c, FC_FAULT_LIMIT_FORCE, 0);
        else force = c->out.force;
    }
    send_command(c, tick, c->latched != 0u ? 0 : force);
    if (c->latched != 0u && !was_latched) send_status(c, tick);
    if ((uint32_t)tick % FC_TELEMETRY_PERIOD == 0u) {
        int i;
        for (i = 0; i < 3; i++) {
            c->snap[i] = c->latched == 0u ? telemetry_word(c->state.theta[i]) : 0;
        }
        c->snap[3] = c->latched == 0u ? wire_s32(c->out.f_hat, FC_RAW_CTRL_TELEMETRY_FHAT_MIN,
                                                 FC_RAW_CTRL_TELEMETRY_FHAT_MAX) : 0;
        c->snap_tick = tick;
        c->has_snapshot = 1;
    }
    if (c->has_snapshot) {
        uint32_t phase = (uint32_t)tick % FC_TELEMETRY_PERIOD;
        if (phase == FC_TELEMETRY_PHASE_B_HAT) send_page(c, FC_PAGE_B_HAT);
        if (phase == FC_TELEMETRY_PHASE_ALPHA0_HAT) send_page(c, FC_PAGE_ALPHA0_HAT);
        if (phase == FC_TELEMETRY_PHASE_ALPHA1_HAT) send_page(c, FC_PAGE_ALPHA1_HAT);
        if (phase == FC_TELEMETRY_PHASE_F_HAT) send_page(c, FC_PAGE_F_HAT);
    }
    if ((uint32_t)tick % FC_STATUS_PERIOD == FC_STATUS_PHASE) send_status(c, tick);
}

int fc_cycle(fc_cycle_t *c, const fc_can_frame_t *rx, int n_rx, uint32_t timing_flags,
             fc_ref_fn ref, void *user, fc_can_frame_t *tx, int max_tx)
{
    int i;
    int32_t period = (int32_t)c->periods;
    c->tx = tx;
    c->n_tx = 0;
    c->max_tx = max_tx;
    c->periods++;
    c->flags |= timing_flags;
    for (i = 0; i < n_rx; i++) {
        fc_rx_info_t info;
        if (fc_rx_frame(&c->rx, &rx[i], &info) != FC_RX_ACCEPTED) continue;
        if (info.kind == FC_RX_FEEDBACK) {
            on_sample(c, &info, ref, user);
        } else if (info.mode == FC_MODE_SAFE_STOP || info.mode == FC_MODE_FAULT) {
            latch(c, FC_FAULT_PEER_FAULT, 1); /* the drive stopped or faulted */
        }
    }
    /* the node's timer: stale feedback, then a faulted node's heartbeat */
    if (c->last_valid_period >= 0 && c->latched == 0u &&
        period - c->last_valid_period >= c->lim.stale_cycles) {
        latch(c, FC_FAULT_FEEDBACK_STALE, 1);
    }
    if (c->heartbeat_at >= 0 && period >= c->heartbeat_at) {
        if (c->latched != 0u && (c->last_valid_period < 0 ||
                                 period - c->last_valid_period > (int32_t)FC_STATUS_PERIOD)) {
            send_status(c, c->tick > 0 ? c->tick : 0);
        }
        c->heartbeat_at = c->latched != 0u ? period + (int32_t)FC_STATUS_PERIOD : -1;
    }
    c->silent = c->last_valid_period >= 0 ? (uint32_t)(period - c->last_valid_period) : 0u;
    c->tx = NULL;
    return c->n_tx;
}

void fc_cycle_rearm(fc_cycle_t *c)
{
    if (c->latched == 0u) return;
    fc_rx_reset(&c->rx, FC_RX_DRIVE_STATUS);
    c->heartbeat_at = -1;
    c->latched = 0u;
    c->mode = c->tick >= 0 ? FC_MODE_RUN : FC_MODE_INIT;
    fc_init(c->params, &c->state);
    c->last_valid_period = (int32_t)c->periods - 1;
}

static void tx_begin(fc_cycle_t *c, fc_can_frame_t *tx, int max_tx)
{
    c->tx = tx;
    c->n_tx = 0;
    c->max_tx = max_tx;
}

static int tx_end(fc_cycle_t *c)
{
    c->tx = NULL;
    return c->n_tx;
}

int fc_cycle_latch(fc_cycle_t *c, uint32_t flag, fc_can_frame_t *tx, int max_tx)
{
    tx_begin(c, tx, max_tx);
    latch(c, flag, 1);
    return tx_end(c);
}

int fc_cycle_leave(fc_cycle_t *c, fc_can_frame_t *tx, int max_tx)
{
    int32_t next = c->tick >= 0 ? c->tick + 1 : 0;
    tx_begin(c, tx, max_tx);
    c->mode = FC_MODE_SAFE_STOP;
    send_command(c, next, 0);
    send_status(c, next);
    return tx_end(c);
}
