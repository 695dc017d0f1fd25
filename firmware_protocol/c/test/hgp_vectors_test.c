/* Golden-vector test of the C codec (tests/test_firmware_c.py feeds it golden.json as lines).
 *
 *   A  name type node canid payload serial n raw...   accepted frame: decode, re-encode, frame
 *   RS name serial reason                             serial bytes to reject with reason
 *   RC name canid payload reason                      CAN frame to reject with reason
 *
 * Payload "-" is empty. Prints "ok name [raws...]" or "FAIL name: why" per line, and a
 * last line "summary ok=N fail=M". Exit status 1 if any failed. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "hgp_device.h"

static size_t unhex(const char *s, uint8_t *out, size_t cap)
{
    size_t n = 0;
    if (strcmp(s, "-") == 0) return 0;
    while (s[0] && s[1] && n < cap) {
        unsigned v;
        if (sscanf(s, "%2x", &v) != 1) break;
        out[n++] = (uint8_t)v;
        s += 2;
    }
    return n;
}

static int fails = 0, oks = 0;

static void fail(const char *name, const char *why)
{
    printf("FAIL %s: %s\n", name, why);
    fails++;
}

static void accept_case(char *rest)
{
    char name[96], payload_hex[64], serial_hex[96];
    unsigned type, node, canid, t2, n2;
    int n, i, off = 0, len;
    int64_t want[HGP_MAX_FIELDS], got[HGP_MAX_FIELDS];
    uint8_t payload[16], enc[16], serial[64], frame[64];
    size_t plen, slen;
    hgp_deframer_t d;
    hgp_serial_msg_t m;
    int found = 0;
    if (sscanf(rest, "%95s %u %u %x %63s %95s %d%n", name, &type, &node, &canid, payload_hex,
               serial_hex, &n, &off) != 7 || n > HGP_MAX_FIELDS) {
        fail("?", "bad input line");
        return;
    }
    rest += off;
    for (i = 0; i < n; i++) {
        long long v;
        if (sscanf(rest, " %lld%n", &v, &off) != 1) { fail(name, "bad raws"); return; }
        want[i] = v;
        rest += off;
    }
    plen = unhex(payload_hex, payload, sizeof payload);
    slen = unhex(serial_hex, serial, sizeof serial);
    if (hgp_can_id(type, node) != canid) { fail(name, "CAN id differs"); return; }
    if (hgp_can_parse_id(canid, 0, &t2, &n2) != HGP_OK || t2 != type || n2 != node) {
        fail(name, "CAN id not parsed back"); return;
    }
    if (hgp_msg_info[type].n_fields != n) { fail(name, "field count differs"); return; }
    if (hgp_decode_raw(type, payload, plen, got) != HGP_OK) { fail(name, "decode refused"); return; }
    for (i = 0; i < n; i++)
        if (got[i] != want[i]) { fail(name, "decoded raw value differs"); return; }
    len = hgp_encode_raw(type, got, enc);
    if (len != (int)plen || memcmp(enc, payload, plen) != 0) { fail(name, "re-encoded bytes differ"); return; }
    len = hgp_serial_frame(type, node, enc, plen, frame);
    if (len != (int)slen || memcmp(frame, serial, slen) != 0) { fail(name, "serial frame differs"); return; }
    hgp_deframer_init(&d);
    for (i = 0; i < (int)slen; i++)
        if (hgp_deframer_byte(&d, serial[i], &m)) found++;
    if (found != 1 || m.type != type || m.node_id != node || m.len != plen ||
        memcmp(m.payload, payload, plen) != 0) {
        fail(name, "deframer did not give the frame back"); return;
    }
    printf("ok %s", name);
    for (i = 0; i < n; i++) printf(" %lld", (long long)got[i]);
    printf("\n");
    oks++;
}

static void reject_serial(char *rest)
{
    char name[96], hex[96], reason[32];
    uint8_t bytes[64], payload[16];
    size_t n, i, plen;
    unsigned t, node;
    int r, frames = 0;
    hgp_deframer_t d;
    hgp_serial_msg_t m;
    if (sscanf(rest, "%95s %95s %31s", name, hex, reason) != 3) { fail("?", "bad input line"); return; }
    n = unhex(hex, bytes, sizeof bytes);
    /* the frame alone (without its delimiter) ... */
    r = hgp_serial_parse(bytes, n - 1, &t, &node, payload, &plen);
    if (strcmp(hgp_reason_name(r), reason) != 0) { fail(name, hgp_reason_name(r)); return; }
    /* ... and as a stream: nothing found, one rejection under that reason */
    hgp_deframer_init(&d);
    for (i = 0; i < n; i++) frames += hgp_deframer_byte(&d, bytes[i], &m);
    if (frames != 0 || d.rejected[-r] != 1) { fail(name, "deframer disagrees"); return; }
    printf("ok %s %s\n", name, hgp_reason_name(r));
    oks++;
}

static void reject_can(char *rest)
{
    char name[96], hex[64], reason[32];
    unsigned canid, t, node;
    uint8_t payload[16];
    int64_t raws[HGP_MAX_FIELDS];
    size_t n;
    int r;
    if (sscanf(rest, "%95s %x %63s %31s", name, &canid, hex, reason) != 4) { fail("?", "bad input line"); return; }
    n = unhex(hex, payload, sizeof payload);
    r = hgp_can_parse_id(canid, 0, &t, &node);
    if (r == HGP_OK) r = hgp_decode_raw(t, payload, n, raws);
    if (strcmp(hgp_reason_name(r), reason) != 0) { fail(name, hgp_reason_name(r)); return; }
    printf("ok %s %s\n", name, hgp_reason_name(r));
    oks++;
}

int main(void)
{
    char line[1024];
    while (fgets(line, sizeof line, stdin)) {
        if (strncmp(line, "A ", 2) == 0) accept_case(line + 2);
        else if (strncmp(line, "RS ", 3) == 0) reject_serial(line + 3);
        else if (strncmp(line, "RC ", 3) == 0) reject_can(line + 3);
    }
    printf("summary ok=%d fail=%d\n", oks, fails);
    return fails ? 1 : 0;
}
