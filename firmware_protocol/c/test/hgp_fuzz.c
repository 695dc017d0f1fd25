/* Fuzz harness of the C decoders (firmware_protocol/cfuzz.py drives it).
 *
 * stdin, records:  'C' id:u16le ext:u8 len:u8 data[len]    one CAN frame
 *                  'S' len:u16le bytes[len]                 one serial byte stream
 * stdout, per record:
 *   C: one byte, the verdict: 0 accepted, else -(HGP_ERR_*) (the FrameError reason)
 *   S: n:u8 then n x (type:u8 node:u8 len:u8 payload[len]), then for reasons 1..9 the
 *      rejected count:u32le, then idle_delimiters:u32le, resynced:u32le
 * Every CAN frame and stream also goes to one device instance on a fake drive, so the
 * device logic runs on garbage too (under the sanitizers: no report allowed). */
#include <stdio.h>
#include <string.h>

#include "hgp_device.h"

static uint32_t fake_time;
static int32_t fake_torque;
static unsigned long sent;

static uint32_t now_us(void *ctx) { (void)ctx; return fake_time; }
static void read_sample(void *ctx, hgp_sample_t *s)
{
    (void)ctx;
    s->encoder_count = (int32_t)(fake_time % 40000u) - 20000;
    s->torque_meas_raw = fake_torque / 100;
    s->time_us = fake_time;
    s->encoder_fault = (uint8_t)((fake_time >> 20) & 1u);
}
static void apply_torque(void *ctx, int32_t raw) { (void)ctx; fake_torque = raw; }
static void send_frame(void *ctx, unsigned type, const uint8_t *p, size_t len)
{
    uint8_t buf[32];
    (void)ctx;
    if (hgp_serial_frame(type, 1, p, len, buf) > 0) sent++;
}

static void put32(uint32_t v)
{
    uint8_t b[4];
    b[0] = (uint8_t)v; b[1] = (uint8_t)(v >> 8); b[2] = (uint8_t)(v >> 16); b[3] = (uint8_t)(v >> 24);
    fwrite(b, 1, 4, stdout);
}

int main(void)
{
    static uint8_t data[65536];
    static hgp_serial_msg_t msgs[65536 / 6 + 2];
    hgp_device_t dev;
    hgp_hw_t hw;
    int kind;
    unsigned long records = 0;
    hw.ctx = 0; hw.now_us = now_us; hw.read_sample = read_sample;
    hw.apply_torque = apply_torque; hw.send_frame = send_frame;
    hgp_device_init(&dev, &hw, 1);
    hgp_device_start(&dev, 0);
    while ((kind = getchar()) != EOF) {
        uint8_t h[4];
        fake_time += 137u;
        if (kind == 'C') {
            unsigned id, t, node, len;
            int r;
            int64_t raws[HGP_MAX_FIELDS];
            if (fread(h, 1, 4, stdin) != 4) return 2;
            id = (unsigned)(h[0] | (h[1] << 8));
            len = h[3];
            if (len > 64 || fread(data, 1, len, stdin) != len) return 2;
            r = hgp_can_parse_id(id, h[2], &t, &node);
            if (r == HGP_OK) r = hgp_decode_raw(t, data, len, raws);
            putchar((uint8_t)(-r));
            hgp_device_on_can(&dev, id, h[2], data, len);
        } else if (kind == 'S') {
            hgp_deframer_t d;
            size_t n, i, len;
            if (fread(h, 1, 2, stdin) != 2) return 2;
            len = (size_t)(h[0] | (h[1] << 8));
            if (fread(data, 1, len, stdin) != len) return 2;
            hgp_deframer_init(&d);
            n = hgp_deframer_feed(&d, data, len, msgs, sizeof msgs / sizeof msgs[0]);
            putchar((int)n);
            for (i = 0; i < n; i++) {
                putchar(msgs[i].type);
                putchar(msgs[i].node_id);
                putchar(msgs[i].len);
                fwrite(msgs[i].payload, 1, msgs[i].len, stdout);
            }
            for (i = 1; i <= HGP_N_REASONS; i++) put32(d.rejected[i]);
            put32(d.idle_delimiters);
            put32(d.resynced);
            hgp_device_on_serial_bytes(&dev, data, len);
        } else {
            return 2;
        }
        hgp_device_poll(&dev);
        if ((records++ & 1023u) == 0) hgp_device_tick(&dev);
        fflush(stdout); /* the driver reads each batch's verdicts before sending more */
    }
    fflush(stdout);
    fprintf(stderr, "records %lu device rx %lu errors %lu sent %lu\n", records,
            (unsigned long)dev.rx_frames, (unsigned long)dev.rx_errors, sent);
    return 0;
}
