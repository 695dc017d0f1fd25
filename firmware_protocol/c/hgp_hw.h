/* The hardware interface the device core needs: what a real drive implements (and the
 * simulated amplifier fakes with the Python plant, hil/sim/c_amplifier.py).
 *
 * Every callback gets the drive's own ctx pointer. The core calls them only from inside
 * hgp_device_* calls, from one thread of execution; none may block. */
#ifndef HGP_HW_H
#define HGP_HW_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* One measurement, latched together (doc: "encoder, current and device_time_us latched
 * together"). */
typedef struct hgp_sample {
    int32_t encoder_count;   /* motor encoder, 32-bit multi-turn count, zero at power-up */
    int32_t torque_meas_raw; /* measured motor torque (current x kt) in 1e-4 N m */
    uint32_t time_us;        /* device clock at the sample instant (free-running, wraps) */
    uint8_t encoder_fault;   /* 1: the encoder interface reports signal loss / a frozen count */
} hgp_sample_t;

typedef struct hgp_hw {
    void *ctx;
    /* Free-running microsecond clock (wraps at 2^32): watchdog and heartbeat timing. */
    uint32_t (*now_us)(void *ctx);
    /* Latch encoder, current and time (and the encoder's health) into *out. */
    void (*read_sample)(void *ctx, hgp_sample_t *out);
    /* Set the current loop's torque reference, motor side, in 1e-6 N m. 0 removes torque;
     * the core calls it with 0 on every way out of ENABLED. */
    void (*apply_torque)(void *ctx, int32_t torque_raw_unm);
    /* Transmit one frame of this device (the core's node id): on CAN as id
     * hgp_can_id(type, node), on a UART through hgp_serial_frame(). */
    void (*send_frame)(void *ctx, unsigned type, const uint8_t *payload, size_t len);
} hgp_hw_t;

#ifdef __cplusplus
}
#endif
#endif /* HGP_HW_H */
