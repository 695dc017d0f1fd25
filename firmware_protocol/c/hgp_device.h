/* The amplifier's side of the protocol (docs/protocol.md): state machine, command
 * watchdog, torque and position limits, parameters, heartbeat, faults, broadcast
 * QUICK_STOP. Portable C99, integers only, no allocation, no OS calls: the drive gives
 * it a hgp_hw_t (hgp_hw.h) and calls
 *
 *   hgp_device_init(&dev, &hw, node_id);       once at power-up, then hgp_device_set_param
 *                                              (factory = 1) for identity and defaults
 *   hgp_device_start(&dev, 0);                 sends IDENTITY, starts the heartbeat
 *   hgp_device_on_can(&dev, id, ext, data, n); for every received CAN frame, or
 *   hgp_device_on_serial_bytes(&dev, p, n);    for every received UART chunk
 *   hgp_device_tick(&dev);                     once per current-loop period (limits)
 *   hgp_device_poll(&dev);                     at least every 100 us (watchdog, heartbeat)
 *   hgp_device_hw_fault(&dev, code, detail);   when the power stage reports a fault
 */
#ifndef HGP_DEVICE_H
#define HGP_DEVICE_H

#include "hgp_codec.h"
#include "hgp_frames.h"
#include "hgp_hw.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Encoder fault: the encoder reports a fault while more than this torque is commanded ... */
#define HGP_ENCODER_FAULT_TORQUE_RAW 10000 /* 1e-6 N m: 10 mN m */
/* ... for this long (device time). */
#define HGP_ENCODER_FAULT_AFTER_US 20000u

typedef struct hgp_device {
    hgp_hw_t hw;
    int32_t params[HGP_N_PARAMS]; /* raw values, hgp_params[] order */
    uint8_t node_id;
    uint8_t state, fault_code, warning_code;
    uint8_t quick_stopped, stale_command, not_enabled_reported;
    uint8_t link_up, silent_until_rx, heartbeat_due;
    uint8_t last_seq;
    uint16_t fresh_since_telemetry;
    int32_t torque_ref_raw; /* applied while ENABLED, 1e-6 N m */
    uint32_t last_cmd_us, next_heartbeat_us;
    uint32_t last_check_us, frozen_us;
    uint32_t uptime_last_us;
    uint64_t uptime_us;
    uint32_t rx_frames, rx_errors, tx_frames, watchdog_trips, foreign_frames;
    hgp_deframer_t deframer;
} hgp_device_t;

void hgp_device_init(hgp_device_t *d, const hgp_hw_t *hw, uint8_t node_id);
/* factory = 1 writes read-only values too (identity, boot-time configuration). Returns
 * an HGP_RESULT_* code. */
int hgp_device_set_param(hgp_device_t *d, unsigned id, int32_t value, int factory);
int32_t hgp_device_get_param(const hgp_device_t *d, unsigned id);
/* silent_until_rx = 1: no IDENTITY at boot and no heartbeat until the host has spoken
 * (the simulated amplifier on a pseudo-terminal nobody may be reading). */
void hgp_device_start(hgp_device_t *d, int silent_until_rx);
void hgp_device_on_can(hgp_device_t *d, uint32_t can_id, int is_extended, const uint8_t *data,
                       size_t len);
void hgp_device_on_serial_bytes(hgp_device_t *d, const uint8_t *data, size_t len);
/* One frame already split from its link (type, node id, payload). */
void hgp_device_on_message(hgp_device_t *d, unsigned type, unsigned node_id,
                           const uint8_t *payload, size_t len);
void hgp_device_tick(hgp_device_t *d);
void hgp_device_poll(hgp_device_t *d);
void hgp_device_hw_fault(hgp_device_t *d, unsigned code, int32_t detail);
/* Microseconds until hgp_device_poll has work (watchdog expiry, heartbeat); 0 = now. */
uint32_t hgp_device_us_to_deadline(const hgp_device_t *d);
/* Torque off (power-down, link loss): DISABLED if ENABLED. */
void hgp_device_shutdown(hgp_device_t *d);
uint8_t hgp_device_status_bits(const hgp_device_t *d);
size_t hgp_device_size(void);

/* Read-only view for harnesses (Python ctypes) without mirroring the struct layout. */
enum hgp_info {
    HGP_INFO_STATE, HGP_INFO_FAULT_CODE, HGP_INFO_WARNING_CODE, HGP_INFO_QUICK_STOPPED,
    HGP_INFO_STALE_COMMAND, HGP_INFO_LAST_SEQ, HGP_INFO_TORQUE_REF_RAW, HGP_INFO_RX_FRAMES,
    HGP_INFO_RX_ERRORS, HGP_INFO_TX_FRAMES, HGP_INFO_WATCHDOG_TRIPS, HGP_INFO_STATUS,
    HGP_INFO_FOREIGN_FRAMES, HGP_INFO_SERIAL_FRAMES_OK, HGP_INFO_SERIAL_REJECTED
};
int64_t hgp_device_info(const hgp_device_t *d, int what);

#ifdef __cplusplus
}
#endif
#endif /* HGP_DEVICE_H */
