/* Device logic; see hgp_device.h and docs/protocol.md (State machine, Timing rules). */
#include "hgp_device.h"

#define SEQ_HALF 128u

static int param_index(unsigned id)
{
    int i;
    for (i = 0; i < HGP_N_PARAMS; i++)
        if (hgp_params[i].id == id) return i;
    return -1;
}

static int32_t P(const hgp_device_t *d, unsigned id) { return d->params[param_index(id)]; }

static int time_reached(uint32_t now, uint32_t deadline) { return (int32_t)(now - deadline) >= 0; }

static void sample(hgp_device_t *d, hgp_sample_t *s)
{
    d->hw.read_sample(d->hw.ctx, s);
    /* uptime in the sample clock, unwrapped (it is read at least every heartbeat) */
    d->uptime_us += (uint32_t)(s->time_us - d->uptime_last_us);
    d->uptime_last_us = s->time_us;
}

static void emit(hgp_device_t *d, unsigned type, const uint8_t *payload, int len)
{
    if (len < 0) return; /* cannot happen: every value is in range by construction */
    d->hw.send_frame(d->hw.ctx, type, payload, (size_t)len);
    d->tx_frames++;
}

/* FAULT_REPORT stamped with the device time of detection (time_us). */
static void report(hgp_device_t *d, unsigned code, int32_t detail, uint32_t time_us)
{
    hgp_fault_report_t m = {0}; /* fields a later version adds go out as 0 */
    uint8_t buf[HGP_FAULT_REPORT_SIZE];
    m.fault_code = (uint8_t)code;
    m.state = d->state;
    m.device_time_us = (uint16_t)time_us;
    m.detail = detail;
    emit(d, HGP_MSG_FAULT_REPORT, buf, hgp_encode_fault_report(&m, buf));
}

static void set_torque(hgp_device_t *d, int32_t raw)
{
    d->torque_ref_raw = raw;
    d->hw.apply_torque(d->hw.ctx, raw);
}

/* Latching fault: torque off at once, FAULT, one FAULT_REPORT, a heartbeat soon. */
static void fault(hgp_device_t *d, unsigned code, int32_t detail)
{
    hgp_sample_t s;
    sample(d, &s); /* the instant of detection, before the torque goes */
    set_torque(d, 0);
    if (d->state == HGP_STATE_FAULT) return;
    d->state = HGP_STATE_FAULT;
    d->fault_code = (uint8_t)code;
    d->not_enabled_reported = 0;
    d->heartbeat_due = 1; /* "within 10 ms of any state change" */
    report(d, code, detail, s.time_us);
}

static void warn(hgp_device_t *d, unsigned code, int32_t detail)
{
    hgp_sample_t s;
    sample(d, &s);
    d->warning_code = (uint8_t)code;
    report(d, code, detail, s.time_us);
}

uint8_t hgp_device_status_bits(const hgp_device_t *d)
{
    uint8_t s = 0;
    if (d->state == HGP_STATE_ENABLED) s |= HGP_STATUS_ENABLED;
    else if (d->state == HGP_STATE_FAULT) s |= HGP_STATUS_FAULT;
    if (d->stale_command) s |= HGP_STATUS_STALE_COMMAND;
    if (d->quick_stopped) s |= HGP_STATUS_QUICK_STOPPED;
    if (d->warning_code != HGP_FAULT_NONE) s |= HGP_STATUS_WARNING;
    return s;
}

static void send_heartbeat(hgp_device_t *d)
{
    hgp_heartbeat_t m = {0}; /* fields a later version adds go out as 0 */
    hgp_sample_t s;
    uint8_t buf[HGP_HEARTBEAT_SIZE];
    sample(d, &s);
    m.state = d->state;
    m.fault_code = d->state == HGP_STATE_FAULT ? d->fault_code : d->warning_code;
    m.status = hgp_device_status_bits(d);
    m.rx_error_count = (uint8_t)(d->rx_errors > 255u ? 255u : d->rx_errors);
    m.uptime_ms = (uint32_t)(d->uptime_us / 1000u);
    emit(d, HGP_MSG_HEARTBEAT, buf, hgp_encode_heartbeat(&m, buf));
    if (d->state != HGP_STATE_FAULT) d->warning_code = HGP_FAULT_NONE;
    d->heartbeat_due = 0;
}

