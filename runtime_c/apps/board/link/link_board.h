/* The board's end of the PC link (docs/link.md), inside stewart_board.
 *
 * A non-blocking UDP socket, polled once per period at the start of
 * board_period (recvmsg MSG_DONTWAIT) and drained: at most LINK_BOARD_MAX_READ
 * datagrams read; a stranger's (no session of the board's) is dropped
 * without a MAC; of the rest, E-stop candidates (at most LINK_BOARD_MAX_ESTOPS)
 * are authenticated and acted on first, then at most LINK_BOARD_MAX_RX others,
 * each set a uniform sample of what came (reservoir sampling: a flood cannot
 * crowd the operator's datagrams out by coming first); the rest are dropped
 * and counted. Each is
 * decoded (link.h), authenticated (link_mac.h: nothing unauthenticated is
 * answered or acted on) and acted on (HELLO, HEARTBEAT's echo, IMU, COMMAND:
 * the supervisor's transitions, the reference of RUN, E-stop), and at its end
 * one TELEMETRY every `decimation` periods to the peer.
 *
 * Sessions (docs/link.md, "Authentication"): a PC's authenticated HELLO
 * (its nonce) is answered with the board's HELLO (a fresh nonce) and a new
 * session id derived from both; the session becomes the board's, and the PC
 * its peer, with the first authenticated datagram of that session (which
 * proves the sender holds the key and saw the board's fresh nonce: a replayed
 * HELLO starts nothing). Until then the current session goes on. Within a
 * session each datagram's seq must be new (a window of LINK_BOARD_REPLAY_WINDOW):
 * a replay is counted and dropped; a datagram of another session is unknown. The link's
 * reference (link_board_reference, board_app's link_reference hook) tracks a
 * pose setpoint through a critically damped second-order filter, or plays a
 * scenario. No function allocates or blocks; send errors are counted.
 *
 * Trajectory upload: TRAJ_CHUNKs fill a fixed buffer (LINK_TRAJ_MAX_ROWS rows,
 * each row checked as it arrives: finite, inside the legs' limits); once all
 * chunks of the upload are in, the derivatives are computed (scenario_from_rows)
 * and SCENARIO arg 3 plays it; each sample is checked again as it plays (a pose
 * outside the limits stops it there).
 *
 * LOG fetch: a LOG_REQUEST is handed to the log thread through a one-slot
 * mailbox (link_board_serve_log, called from board_log's hook): the file is
 * read and the LOG_CHUNKs sent from that thread, never from the loop.
 *
 * The PC's clock: every LINK_BOARD_PROBE_PERIODS periods (and at once after
 * a HELLO) the board sends a probe HEARTBEAT (echo_t_us 0) that the PC
 * answers at once; each answer is a round trip of link_clock (link.h: the
 * offset of least round trip of the last 16, its error at most half that
 * round trip). Receipt times are the kernel's (SO_TIMESTAMPNS, moved to
 * CLOCK_MONOTONIC), else the poll's (then the round trip includes up to a
 * period of polling). An IMU's taken_us (the PC's clock) becomes its age in
 * samples (link_clock_age), passed to the controller with
 * set_measurement_ages; an IMU before the first round trip, stamped in the
 * future beyond the bound, older than the fusion horizon plus
 * STEWART_BOARD_IMU_TIMEOUT_PERIODS, or older than the one held is refused
 * and counted (never fused; one older than the horizon alone the controller
 * refuses, status 17).
 *
 * Liveness: after an accepted HELLO the link is used (board_app.link_used);
 * it is lost (link_ok = 0, the supervisor's link fault in RUN and HOLD: zero
 * duty) when no valid datagram has come from the peer for more than
 * timeout_periods periods.
 */
#ifndef STEWART_BOARD_LINK_BOARD_H
#define STEWART_BOARD_LINK_BOARD_H

#include <netinet/in.h>
#include <stddef.h>
#include <stdint.h>

#include "board_app.h"
#include "link.h"

#define LINK_BOARD_MAX_RX 16              /* datagrams authenticated and handled per period (E-stops apart) */
#define LINK_BOARD_MAX_READ 512           /* datagrams read per period (a longer flood waits in the socket) */
#define LINK_BOARD_MAX_ESTOPS 64          /* E-stop candidates authenticated per period, first */
#define LINK_BOARD_PENDING 4              /* HELLOs answered whose session has not started */
#define LINK_BOARD_HELLOS_PER_PERIOD 1    /* HELLO answers per period (a reflection bound) */
#define LINK_BOARD_REPLAY_WINDOW 64       /* seqs remembered below the newest of the session */
#define LINK_BOARD_DEFAULT_KEY "/etc/stewart/link.key"
#define LINK_BOARD_PROBE_PERIODS 10       /* a clock probe every this many periods */
#define LINK_BOARD_PROBES 4               /* probes awaiting their answer (the newest) */
#define LINK_BOARD_PORT 5600

