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

#define LINK_MAGIC 0x4C53u
#define LINK_VERSION 3                  /* 2: IMU carries the time its reading was taken;
                                           3: authenticated (session, tag) */
#define LINK_HEADER_SIZE 26
#define LINK_OVERHEAD 44                /* header, tag and CRC */
#define LINK_NONCE_BYTES 16             /* a HELLO's fresh random nonce */
#define LINK_MAX_DATAGRAM 1472              /* a 1500-byte Ethernet MTU less the IP and UDP headers */
#define LINK_SHA_PREFIX 8               /* bytes: the first 16 hex digits of the params sha256 */
#define LINK_TRAJ_CHUNK_ROWS 16         /* rows (t, q[6]) per TRAJ_CHUNK */
#define LINK_TRAJ_MAX_ROWS 4096         /* rows of one uploaded trajectory (256 chunks) */
#define LINK_LOG_CHUNK_BYTES 1024       /* bytes of the log per LOG_CHUNK */
#define LINK_LOG_MAX_CHUNKS 64          /* LOG_CHUNKs one LOG_REQUEST may ask for */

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

typedef enum link_type {
    LINK_HELLO = 1, LINK_HEARTBEAT = 2, LINK_COMMAND = 3, LINK_ACK = 4, LINK_NACK = 5,
    LINK_TELEMETRY = 6, LINK_IMU = 7, LINK_TRAJ_CHUNK = 8, LINK_LOG_REQUEST = 9, LINK_LOG_CHUNK = 10
} link_type;

/* COMMAND codes */
typedef enum link_cmd {
    LINK_CMD_HOLD = 1, LINK_CMD_RESUME = 2, LINK_CMD_POSE = 3, LINK_CMD_SCENARIO = 4,
    LINK_CMD_STOP = 5, LINK_CMD_RESET = 6, LINK_CMD_ESTOP = 7, LINK_CMD_SHUTDOWN = 8
} link_cmd;

/* ACK/NACK reasons */
typedef enum link_reason {
    LINK_R_OK = 0, LINK_R_VERSION = 1, LINK_R_PARAMS = 2, LINK_R_NO_HELLO = 3,
    LINK_R_STATE = 4, LINK_R_ARGUMENT = 5, LINK_R_UNKNOWN = 6, LINK_R_STALE = 7,
    LINK_R_NOT_AT_START = 8, LINK_R_NO_TRAJECTORY = 9, LINK_R_NO_LOG = 10
} link_reason;

/* the telemetry's link flags */
enum { LINK_F_USED = 1, LINK_F_OK = 2, LINK_F_TRUTH = 4 };

typedef struct link_hello {           /* 36 bytes */
    uint8_t role;                     /* 0 the PC, 1 the board */
    uint8_t version;                  /* LINK_VERSION of the sender */
    uint16_t reserved;
    uint8_t params_sha[LINK_SHA_PREFIX];
    float rate_hz;                    /* board: its loop rate; PC: 0 */
    uint16_t timeout_periods;         /* board: the link timeout; PC: 0 */
    uint16_t decimation;              /* board: a telemetry every N periods; PC: 0 */
    uint8_t nonce[LINK_NONCE_BYTES];  /* fresh from the sender's CSPRNG: the session is
                                         derived from the PC's and the board's (link_session_id) */
} link_hello;

typedef struct link_heartbeat {       /* 20 bytes */
    uint64_t echo_t_us;               /* 0: a probe (the peer answers at once); else an answer:
                                         t_us of the probe it answers */
    uint32_t echo_seq;                /* and its seq */
    uint32_t rx_count;                /* valid datagrams received from the peer */
    uint32_t rx_bad;                  /* datagrams that failed to decode */
} link_heartbeat;

typedef struct link_command {         /* 52 bytes */
    uint8_t cmd;                      /* link_cmd */
    uint8_t arg;                      /* SCENARIO: 0 the program's --scenario, 1 step, 2 dancing,
                                         3 the uploaded trajectory */
    uint16_t reserved;
    double pose[6];                   /* POSE: x, y, z (m), phi, theta, psi (rad) */
} link_command;

typedef struct link_ack {             /* 8 bytes, ACK and NACK */
    uint32_t seq;                     /* the seq of the datagram answered */
    uint8_t type;                     /* its type */
    uint8_t cmd;                      /* its command code (COMMAND), else 0 */
    uint16_t reason;                  /* link_reason (ACK: 0) */
} link_ack;

typedef struct link_telemetry {       /* 492 bytes */
    double t;                         /* s, the log's time */
    int64_t period;                   /* k */
    uint8_t state;                    /* sv_state */
    uint8_t fault;                    /* sv_fault_source latched */
    uint8_t mode;                     /* the link's reference mode (0 pose, 1 scenario) */
    uint8_t flags;                    /* LINK_F_* */
    int32_t status;                   /* the controller's last status (-1: none) */
    uint32_t misses;                  /* deadline misses so far */
    uint32_t latency_us;              /* this period's wake-up latency */
    uint32_t latency_max_us;
    uint32_t rx_bad;                  /* datagrams that failed to decode */
    uint32_t last_cmd_seq;            /* the newest COMMAND seq accepted */
    uint32_t rx_bad_mac;              /* datagrams whose tag was wrong (forged, another key) */
    uint32_t rx_replay;               /* authentic, but a seq seen before in the session */
    uint32_t rx_unknown;              /* of no session the board has (a stranger, an old session) */
    uint32_t rx_dropped;              /* past the period's budget (a flood) */
    double estimate[12];              /* xi_hat */
    double y[12];                     /* the readings */
    double ref[18];                   /* q_des, qd_des, qdd_des */
    double force[6];                  /* N */
    double duty[6];
} link_telemetry;

typedef struct link_imu {             /* 56 bytes */
    uint64_t taken_us;                /* the PC's monotonic clock (us) when the reading was taken */
    double euler[3];                  /* phi, theta, psi (rad) */
    double rates[3];                  /* body rates (rad/s) */
} link_imu;

typedef struct link_traj_chunk {    /* 908 bytes */
    uint16_t upload;                  /* the upload's id (chosen by the PC, new per upload) */
    uint16_t index;                   /* this chunk, 0 .. count-1 (rows index*16 ..) */
    uint16_t count;                   /* chunks of the upload */
    uint16_t rows;                    /* rows in this chunk, 1 .. 16 (the rest is zero) */
    uint32_t total_rows;              /* rows of the upload, 2 .. LINK_TRAJ_MAX_ROWS */
    double row[LINK_TRAJ_CHUNK_ROWS][7];   /* t (s), x, y, z (m), phi, theta, psi (rad) */
} link_traj_chunk;

typedef struct link_log_request {    /* 8 bytes */
    uint32_t offset;                  /* byte offset into the board's log CSV */
    uint16_t chunks;                  /* LOG_CHUNKs wanted from there, 1 .. LINK_LOG_MAX_CHUNKS */
    uint16_t reserved;
} link_log_request;

typedef struct link_log_chunk {      /* 1036 bytes */
    uint32_t offset;                  /* of data[0] in the log */
    uint32_t size;                    /* the log's bytes written so far */
    uint16_t n;                       /* valid bytes in data (0: offset >= size) */
    uint8_t flags;                    /* 1: the log is complete (the program has stopped logging) */
    uint8_t reserved;
    uint8_t data[LINK_LOG_CHUNK_BYTES];
} link_log_chunk;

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