static void schedule_heartbeat(hgp_device_t *d, uint32_t now)
{
    int32_t ms = P(d, HGP_PARAM_HEARTBEAT_PERIOD_MS);
    d->next_heartbeat_us = now + (uint32_t)ms * 1000u;
}

static void send_telemetry(hgp_device_t *d)
{
    hgp_telemetry_t m = {0}; /* fields a later version adds go out as 0 */
    hgp_sample_t s;
    uint8_t buf[HGP_TELEMETRY_SIZE];
    int32_t tq;
    sample(d, &s); /* first: a fault the sample reveals shows in this frame's status */
    tq = s.torque_meas_raw;
    /* saturate symmetrically at the telemetry range (+-6.5535 N m) */
    if (tq > HGP_TELEMETRY_TORQUE_MEAS_NM_RAW_MAX) tq = HGP_TELEMETRY_TORQUE_MEAS_NM_RAW_MAX;
    if (tq < -HGP_TELEMETRY_TORQUE_MEAS_NM_RAW_MAX) tq = -HGP_TELEMETRY_TORQUE_MEAS_NM_RAW_MAX;
    m.encoder_count = (uint16_t)(uint32_t)s.encoder_count;
    m.torque_meas_nm_raw = tq;
    m.status = hgp_device_status_bits(d);
    m.seq_echo = d->last_seq;
    m.device_time_us = (uint16_t)s.time_us;
    emit(d, HGP_MSG_TELEMETRY, buf, hgp_encode_telemetry(&m, buf));
}

/* Position limit and encoder health; after every control period while ENABLED. */
static void check_limits(hgp_device_t *d)
{
    hgp_sample_t s;
    int32_t tq;
    sample(d, &s);
    if (d->state != HGP_STATE_ENABLED) {
        d->last_check_us = s.time_us;
        return;
    }
    tq = d->torque_ref_raw < 0 ? -d->torque_ref_raw : d->torque_ref_raw;
    if (s.encoder_count < P(d, HGP_PARAM_POSITION_LIMIT_MIN_COUNTS) ||
        s.encoder_count > P(d, HGP_PARAM_POSITION_LIMIT_MAX_COUNTS)) {
        fault(d, HGP_FAULT_POSITION_LIMIT, s.encoder_count);
    } else if (s.encoder_fault && tq > HGP_ENCODER_FAULT_TORQUE_RAW) {
        d->frozen_us += (uint32_t)(s.time_us - d->last_check_us);
        if (d->frozen_us >= HGP_ENCODER_FAULT_AFTER_US)
            fault(d, HGP_FAULT_ENCODER_FAULT, (int32_t)((d->frozen_us + 500u) / 1000u));
    } else {
        d->frozen_us = 0;
    }
    d->last_check_us = s.time_us;
}

