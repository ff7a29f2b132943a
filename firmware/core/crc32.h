/* CRC-32/ISO-HDLC (the IEEE 802.3 / zlib CRC) of docs/protocol.md §2. */
#ifndef BRIDGE_CRC32_H
#define BRIDGE_CRC32_H

#include <stddef.h>
#include <stdint.h>

/* Polynomial 0x04C11DB7 reflected, initial value and final XOR 0xFFFFFFFF:
 * crc32("123456789", 9) == 0xCBF43926, crc32(NULL, 0) == 0. */
uint32_t crc32(const uint8_t *data, size_t len);

#endif
