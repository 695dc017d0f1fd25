/* CAN ids and serial framing; see hgp_frames.h. */
#include "hgp_frames.h"

#define HEADER_BYTES 2
#define CRC_BYTES 2

uint16_t hgp_can_id(unsigned type, unsigned node_id)
{
    return (uint16_t)((type << HGP_NODE_ID_BITS) | (node_id & HGP_NODE_ID_MAX));
}

int hgp_can_parse_id(uint32_t can_id, int is_extended, unsigned *type, unsigned *node_id)
{
    unsigned code, node;
    if (is_extended || can_id > 0x7FFu) return HGP_ERR_UNKNOWN_ID;
    code = (unsigned)(can_id >> HGP_NODE_ID_BITS);
    node = (unsigned)(can_id & HGP_NODE_ID_MAX);
    if (code > HGP_FUNCTION_CODE_MAX || hgp_msg_info[code].size < 0) return HGP_ERR_UNKNOWN_ID;
    if (node == 0 && !hgp_msg_info[code].broadcast_ok) return HGP_ERR_UNKNOWN_ID;
    *type = code;
    *node_id = node;
    return HGP_OK;
}

uint16_t hgp_crc16(const uint8_t *data, size_t len)
{
    uint16_t crc = 0xFFFFu;
    size_t i;
    int b;
    for (i = 0; i < len; i++) {
        crc ^= (uint16_t)((uint16_t)data[i] << 8);
        for (b = 0; b < 8; b++) {
            unsigned shifted = (unsigned)crc << 1;
            crc = (uint16_t)((crc & 0x8000u) ? (shifted ^ 0x1021u) : shifted);
        }
    }
    return crc;
}

size_t hgp_cobs_encode(const uint8_t *in, size_t len, uint8_t *out)
{
    size_t code_at = 0, o = 1, i;
    uint8_t code = 1;
    for (i = 0; i < len; i++) {
        if (in[i] == 0) {
            out[code_at] = code;
            code_at = o++;
            code = 1;
        } else {
            out[o++] = in[i];
            if (++code == 0xFF && i + 1 < len) { /* a full block; another follows */
                out[code_at] = code;
                code_at = o++;
                code = 1;
            }
        }
    }
    out[code_at] = code;
    return o;
}

int hgp_cobs_decode(const uint8_t *in, size_t len, uint8_t *out, size_t *out_len)
{
    size_t i = 0, o = 0, end, k;
    while (i < len) {
        uint8_t code = in[i];
        if (code == 0) return HGP_ERR_COBS;
        end = i + code;
        if (end > len) return HGP_ERR_COBS;
        for (k = i + 1; k < end; k++) {
            if (in[k] == 0) return HGP_ERR_COBS;
            out[o++] = in[k];
        }
        i = end;
        if (code != 0xFF && i < len) out[o++] = 0;
    }
    *out_len = o;
    return HGP_OK;
}

int hgp_serial_frame(unsigned type, unsigned node_id, const uint8_t *payload, size_t len,
                     uint8_t *out)
{
    uint8_t body[HEADER_BYTES + HGP_MAX_PAYLOAD_BYTES + CRC_BYTES];
    uint16_t crc;
    size_t i, n;
    if (type > HGP_FUNCTION_CODE_MAX || hgp_msg_info[type].size < 0)
        return HGP_ERR_UNKNOWN_MESSAGE;
    if (node_id > HGP_NODE_ID_MAX || (node_id == 0 && !hgp_msg_info[type].broadcast_ok))
        return HGP_ERR_NODE_ID;
    if ((int)len != hgp_msg_info[type].size) return HGP_ERR_LENGTH;
    body[0] = (uint8_t)type;
    body[1] = (uint8_t)node_id;
    for (i = 0; i < len; i++) body[HEADER_BYTES + i] = payload[i];
    crc = hgp_crc16(body, HEADER_BYTES + len);
    body[HEADER_BYTES + len] = (uint8_t)crc;
    body[HEADER_BYTES + len + 1] = (uint8_t)(crc >> 8);
    n = hgp_cobs_encode(body, HEADER_BYTES + len + CRC_BYTES, out);
    out[n++] = 0;
    return (int)n;
}

