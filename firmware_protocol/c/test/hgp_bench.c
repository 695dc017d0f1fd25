#define _POSIX_C_SOURCE 199309L /* clock_gettime in the bench program (the core needs no OS) */
/* Cost of one cyclic exchange in the C core: decode COMMAND, run the logic (freshness,
 * limits, watchdog feed, torque to the current loop, encoder check), encode TELEMETRY
 * (serial path: deframe the command's bytes, frame the telemetry).
 * bench/bench_firmware.py runs it: "hgp_bench N" prints ns per exchange for the CAN path
 * (hgp_device_on_can) and the UART path (bytes in through the deframer, frame out). */
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "hgp_device.h"

static uint32_t t_us;
static int32_t torque;
static volatile uint8_t sink;
static int serial_out;

static uint32_t now_us(void *ctx) { (void)ctx; return t_us; }
static void read_sample(void *ctx, hgp_sample_t *s)
{
    (void)ctx;
    s->encoder_count = 1000 + (int32_t)(t_us & 255u);
    s->torque_meas_raw = torque / 100;
    s->time_us = t_us;
    s->encoder_fault = 0;
}
static void apply_torque(void *ctx, int32_t raw) { (void)ctx; torque = raw; }
static void send_frame(void *ctx, unsigned type, const uint8_t *p, size_t len)
{
    (void)ctx;
    if (serial_out) {
        uint8_t buf[32];
        int n = hgp_serial_frame(type, 1, p, len, buf);
        sink = (uint8_t)(sink + buf[n - 2]);
    } else {
        sink = (uint8_t)(sink + p[len - 1]);
    }
}

static double now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec * 1e9 + ts.tv_nsec;
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

/* ns per exchange of one batch of n */
static double run(long n, int serial)
{
    hgp_device_t d;
    hgp_hw_t hw = {0, now_us, read_sample, apply_torque, send_frame};
    uint8_t en[1] = {HGP_CMD_ENABLE};
    static uint8_t payloads[256][8], frames[256][32];
    static int flens[256];
    hgp_command_t c;
    long i;
    double t0, t1;
    serial_out = serial;
    t_us = 0;
    hgp_device_init(&d, &hw, 1);
    hgp_device_set_param(&d, HGP_PARAM_WATCHDOG_TIMEOUT_US, 1000000, 1);
    hgp_device_on_can(&d, hgp_can_id(HGP_MSG_STATE_CONTROL, 1), 0, en, 1);
    /* the host's frames, built beforehand: only the device's work is timed */
    c.flags = 0;
    for (i = 0; i < 256; i++) {
        c.seq = (uint8_t)i;
        c.torque_ref_nm_raw = (int32_t)(i * 1000) - 128000;
        hgp_encode_command(&c, payloads[i]);
        flens[i] = hgp_serial_frame(HGP_MSG_COMMAND, 1, payloads[i], 8, frames[i]);
    }
    t0 = now_ns();
    for (i = 0; i < n; i++) {
        unsigned q = (unsigned)(i + 1) & 255u;
        t_us += 1000u;
        if (serial)
            hgp_device_on_serial_bytes(&d, frames[q], (size_t)flens[q]);
        else
            hgp_device_on_can(&d, hgp_can_id(HGP_MSG_COMMAND, 1), 0, payloads[q], 8);
    }
    t1 = now_ns();
    if (d.state != HGP_STATE_ENABLED || d.tx_frames < (uint32_t)n) {
        fprintf(stderr, "bench: device left ENABLED or sent too little\n");
        exit(1);
    }
    return (t1 - t0) / (double)n;
}

/* "hgp_bench BATCHES N": BATCHES batches of N exchanges on each path; prints the median
 * and the minimum batch (a shared machine's scheduler only ever adds time). */
int main(int argc, char **argv)
{
    long batches = argc > 1 ? atol(argv[1]) : 300, n = argc > 2 ? atol(argv[2]) : 2000, k;
    double *can = malloc(sizeof(double) * (size_t)batches);
    double *ser = malloc(sizeof(double) * (size_t)batches);
    if (!can || !ser || batches < 1) return 2;
    for (k = 0; k < batches; k++) {
        can[k] = run(n, 0);
        ser[k] = run(n, 1);
    }
    qsort(can, (size_t)batches, sizeof(double), cmp_double);
    qsort(ser, (size_t)batches, sizeof(double), cmp_double);
    printf("can_ns_median %.1f\ncan_ns_min %.1f\nserial_ns_median %.1f\nserial_ns_min %.1f\n"
           "device_bytes %lu\n", can[batches / 2], can[0], ser[batches / 2], ser[0],
           (unsigned long)sizeof(hgp_device_t));
    free(can);
    free(ser);
    return sink == 255 ? 0 : 0;
}
