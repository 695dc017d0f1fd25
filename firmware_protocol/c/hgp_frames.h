/* CAN identifiers and the serial (UART) framing of the hil-gripper protocol.
 *
 * Hand-written; the tables it uses (message sizes, broadcast rights) are generated in
 * hgp_codec.h. Same checks, in the same order, with the same reasons as the Python
 * firmware_protocol.can_ids and firmware_protocol.serial_framing. No allocation, no OS. */
#ifndef HGP_FRAMES_H
#define HGP_FRAMES_H

#include "hgp_codec.h"

#ifdef __cplusplus
extern "C" {
#endif

/* CAN: id = (function code << 5) | node id, 11 bits. */
uint16_t hgp_can_id(unsigned type, unsigned node_id);
/* HGP_OK, or HGP_ERR_UNKNOWN_ID (not 11-bit, no such message, broadcast not allowed). */
int hgp_can_parse_id(uint32_t can_id, int is_extended, unsigned *type, unsigned *node_id);

/* CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor). */
uint16_t hgp_crc16(const uint8_t *data, size_t len);

/* COBS; returns bytes written. hgp_cobs_decode returns HGP_ERR_COBS on bad input. */
size_t hgp_cobs_encode(const uint8_t *in, size_t len, uint8_t *out);
int hgp_cobs_decode(const uint8_t *in, size_t len, uint8_t *out, size_t *out_len);

/* Serial frame: COBS(type, node, payload, crc16 LE) 00. out must hold
 * HGP_SERIAL_MAX_ENCODED_BYTES + 1 bytes. Returns the length, or a negative HGP_ERR_*. */
int hgp_serial_frame(unsigned type, unsigned node_id, const uint8_t *payload, size_t len,
                     uint8_t *out);
/* Parse one frame (COBS bytes without the 00). HGP_OK or the FrameError reason. */
int hgp_serial_parse(const uint8_t *enc, size_t len, unsigned *type, unsigned *node_id,
                     uint8_t *payload, size_t *payload_len);

/* Byte-stream receiver with resynchronisation (as firmware_protocol.serial_framing.Deframer):
 * feed bytes one at a time; at each 00 the segment is parsed, then its suffixes. */
#define HGP_N_REASONS 9
typedef struct hgp_deframer {
    uint8_t buf[HGP_SERIAL_MAX_ENCODED_BYTES];
    uint8_t len;
    uint8_t overflowed;
    uint32_t frames_ok, segments, resynced, idle_delimiters;
    uint32_t rejected[HGP_N_REASONS + 1]; /* indexed by -reason */
} hgp_deframer_t;

typedef struct hgp_serial_msg {
    uint8_t type, node_id, len;
    uint8_t payload[HGP_MAX_PAYLOAD_BYTES];
} hgp_serial_msg_t;

void hgp_deframer_init(hgp_deframer_t *d);
/* 1 if byte completed a good frame (written to *msg), else 0. */
int hgp_deframer_byte(hgp_deframer_t *d, uint8_t byte, hgp_serial_msg_t *msg);
/* Feed a chunk; up to max_out good frames go to out[]; returns how many. Frames beyond
 * max_out are counted in frames_ok but lost: give room for len / 6 + 1. */
size_t hgp_deframer_feed(hgp_deframer_t *d, const uint8_t *data, size_t len,
                         hgp_serial_msg_t *out, size_t max_out);
size_t hgp_deframer_size(void);
/* Count of segments rejected with this (negative) reason; HGP_OK gives frames_ok. */
uint32_t hgp_deframer_count(const hgp_deframer_t *d, int reason);

#ifdef __cplusplus
}
#endif
#endif /* HGP_FRAMES_H */