typedef struct link_pending {           /* a HELLO answered, its session not yet started */
    uint64_t session;
    struct sockaddr_in from;
    int used;
} link_pending;

typedef struct link_board {
    int fd;
    struct sockaddr_in peer;
    int have_peer;
    /* authentication */
    link_mac_key key;                     /* key.set 0: no key, every datagram refused */
    char key_problem[320];                /* why there is no key (said at start) */
    uint64_t session;                     /* the current session (0: none) */
    uint32_t window_top;                  /* the newest seq of the session */
    uint64_t window_bits;                 /* bit i: window_top - i seen */
    link_pending pending[LINK_BOARD_PENDING];
    int pending_next;
    int hellos_this_period;
    uint32_t rx_bad_mac, rx_replay, rx_unknown, rx_dropped, rx_no_key, hello_refused;
    uint32_t rx_drained_short;            /* periods whose read stopped at LINK_BOARD_MAX_READ */
    uint64_t rng;                         /* the reservoirs' xorshift state (seeded at open) */
    uint8_t sha[LINK_SHA_PREFIX];
    int timeout_periods, decimation, imu_from_link;
    double rate_hz, wn;                  /* the setpoint filter's natural frequency, rad/s */
    /* the session */
    uint32_t tx_seq, last_rx_seq, last_cmd_seq;
    int have_answer;
    uint8_t answer_type;                  /* ACK or NACK of last_cmd_seq */
    link_ack answer;
    int64_t last_rx_period;
    uint32_t rx_count, rx_bad, rx_stale, tx_errors, commands;
    uint32_t latency_max_us;
    /* the reference */
    int mode;                             /* 0 pose, 1 scenario */
    double q[6], qd[6], qdd[6], target[6], start[6];
    const scenario *scenarios[3];         /* 0 the program's --scenario, 1 step, 2 dancing */
    const scenario *playing;
    int64_t play_k0;
    /* the IMU from the PC */
    link_imu imu;
    int64_t imu_period;
    uint32_t imu_received, imu_unsynced, imu_future, imu_old, imu_reordered;
    /* the PC's clock (link.h's link_clock) from the board's probes */
    link_clock clock;
    int64_t probe_period;
    uint32_t probe_seq[LINK_BOARD_PROBES];
    uint64_t probe_t_us[LINK_BOARD_PROBES];
    uint32_t probes, probe_answers, probe_unmatched;
    int kernel_stamps;                    /* SO_TIMESTAMPNS granted */
    /* the uploaded trajectory */
    uint16_t traj_upload, traj_count, traj_received;
    uint32_t traj_rows;
    int traj_ready;                       /* every chunk in, derivatives computed */
    uint8_t traj_have[LINK_TRAJ_MAX_ROWS / LINK_TRAJ_CHUNK_ROWS];
    uint32_t traj_stopped;                /* plays stopped at a pose outside the limits */
    scenario traj_sc;
    double traj_t[LINK_TRAJ_MAX_ROWS], traj_q[LINK_TRAJ_MAX_ROWS * 6];
    double traj_qd[LINK_TRAJ_MAX_ROWS * 6], traj_qdd[LINK_TRAJ_MAX_ROWS * 6];
    /* LOG fetch: the loop's request to the log thread (pending: 0 free, 1 handed over) */
    const char *log_path;                 /* NULL: no log (LOG_REQUEST: NACK no-log) */
    const volatile uint64_t *log_bytes;   /* the bytes the log thread has flushed */
    const volatile int *log_stopping;
    int log_pending;
    uint32_t log_offset;
    uint16_t log_chunks;
    struct sockaddr_in log_peer;
    void *log_fh;                         /* the log thread's read-only FILE */
    uint32_t log_served;                  /* LOG_CHUNKs sent */
} link_board;

/* spec "PORT" (127.0.0.1) or "HOST:PORT"; err one line on failure. key_path:
 * the key file (NULL: LINK_BOARD_DEFAULT_KEY); one that cannot be read leaves
 * the link open without a key (every datagram refused, key_problem says why). */
int link_board_open(link_board *l, const char *spec, const char *key_path, int timeout_periods,
                    int decimation, const double start_pose[6], double rate_hz, char *err,
                    size_t size);
void link_board_poll(link_board *l, board_app *a, const rt_tick *tick);
/* the IMU channels from the link's last sample (stale: NaN, not ok) and its
 * age in samples (s->age[1]) */
void link_board_sensors(link_board *l, int64_t k, board_sensors *s);
void link_board_publish(link_board *l, board_app *a, const rt_tick *tick, const board_sensors *s,
                        const double q[6], const double qd[6], const double qdd[6],
                        const board_command *cmd);
int link_board_reference(void *ctx, int64_t k, double q[6], double qd[6], double qdd[6]);
/* From the log thread (board_log's hook): serve a pending LOG_REQUEST. */
void link_board_serve_log(link_board *l);
void link_board_close(link_board *l);

#endif /* STEWART_BOARD_LINK_BOARD_H */