static void on_command(hgp_device_t *d, const uint8_t *p, size_t len, uint32_t now)
{
    hgp_command_t c;
    int r = hgp_decode_command(p, len, &c);
    int telemetry;
    uint8_t ahead;
    if (r != HGP_OK) {
        d->rx_errors++;
        warn(d, HGP_FAULT_PROTOCOL_ERROR, (int32_t)d->rx_errors);
        return;
    }
    d->rx_frames++;
    ahead = (uint8_t)(c.seq - d->last_seq);
    telemetry = (c.flags & HGP_FLAG_TELEMETRY_REQUEST) != 0;
    if (!(ahead > 0 && ahead < SEQ_HALF)) {
        d->stale_command = 1; /* ignored: previous torque held, watchdog not re-armed */
    } else {
        int32_t div = P(d, HGP_PARAM_TELEMETRY_DIVIDER);
        d->stale_command = 0;
        if (d->state != HGP_STATE_ENABLED) {
            if (!d->not_enabled_reported) {
                d->not_enabled_reported = 1;
                warn(d, HGP_FAULT_COMMAND_NOT_ENABLED, d->state);
            }
        } else {
            int32_t mag = c.torque_ref_nm_raw < 0 ? -c.torque_ref_nm_raw : c.torque_ref_nm_raw;
            d->last_seq = c.seq;
            d->last_cmd_us = now;
            if (mag > P(d, HGP_PARAM_TORQUE_LIMIT_NM)) {
                fault(d, HGP_FAULT_TORQUE_LIMIT, c.torque_ref_nm_raw); /* no clamping */
            } else {
                set_torque(d, c.torque_ref_nm_raw);
                check_limits(d);
            }
        }
        d->fresh_since_telemetry++;
        if (div && d->fresh_since_telemetry >= div) telemetry = 1;
    }
    if (telemetry) {
        d->fresh_since_telemetry = 0;
        send_telemetry(d);
    }
}

static int fault_cleared(hgp_device_t *d)
{
    hgp_sample_t s;
    sample(d, &s);
    if (d->fault_code == HGP_FAULT_POSITION_LIMIT)
        return s.encoder_count >= P(d, HGP_PARAM_POSITION_LIMIT_MIN_COUNTS) &&
               s.encoder_count <= P(d, HGP_PARAM_POSITION_LIMIT_MAX_COUNTS);
    if (d->fault_code == HGP_FAULT_ENCODER_FAULT) return !s.encoder_fault;
    return 1;
}

static void on_state_control(hgp_device_t *d, const uint8_t *p, size_t len, uint32_t now)
{
    hgp_state_control_t m;
    int r = hgp_decode_state_control(p, len, &m);
    uint8_t before = d->state, after = d->state;
    if (r != HGP_OK) {
        d->rx_errors++;
        warn(d, HGP_FAULT_PROTOCOL_ERROR, (int32_t)d->rx_errors);
        return;
    }
    d->rx_frames++;
    /* the table of firmware_protocol/state_machine.py */
    switch (m.command) {
    case HGP_CMD_ENABLE:
        if (before == HGP_STATE_DISABLED) after = HGP_STATE_ENABLED;
        break;
    case HGP_CMD_DISABLE:
    case HGP_CMD_QUICK_STOP:
        if (before == HGP_STATE_ENABLED) after = HGP_STATE_DISABLED;
        break;
    case HGP_CMD_FAULT_RESET:
        if (before == HGP_STATE_FAULT && fault_cleared(d)) after = HGP_STATE_DISABLED;
        break;
    default:
        break;
    }
    if (m.command == HGP_CMD_QUICK_STOP) d->quick_stopped = 1;
    if (after == HGP_STATE_ENABLED && before != HGP_STATE_ENABLED) {
        hgp_sample_t s;
        d->state = HGP_STATE_ENABLED;
        d->quick_stopped = 0;
        d->not_enabled_reported = 0;
        d->frozen_us = 0;
        set_torque(d, 0);
        sample(d, &s);
        d->last_check_us = s.time_us;
        d->last_cmd_us = now; /* the host gets one watchdog timeout to start */
    } else if (after == HGP_STATE_DISABLED && before != HGP_STATE_DISABLED) {
        d->state = HGP_STATE_DISABLED;
        set_torque(d, 0);
        d->not_enabled_reported = 0;
        d->fault_code = HGP_FAULT_NONE;
    }
    send_heartbeat(d);
    schedule_heartbeat(d, now);
}

static void param_reply(hgp_device_t *d, unsigned id, unsigned result, int32_t value)
{
    hgp_param_response_t m = {0}; /* fields a later version adds go out as 0 */
    uint8_t buf[HGP_PARAM_RESPONSE_SIZE];
    m.param_id = (uint8_t)id;
    m.result = (uint8_t)result;
    m.value = value;
    emit(d, HGP_MSG_PARAM_RESPONSE, buf, hgp_encode_param_response(&m, buf));
}

