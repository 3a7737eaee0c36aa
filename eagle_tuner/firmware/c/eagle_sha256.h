/* SHA-256 (FIPS 180-4), static memory, any input length: the flight controller's check that a
 * gain set arrived as it was sent (docs/firmware.md, "Gain-set bytes"). C99. */
#ifndef EAGLE_SHA256_H
#define EAGLE_SHA256_H

#include <stddef.h>
#include <stdint.h>

typedef struct {
    uint32_t h[8];
    uint64_t bytes; /* message length so far */
    uint8_t block[64];
    size_t fill; /* bytes waiting in block, < 64 */
} eagle_sha256_t;

void eagle_sha256_init(eagle_sha256_t *s);
void eagle_sha256_update(eagle_sha256_t *s, const uint8_t *data, size_t len);
void eagle_sha256_final(eagle_sha256_t *s, uint8_t digest[32]);
/* One call: digest of data[0..len). */
void eagle_sha256(const uint8_t *data, size_t len, uint8_t digest[32]);

#endif
