/* The PC link's codec (docs/link.md): every message of the protocol encoded
 * into and decoded from a caller's buffer, little-endian fixed layouts, a
 * CRC-16/MCRF4XX over header and payload. No allocation, no I/O, no global
 * state; every function returns a LINK_* status, and link_decode accepts any
 * bytes (a datagram that is not exactly a valid message is an error, never a
 * read outside the buffer).
 *
 * Datagram (version 3): magic u16 (0x4C53, the bytes "SL"), version u8,
 * type u8, seq u32, t_us u64 (the sender's CLOCK_MONOTONIC in us), session
 * u64 (0 in the PC's HELLO), len u16 (payload bytes), payload, tag[16]
 * (HMAC-SHA256 with the pre-shared key over the 26 + len bytes before it,
 * truncated: link_mac.h), crc u16 over the 42 + len bytes before it. The
 * CRC tells a damaged datagram (bad) from a forged one (bad MAC).
 */
#ifndef STEWART_BOARD_LINK_H
#define STEWART_BOARD_LINK_H

#include <stddef.h>
#include <stdint.h>

#include "link_mac.h"

/* LINK_MAGIC, LINK_VERSION, the sizes, the message types, command codes,
 * reasons, flags and every payload's struct and codec (link_put_<payload>,
 * link_get_<payload>): the generated contract */
#include "stewart_board_contracts.h"

enum {
    LINK_OK = 0,
    LINK_ERR_ARGUMENT = -1,   /* a NULL pointer, an unknown type to encode */
    LINK_ERR_SPACE = -2,      /* the buffer is too small */
    LINK_ERR_SHORT = -3,      /* fewer bytes than a header and a CRC, or than len says */
    LINK_ERR_MAGIC = -4,
    LINK_ERR_VERSION = -5,    /* another protocol version (the header is decoded) */
    LINK_ERR_CRC = -6,
    LINK_ERR_TYPE = -7,       /* an unknown message type */
    LINK_ERR_LENGTH = -8,     /* len is not the type's payload size, or trailing bytes */
    LINK_ERR_MAC = -9         /* the tag is not the datagram's under the key (link_authenticate) */
};

typedef struct link_msg {
    uint8_t version, type;
    uint32_t seq;
    uint64_t t_us;
    uint64_t session;                 /* 0: none (the PC's HELLO) */
    uint8_t tag[LINK_TAG_BYTES];      /* as received (link_decode); link_encode computes its own */
    union {
        link_hello hello;
        link_heartbeat heartbeat;
        link_command command;
        link_ack ack;                 /* ACK and NACK */
        link_telemetry telemetry;
        link_imu imu;
        link_traj_chunk traj;
        link_log_request log_request;
        link_log_chunk log_chunk;
    } u;
} link_msg;

/* CRC-16/MCRF4XX: poly 0x1021 reflected (0x8408), init 0xFFFF, no final xor. */
uint16_t link_crc16(const uint8_t *p, size_t n);
/* The payload size of a type, 0 if unknown. */
size_t link_payload_size(int type);
/* m (its version is written as LINK_VERSION) into buf, tagged with key;
 * *len the datagram's size. LINK_ERR_ARGUMENT without a key. */
int link_encode(const link_msg *m, const link_mac_key *key, uint8_t *buf, size_t size, size_t *len);
/* A datagram's layout and CRC into *m (zeroed first), its tag not checked
 * (link_authenticate: so that a datagram of no session is dropped before its
 * MAC is computed). On LINK_ERR_VERSION the header fields are set. */
int link_decode(const uint8_t *buf, size_t len, link_msg *m);
/* LINK_OK if a datagram link_decode accepted carries its tag under key, else
 * LINK_ERR_MAC (constant time in the tag). */
int link_authenticate(const uint8_t *buf, size_t len, const link_mac_key *key);
/* The session both ends derive from the two HELLOs' nonces: the first 8 bytes
 * (little-endian) of HMAC-SHA256(key, "stewart-link-session" || nonce_pc ||
 * nonce_board); LINK_ERR_ARGUMENT without a key. Never 0 in practice (2^-64):
 * the board draws another nonce then. */
int link_session_id(const link_mac_key *key, const uint8_t nonce_pc[LINK_NONCE_BYTES],
                    const uint8_t nonce_board[LINK_NONCE_BYTES], uint64_t *session);
const char *link_status_name(int status);

/* ---- the peer's clock against one's own (NTP's minimum-delay filter) ----
 * A probe HEARTBEAT (echo_t_us 0) sent at own time t1 is answered by the
 * peer at once with a HEARTBEAT stamped t_us = p (the peer's clock) that
 * echoes t1; it is received at own time t4. The peer's stamp lies between t1
 * and t4, so offset = p - (t1 + t4) / 2 (the peer's clock minus one's own)
 * is off by at most (t4 - t1) / 2, the half round trip. Of the last
 * LINK_CLOCK_SAMPLES round trips the one of least round trip is used (queueing
 * only adds delay), its bound grown by LINK_CLOCK_DRIFT_PPM of the time since
 * (two free-running crystals). */
#define LINK_CLOCK_SAMPLES 16
#define LINK_CLOCK_DRIFT_PPM 200

typedef struct link_clock {
    int n, next;                                  /* samples held, the next slot */
    int64_t rtt_us[LINK_CLOCK_SAMPLES], offset_us[LINK_CLOCK_SAMPLES];
    uint64_t at_us[LINK_CLOCK_SAMPLES];           /* own time of each sample (t4) */
} link_clock;

/* How a peer-stamped reading's age came out (link_clock_age). */
enum { LINK_AGE_OK = 0, LINK_AGE_UNSYNCED = 1, LINK_AGE_FUTURE = 2, LINK_AGE_OLD = 3 };

void link_clock_init(link_clock *c);
/* One round trip (own t1 <= t4, the peer's stamp p); LINK_ERR_ARGUMENT if t4 < t1. */
int link_clock_add(link_clock *c, uint64_t t1_us, uint64_t peer_us, uint64_t t4_us);
/* The offset (peer - own, us) and the bound on its error (us) at own time now;
 * LINK_ERR_ARGUMENT before the first round trip. */
int link_clock_estimate(const link_clock *c, uint64_t now_us, int64_t *offset_us, int64_t *bound_us);
/* The age at own time now of a reading the peer stamped taken_us, in samples of
 * sample_s (rounded; 0 when it lies within the bound ahead of now): LINK_AGE_OK,
 * UNSYNCED (no estimate yet), FUTURE (taken more than the bound after now) or
 * OLD (more than max_samples ago; *age unchanged unless OK). */
int link_clock_age(const link_clock *c, uint64_t taken_us, uint64_t now_us, double sample_s,
                   int max_samples, int *age);

#endif /* STEWART_BOARD_LINK_H */