int hgp_serial_parse(const uint8_t *enc, size_t len, unsigned *type, unsigned *node_id,
                     uint8_t *payload, size_t *payload_len)
{
    uint8_t body[HGP_SERIAL_MAX_ENCODED_BYTES];
    size_t n, i, plen;
    unsigned code, node;
    int r;
    if (len > HGP_SERIAL_MAX_ENCODED_BYTES) return HGP_ERR_LENGTH;
    r = hgp_cobs_decode(enc, len, body, &n);
    if (r != HGP_OK) return r;
    if (n < HEADER_BYTES + CRC_BYTES) return HGP_ERR_LENGTH;
    if (hgp_crc16(body, n - CRC_BYTES) != (uint16_t)(body[n - 2] | (body[n - 1] << 8)))
        return HGP_ERR_CRC;
    code = body[0];
    if (code > HGP_FUNCTION_CODE_MAX || hgp_msg_info[code].size < 0) return HGP_ERR_UNKNOWN_TYPE;
    node = body[1];
    if (node > HGP_NODE_ID_MAX || (node == 0 && !hgp_msg_info[code].broadcast_ok))
        return HGP_ERR_NODE_ID;
    plen = n - HEADER_BYTES - CRC_BYTES;
    if ((int)plen != hgp_msg_info[code].size) return HGP_ERR_LENGTH;
    for (i = 0; i < plen; i++) payload[i] = body[HEADER_BYTES + i];
    *type = code;
    *node_id = node;
    *payload_len = plen;
    return HGP_OK;
}

void hgp_deframer_init(hgp_deframer_t *d)
{
    size_t i;
    d->len = 0;
    d->overflowed = 0;
    d->frames_ok = d->segments = d->resynced = d->idle_delimiters = 0;
    for (i = 0; i <= HGP_N_REASONS; i++) d->rejected[i] = 0;
}

static int parse_into(const uint8_t *seg, size_t len, hgp_serial_msg_t *msg)
{
    unsigned t, node;
    size_t plen;
    int r = hgp_serial_parse(seg, len, &t, &node, msg->payload, &plen);
    if (r == HGP_OK) {
        msg->type = (uint8_t)t;
        msg->node_id = (uint8_t)node;
        msg->len = (uint8_t)plen;
    }
    return r;
}

int hgp_deframer_byte(hgp_deframer_t *d, uint8_t byte, hgp_serial_msg_t *msg)
{
    size_t start, len;
    int whole, r;
    if (byte != 0) {
        if (d->len == HGP_SERIAL_MAX_ENCODED_BYTES) {
            /* keep the last MAX bytes: a frame may still end this run */
            size_t i;
            if (!d->overflowed) {
                d->rejected[-HGP_ERR_OVERFLOW]++;
                d->overflowed = 1;
            }
            for (i = 1; i < HGP_SERIAL_MAX_ENCODED_BYTES; i++) d->buf[i - 1] = d->buf[i];
            d->len--;
        }
        d->buf[d->len++] = byte;
        return 0;
    }
    d->segments++;
    len = d->len;
    whole = !d->overflowed;
    d->len = 0;
    d->overflowed = 0;
    if (len == 0) {
        if (whole) d->idle_delimiters++;
        return 0;
    }
    r = parse_into(d->buf, len, msg);
    if (r == HGP_OK) {
        d->frames_ok++;
        if (!whole) d->resynced++;
        return 1;
    }
    if (whole) d->rejected[-r]++;
    /* resynchronise inside the segment: a frame may follow garbage with no delimiter */
    for (start = 1; start + HEADER_BYTES + CRC_BYTES < len; start++) {
        if (parse_into(d->buf + start, len - start, msg) == HGP_OK) {
            d->frames_ok++;
            d->resynced++;
            return 1;
        }
    }
    return 0;
}

size_t hgp_deframer_feed(hgp_deframer_t *d, const uint8_t *data, size_t len,
                         hgp_serial_msg_t *out, size_t max_out)
{
    size_t i, n = 0;
    hgp_serial_msg_t spare;
    for (i = 0; i < len; i++)
        if (hgp_deframer_byte(d, data[i], n < max_out ? &out[n] : &spare) && n < max_out) n++;
    return n;
}

size_t hgp_deframer_size(void) { return sizeof(hgp_deframer_t); }

uint32_t hgp_deframer_count(const hgp_deframer_t *d, int reason)
{
    if (reason == HGP_OK) return d->frames_ok;
    if (reason < 0 && -reason <= HGP_N_REASONS) return d->rejected[-reason];
    return 0;
}
