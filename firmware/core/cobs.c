#include "cobs.h"

size_t cobs_encode(const uint8_t *src, size_t len, uint8_t *dst)
{
    size_t code_at = 0;      /* where the current block's code byte goes */
    size_t out = 1;
    uint8_t code = 1;        /* 1 + the bytes in the current block */
    for (size_t i = 0; i < len; i++) {
        if (src[i] == 0u) {
            dst[code_at] = code;
            code_at = out++;
            code = 1;
            continue;
        }
        dst[out++] = src[i];
        code++;
        if (code == 0xFFu) {  /* a full block of 254 bytes: no implied zero after it */
            dst[code_at] = code;
            code_at = out++;
            code = 1;
        }
    }
    dst[code_at] = code;
    return out;
}

bool cobs_decode(const uint8_t *src, size_t len, uint8_t *dst, size_t *out_len)
{
    size_t in = 0;
    size_t out = 0;
    while (in < len) {
        uint8_t code = src[in++];
        if (code == 0u) {
            return false;
        }
        size_t run = (size_t)code - 1u;
        if (run > len - in) {
            return false;
        }
        for (size_t k = 0; k < run; k++) {
            if (src[in] == 0u) {
                return false;
            }
            dst[out++] = src[in++];
        }
        if (code != 0xFFu && in < len) {
            dst[out++] = 0u;  /* the implied zero, except after the last block */
        }
    }
    *out_len = out;
    return true;
}
