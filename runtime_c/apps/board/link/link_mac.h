/* The link's message authentication (docs/link.md, "Authentication"):
 * HMAC-SHA256 (RFC 2104) with the pre-shared 32-byte key, its tag truncated
 * to LINK_TAG_BYTES, compared in constant time. The hash, the HMAC and the
 * compare are libsodium's (runtime_c/third_party/libsodium, VENDOR.md), not
 * this project's; this file only keeps the keyed state and reads the key.
 *
 * Every function returns a status (0 ok, -1 refused or failed); none
 * allocates; link_mac_tag and link_mac_verify may run in the real-time loop
 * (a 476-byte TELEMETRY: bench-c's link figure in docs/link.md). */
#ifndef STEWART_BOARD_LINK_MAC_H
#define STEWART_BOARD_LINK_MAC_H

#include <stddef.h>
#include <stdint.h>

#include "crypto_auth_hmacsha256.h"
#include "stewart_board_contracts.h"     /* LINK_KEY_BYTES, LINK_TAG_BYTES */

#define LINK_KEY_FILE_CHARS 64           /* a key file: the key in hex, one line */

typedef struct link_mac_key {
    crypto_auth_hmacsha256_state keyed;  /* the HMAC's state after the key's two blocks */
    int set;
} link_mac_key;

/* The keyed state of a 32-byte key (the two key blocks hashed once here, not per message). */
int link_mac_init(link_mac_key *k, const uint8_t key[LINK_KEY_BYTES]);
/* tag = HMAC-SHA256(key, msg[0..n)) truncated; -1 without a key. */
int link_mac_tag(const link_mac_key *k, const uint8_t *msg, size_t n, uint8_t tag[LINK_TAG_BYTES]);
/* 0 when tag is msg's, else -1 (constant time in the tag's bytes; -1 without a key). */
int link_mac_verify(const link_mac_key *k, const uint8_t *msg, size_t n,
                    const uint8_t tag[LINK_TAG_BYTES]);
/* The whole HMAC-SHA256 for a key of any length (RFC 4231's vectors). */
int link_hmac_sha256(const uint8_t *key, size_t key_len, const uint8_t *msg, size_t n,
                     uint8_t out[32]);
/* n bytes from the kernel's CSPRNG (/dev/urandom); -1 if it cannot be read. */
int link_random(uint8_t *buf, size_t n);
/* A key file (runtime_py keygen: 64 hex digits, a newline, mode 0600) into key;
 * -1 and one line in err: missing, unreadable, readable by group or others,
 * not 64 hex digits. */
int link_key_read(const char *path, uint8_t key[LINK_KEY_BYTES], char *err, size_t size);

#endif /* STEWART_BOARD_LINK_MAC_H */