static void on_param_read(hgp_device_t *d, const uint8_t *p, size_t len)
{
    hgp_param_read_t m;
    int i;
    if (hgp_decode_param_read(p, len, &m) != HGP_OK) {
        d->rx_errors++;
        warn(d, HGP_FAULT_PROTOCOL_ERROR, (int32_t)d->rx_errors);
        return;
    }
    d->rx_frames++;
    i = param_index(m.param_id);
    if (i < 0) param_reply(d, m.param_id, HGP_RESULT_UNKNOWN_PARAM, 0);
    else param_reply(d, m.param_id, HGP_RESULT_OK, d->params[i]);
}

static void on_param_write(hgp_device_t *d, const uint8_t *p, size_t len)
{
    hgp_param_write_t m;
    int i;
    /* HGP_ERR_RANGE: well formed, but the value is outside the parameter's range (the
     * decoder checked it and kept param_id): answered OUT_OF_RANGE below */
    int r = hgp_decode_param_write(p, len, &m);
    if (r != HGP_OK && r != HGP_ERR_RANGE) {
        d->rx_errors++;
        warn(d, HGP_FAULT_PROTOCOL_ERROR, (int32_t)d->rx_errors);
        return;
    }
    d->rx_frames++;
    i = param_index(m.param_id);
    if (i < 0) {
        param_reply(d, m.param_id, HGP_RESULT_UNKNOWN_PARAM, m.value);
        return;
    }
    if (hgp_params[i].read_only) {
        param_reply(d, m.param_id, HGP_RESULT_READ_ONLY, d->params[i]);
    } else if (d->state == HGP_STATE_ENABLED) {
        param_reply(d, m.param_id, HGP_RESULT_NOT_WHILE_ENABLED, d->params[i]);
    } else if (r == HGP_ERR_RANGE) {
        param_reply(d, m.param_id, HGP_RESULT_OUT_OF_RANGE, d->params[i]);
    } else {
        d->params[i] = m.value;
        param_reply(d, m.param_id, HGP_RESULT_OK, m.value);
    }
}

static void send_identity(hgp_device_t *d)
{
    hgp_identity_t m = {0}; /* fields a later version adds go out as 0 */
    uint8_t buf[HGP_IDENTITY_SIZE];
    int32_t proto = P(d, HGP_PARAM_PROTOCOL_VERSION), fw = P(d, HGP_PARAM_FIRMWARE_VERSION);
    m.protocol_major = (uint8_t)(proto >> 8);
    m.protocol_minor = (uint8_t)proto;
    m.vendor_id = (uint16_t)P(d, HGP_PARAM_VENDOR_ID);
    m.product_id = (uint16_t)P(d, HGP_PARAM_PRODUCT_ID);
    m.firmware_major = (uint8_t)(fw >> 8);
    m.firmware_minor = (uint8_t)fw;
    emit(d, HGP_MSG_IDENTITY, buf, hgp_encode_identity(&m, buf));
}

static void on_identity_request(hgp_device_t *d, const uint8_t *p, size_t len)
{
    hgp_identity_request_t m;
    if (hgp_decode_identity_request(p, len, &m) != HGP_OK) {
        d->rx_errors++;
        warn(d, HGP_FAULT_PROTOCOL_ERROR, (int32_t)d->rx_errors);
        return;
    }
    d->rx_frames++;
    send_identity(d);
}

