/* Consistent Overhead Byte Stuffing (Cheshire & Baker 1999), docs/protocol.md §2. */
#ifndef BRIDGE_COBS_H
#define BRIDGE_COBS_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

/* The encoded size of len bytes: len + 1 + len / 254 (no delimiter). */
#define COBS_ENCODED_MAX(len) ((len) + 1u + (len) / 254u)

/* Encode len bytes of src into dst (room for COBS_ENCODED_MAX(len)); returns the encoded
 * length. The output holds no 0x00; the caller appends the delimiter. */
size_t cobs_encode(const uint8_t *src, size_t len, uint8_t *dst);

/* Decode len bytes (no delimiter) of src into dst (room for len bytes); false when src is
 * not COBS (a 0x00 in it, or a code byte that runs past its end). *out_len: decoded length. */
bool cobs_decode(const uint8_t *src, size_t len, uint8_t *dst, size_t *out_len);

#endif