void hgp_device_on_message(hgp_device_t *d, unsigned type, unsigned node_id,
                           const uint8_t *payload, size_t len)
{
    uint32_t now;
    if (node_id != d->node_id && !(node_id == 0 && type <= HGP_FUNCTION_CODE_MAX &&
                                   hgp_msg_info[type].broadcast_ok)) {
        d->foreign_frames++; /* another node's traffic */
        return;
    }
    now = d->hw.now_us(d->hw.ctx);
    if (!d->link_up) {
        d->link_up = 1; /* the host has spoken: heartbeats from now on, the first at once */
        d->next_heartbeat_us = now;
    }
    if (type > HGP_FUNCTION_CODE_MAX || hgp_msg_info[type].size < 0 || hgp_msg_info[type].to_host) {
        /* a device->host message addressed to this node: not something a host sends */
        d->rx_errors++;
        warn(d, HGP_FAULT_PROTOCOL_ERROR, (int32_t)d->rx_errors);
        return;
    }
    switch (type) {
    case HGP_MSG_COMMAND: on_command(d, payload, len, now); break;
    case HGP_MSG_STATE_CONTROL: on_state_control(d, payload, len, now); break;
    case HGP_MSG_PARAM_READ: on_param_read(d, payload, len); break;
    case HGP_MSG_PARAM_WRITE: on_param_write(d, payload, len); break;
    case HGP_MSG_IDENTITY_REQUEST: on_identity_request(d, payload, len); break;
    default: break;
    }
}

void hgp_device_on_can(hgp_device_t *d, uint32_t can_id, int is_extended, const uint8_t *data,
                       size_t len)
{
    unsigned type, node;
    if (hgp_can_parse_id(can_id, is_extended, &type, &node) != HGP_OK) {
        d->foreign_frames++; /* not this protocol's id: someone else's frame */
        return;
    }
    hgp_device_on_message(d, type, node, data, len);
}

void hgp_device_on_serial_bytes(hgp_device_t *d, const uint8_t *data, size_t len)
{
    hgp_serial_msg_t m;
    size_t i;
    for (i = 0; i < len; i++)
        if (hgp_deframer_byte(&d->deframer, data[i], &m))
            hgp_device_on_message(d, m.type, m.node_id, m.payload, m.len);
}

void hgp_device_tick(hgp_device_t *d) { check_limits(d); }

void hgp_device_poll(hgp_device_t *d)
{
    uint32_t now = d->hw.now_us(d->hw.ctx);
    if (d->state == HGP_STATE_ENABLED) {
        uint32_t since = now - d->last_cmd_us;
        if (since > (uint32_t)P(d, HGP_PARAM_WATCHDOG_TIMEOUT_US)) {
            d->watchdog_trips++;
            fault(d, HGP_FAULT_WATCHDOG_TIMEOUT, (int32_t)since);
        }
    }
    if (d->link_up && P(d, HGP_PARAM_HEARTBEAT_PERIOD_MS) > 0 &&
        (d->heartbeat_due || time_reached(now, d->next_heartbeat_us))) {
        send_heartbeat(d);
        schedule_heartbeat(d, now);
    }
}

uint32_t hgp_device_us_to_deadline(const hgp_device_t *d)
{
    uint32_t now = d->hw.now_us(d->hw.ctx), best = 50000u, left;
    if (d->link_up && P(d, HGP_PARAM_HEARTBEAT_PERIOD_MS) > 0) {
        if (d->heartbeat_due || time_reached(now, d->next_heartbeat_us)) return 0;
        left = d->next_heartbeat_us - now;
        if (left < best) best = left;
    }
    if (d->state == HGP_STATE_ENABLED) {
        uint32_t expiry = d->last_cmd_us + (uint32_t)P(d, HGP_PARAM_WATCHDOG_TIMEOUT_US);
        if (time_reached(now, expiry)) return 0;
        left = expiry - now;
        if (left < best) best = left;
    }
    return best;
}

void hgp_device_hw_fault(hgp_device_t *d, unsigned code, int32_t detail)
{
    if (HGP_FAULT_IS_LATCHING(code)) fault(d, code, detail);
    else warn(d, code, detail);
}

void hgp_device_shutdown(hgp_device_t *d)
{
    if (d->state == HGP_STATE_ENABLED) d->state = HGP_STATE_DISABLED;
    set_torque(d, 0);
}

int hgp_device_set_param(hgp_device_t *d, unsigned id, int32_t value, int factory)
{
    int i = param_index(id);
    if (i < 0) return HGP_RESULT_UNKNOWN_PARAM;
    if (hgp_params[i].read_only && !factory) return HGP_RESULT_READ_ONLY;
    if (value < hgp_params[i].lo || value > hgp_params[i].hi) return HGP_RESULT_OUT_OF_RANGE;
    d->params[i] = value;
    return HGP_RESULT_OK;
}

int32_t hgp_device_get_param(const hgp_device_t *d, unsigned id)
{
    int i = param_index(id);
    return i < 0 ? 0 : d->params[i];
}

void hgp_device_init(hgp_device_t *d, const hgp_hw_t *hw, uint8_t node_id)
{
    int i;
    hgp_sample_t s;
    d->hw = *hw;
    for (i = 0; i < HGP_N_PARAMS; i++) d->params[i] = hgp_params[i].dflt;
    d->node_id = node_id;
    d->state = HGP_STATE_DISABLED;
    d->fault_code = d->warning_code = HGP_FAULT_NONE;
    d->quick_stopped = d->stale_command = d->not_enabled_reported = 0;
    d->link_up = d->silent_until_rx = d->heartbeat_due = 0;
    d->last_seq = 0;
    d->fresh_since_telemetry = 0;
    d->torque_ref_raw = 0;
    d->rx_frames = d->rx_errors = d->tx_frames = d->watchdog_trips = d->foreign_frames = 0;
    d->frozen_us = 0;
    d->uptime_us = 0;
    hgp_deframer_init(&d->deframer);
    d->hw.apply_torque(d->hw.ctx, 0);
    d->hw.read_sample(d->hw.ctx, &s);
    d->uptime_last_us = d->last_check_us = s.time_us;
    d->last_cmd_us = d->next_heartbeat_us = d->hw.now_us(d->hw.ctx);
}

void hgp_device_start(hgp_device_t *d, int silent_until_rx)
{
    d->silent_until_rx = (uint8_t)(silent_until_rx != 0);
    if (!d->silent_until_rx) {
        d->link_up = 1; /* heartbeats from boot */
        d->next_heartbeat_us = d->hw.now_us(d->hw.ctx);
        send_identity(d); /* "once at boot" */
    }
}

size_t hgp_device_size(void) { return sizeof(hgp_device_t); }

int64_t hgp_device_info(const hgp_device_t *d, int what)
{
    uint32_t rej = 0;
    int i;
    switch (what) {
    case HGP_INFO_STATE: return d->state;
    case HGP_INFO_FAULT_CODE: return d->fault_code;
    case HGP_INFO_WARNING_CODE: return d->warning_code;
    case HGP_INFO_QUICK_STOPPED: return d->quick_stopped;
    case HGP_INFO_STALE_COMMAND: return d->stale_command;
    case HGP_INFO_LAST_SEQ: return d->last_seq;
    case HGP_INFO_TORQUE_REF_RAW: return d->torque_ref_raw;
    case HGP_INFO_RX_FRAMES: return d->rx_frames;
    case HGP_INFO_RX_ERRORS: return d->rx_errors;
    case HGP_INFO_TX_FRAMES: return d->tx_frames;
    case HGP_INFO_WATCHDOG_TRIPS: return d->watchdog_trips;
    case HGP_INFO_STATUS: return hgp_device_status_bits(d);
    case HGP_INFO_FOREIGN_FRAMES: return d->foreign_frames;
    case HGP_INFO_SERIAL_FRAMES_OK: return d->deframer.frames_ok;
    case HGP_INFO_SERIAL_REJECTED:
        for (i = 0; i <= HGP_N_REASONS; i++) rej += d->deframer.rejected[i];
        return rej;
    default: return -1;
    }
}
