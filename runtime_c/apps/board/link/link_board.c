/* The board's end of the PC link: see link_board.h and docs/link.md. */
#define _GNU_SOURCE                      /* SO_TIMESTAMPNS, SCM_TIMESTAMPNS */
#include "link_board.h"

#include <arpa/inet.h>
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <netdb.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "stewart_model.h"
#include <stewart/stewart_params.h>
#include "stewart_board_config.h"

static uint64_t clock_us(clockid_t id)
{
    struct timespec ts;
    clock_gettime(id, &ts);
    return (uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u;
}

static uint64_t now_us(void) { return clock_us(CLOCK_MONOTONIC); }

/* The oldest IMU reading used, samples: one the fusion horizon old on arrival
 * may be held for the IMU timeout; older is absurd (a clock stepped, a stalled
 * sender) and refused. Between the horizon and this the controller refuses it
 * as late (17, its late counters). */
#define IMU_MAX_AGE (STEWART_FUSION_HORIZON_SAMPLES + STEWART_BOARD_IMU_TIMEOUT_PERIODS)

static int hexval(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

int link_board_open(link_board *l, const char *spec, const char *key_path, int timeout_periods,
                    int decimation, const double start_pose[6], double rate_hz, char *err,
                    size_t size)
{
    memset(l, 0, sizeof *l);
    l->fd = -1;
    uint8_t key[LINK_KEY_BYTES];
    if (link_key_read(key_path ? key_path : LINK_BOARD_DEFAULT_KEY, key, l->key_problem,
                      sizeof l->key_problem) == 0) {
        link_mac_init(&l->key, key);
        memset(key, 0, sizeof key);
    }
    char host[256] = "127.0.0.1";
    /* (strrchr): the function, not the C23 const-generic macro newer glibc headers
       define under _GNU_SOURCE (_Generic, a C11 extension in this C99 code) */
    const char *colon = (strrchr)(spec, ':'), *port_s = spec;
    if (colon) {
        const size_t n = (size_t)(colon - spec);
        if (n == 0 || n >= sizeof host) { snprintf(err, size, "--link %s: HOST:PORT or PORT", spec); return -1; }
        memcpy(host, spec, n);
        host[n] = '\0';
        port_s = colon + 1;
    }
    char *end;
    const long port = strtol(port_s, &end, 10);
    if (end == port_s || *end || port < 1 || port > 65535) {
        snprintf(err, size, "--link %s: the port must be 1-65535", spec);
        return -1;
    }
    struct addrinfo hints, *res = NULL;
    memset(&hints, 0, sizeof hints);
    hints.ai_family = AF_INET;
    hints.ai_socktype = SOCK_DGRAM;
    if (getaddrinfo(host, NULL, &hints, &res) || !res) {
        snprintf(err, size, "--link %s: unknown host '%s'", spec, host);
        return -1;
    }
    struct sockaddr_in addr;
    memcpy(&addr, res->ai_addr, sizeof addr);
    freeaddrinfo(res);
    addr.sin_port = htons((uint16_t)port);
    l->fd = socket(AF_INET, SOCK_DGRAM, 0);
    if (l->fd < 0 || fcntl(l->fd, F_SETFL, fcntl(l->fd, F_GETFL) | O_NONBLOCK) < 0
        || bind(l->fd, (struct sockaddr *)&addr, sizeof addr) < 0) {
        snprintf(err, size, "--link %s: cannot bind a UDP socket (%s)", spec, strerror(errno));
        if (l->fd >= 0) close(l->fd);
        l->fd = -1;
        return -1;
    }
    const int on = 1;                    /* the kernel's receipt times (else the poll's) */
    l->kernel_stamps = setsockopt(l->fd, SOL_SOCKET, SO_TIMESTAMPNS, &on, sizeof on) == 0;
    link_clock_init(&l->clock);
    const char *sha = STEWART_BOARD_PARAMS_SHA256;
    for (int i = 0; i < LINK_SHA_PREFIX; ++i)
        l->sha[i] = (uint8_t)(hexval(sha[2 * i]) << 4 | hexval(sha[2 * i + 1]));
    l->timeout_periods = timeout_periods;
    l->decimation = decimation > 0 ? decimation : 1;
    l->rate_hz = rate_hz;
    l->wn = 4.0;
    memcpy(l->start, start_pose, sizeof l->start);
    memcpy(l->q, start_pose, sizeof l->q);
    memcpy(l->target, start_pose, sizeof l->target);
    l->imu_period = -1000000;
    if (link_random((uint8_t *)&l->rng, sizeof l->rng) || !l->rng) l->rng = 0x9E3779B97F4A7C15ull;
    return 0;
}

void link_board_close(link_board *l)
{
    if (l && l->log_fh) { fclose(l->log_fh); l->log_fh = NULL; }
    if (l && l->fd >= 0) close(l->fd);
    if (l) l->fd = -1;
}

/* m to `to`, in the current session unless m's is set (a HELLO's answer). */
static void send_to(link_board *l, const struct sockaddr_in *to, link_msg *m)
{
    uint8_t buf[LINK_MAX_DATAGRAM];
    size_t len;
    m->seq = __atomic_add_fetch(&l->tx_seq, 1, __ATOMIC_RELAXED);   /* the loop and the log thread */
    m->t_us = now_us();
    if (!m->session) m->session = __atomic_load_n(&l->session, __ATOMIC_RELAXED);
    if (link_encode(m, &l->key, buf, sizeof buf, &len) != LINK_OK
        || sendto(l->fd, buf, len, MSG_DONTWAIT, (const struct sockaddr *)to, sizeof *to) < 0)
        __atomic_add_fetch(&l->tx_errors, 1, __ATOMIC_RELAXED);
}

static void answer(link_board *l, const struct sockaddr_in *to, uint32_t seq, uint8_t type,
                   uint8_t cmd, int reason)
{
    link_msg m;
    memset(&m, 0, sizeof m);
    m.type = reason ? LINK_NACK : LINK_ACK;
    m.u.ack.seq = seq;
    m.u.ack.type = type;
    m.u.ack.cmd = cmd;
    m.u.ack.reason = (uint16_t)reason;
    send_to(l, to, &m);
}

static void rest_at(link_board *l, const double q[6])
{
    memcpy(l->q, q, sizeof l->q);
    memcpy(l->target, q, sizeof l->target);
    memset(l->qd, 0, sizeof l->qd);
    memset(l->qdd, 0, sizeof l->qdd);
    l->mode = 0;
    l->playing = NULL;
}

static int in_workspace(const double q[6])
{
    for (int i = 0; i < 6; ++i) if (!isfinite(q[i])) return 0;
    double s[6];
    if (stewart_model_leg_lengths(q, s)) return 0;
    for (int i = 0; i < 6; ++i)
        if (!(s[i] >= STEWART_BOARD_LEG_MIN_LENGTH && s[i] <= STEWART_BOARD_LEG_MAX_LENGTH)) return 0;
    return 1;
}

/* The app's answer to a command, as the link's reason. */
static int app_reason(int done) { return done == BOARD_APP_DONE ? LINK_R_OK : LINK_R_STATE; }

/* A new COMMAND: its reason (LINK_R_OK: done). The link owns the reference
 * (POSE, SCENARIO, STOP); the app executes the rest (board_app_execute). */
static int execute(link_board *l, board_app *a, int64_t k, const link_msg *m)
{
    const link_command *c = &m->u.command;
    char why[SV_REASON_MAX];
    snprintf(why, sizeof why, "the link's command %u (seq %lu)", (unsigned)c->cmd, (unsigned long)m->seq);
    switch (c->cmd) {
    case LINK_CMD_HOLD:
        return app_reason(board_app_execute(a, k, BOARD_APP_HOLD, "the link's hold"));
    case LINK_CMD_RESUME: {
        const int done = board_app_execute(a, k, BOARD_APP_RESUME, "the link's resume");
        if (done == BOARD_APP_DONE) rest_at(l, a->q_hold);
        return app_reason(done);
    }
    case LINK_CMD_POSE:
        if (!in_workspace(c->pose)) return LINK_R_ARGUMENT;
        if (a->sv.state != SV_RUN) return LINK_R_STATE;
        memcpy(l->target, c->pose, sizeof l->target);
        l->mode = 0;
        l->playing = NULL;
        return LINK_R_OK;
    case LINK_CMD_SCENARIO: {
        if (c->arg > LINK_SCENARIO_UPLOADED
            || (c->arg < LINK_SCENARIO_UPLOADED && !l->scenarios[c->arg])) return LINK_R_ARGUMENT;
        if (c->arg == LINK_SCENARIO_UPLOADED && !l->traj_ready) return LINK_R_NO_TRAJECTORY;
        if (a->sv.state != SV_RUN) return LINK_R_STATE;
        const scenario *sc = c->arg == LINK_SCENARIO_UPLOADED ? &l->traj_sc : l->scenarios[c->arg];
        for (int i = 0; i < 6; ++i)
            if (fabs(l->q[i] - sc->xi0[i]) > 1e-3 || fabs(l->qd[i]) > 1e-3) return LINK_R_NOT_AT_START;
        l->playing = sc;
        l->play_k0 = -1;
        l->mode = 1;
        return LINK_R_OK;
    }
    case LINK_CMD_STOP:
        memcpy(l->target, l->q, sizeof l->target);
        l->mode = 0;
        l->playing = NULL;
        return LINK_R_OK;
    case LINK_CMD_RESET: {
        const int done = board_app_execute(a, k, BOARD_APP_RESET, "the link's reset");
        if (done == BOARD_APP_DONE) rest_at(l, l->start);
        return app_reason(done);
    }
    case LINK_CMD_ESTOP:
        return app_reason(board_app_execute(a, k, BOARD_APP_ESTOP, why));
    case LINK_CMD_SHUTDOWN:
        return app_reason(board_app_execute(a, k, BOARD_APP_SHUTDOWN, why));
    default:
        return LINK_R_UNKNOWN;
    }
}

/* A TRAJ_CHUNK: its reason (LINK_R_OK: stored; the last one also completes the upload). */
static int traj_chunk(link_board *l, const link_traj_chunk *c)
{
    const uint32_t total = c->total_rows, per = LINK_TRAJ_CHUNK_ROWS;
    if (total < 2 || total > LINK_TRAJ_MAX_ROWS || c->upload == 0) return LINK_R_ARGUMENT;
    const uint32_t count = (total + per - 1) / per, first = (uint32_t)c->index * per;
    if (c->count != count || c->index >= count) return LINK_R_ARGUMENT;
    if (c->rows != (total - first < per ? total - first : per)) return LINK_R_ARGUMENT;
    if (c->index == 0 && c->upload != l->traj_upload) {        /* a new upload replaces the buffer */
        if (l->playing == &l->traj_sc) return LINK_R_STATE;
        l->traj_upload = c->upload;
        l->traj_count = (uint16_t)count;
        l->traj_rows = total;
        l->traj_received = 0;
        l->traj_ready = 0;
        memset(l->traj_have, 0, sizeof l->traj_have);
    } else if (c->upload != l->traj_upload || count != l->traj_count || total != l->traj_rows) {
        return LINK_R_STALE;                                    /* of another (older) upload */
    }
    for (uint32_t i = 0; i < c->rows; ++i)
        if (!isfinite(c->row[i][0]) || !in_workspace(&c->row[i][1])) return LINK_R_ARGUMENT;
    for (uint32_t i = 0; i < c->rows; ++i) {
        l->traj_t[first + i] = c->row[i][0];
        memcpy(&l->traj_q[(first + i) * 6], &c->row[i][1], 6 * sizeof(double));
    }
    if (!l->traj_have[c->index]) { l->traj_have[c->index] = 1; l->traj_received++; }
    if (l->traj_received == l->traj_count && !l->traj_ready) {
        char err[160];
        if (scenario_from_rows(&l->traj_sc, "uploaded", STEWART_SAMPLE_TIME, (long)total, l->traj_t,
                               l->traj_q, l->traj_qd, l->traj_qdd, err, sizeof err) != SCENARIO_OK) {
            l->traj_upload = 0;                                 /* refused whole: upload again */
            l->traj_count = 0;
            return LINK_R_ARGUMENT;
        }
        l->traj_ready = 1;
    }
    return LINK_R_OK;
}

/* A LOG_REQUEST: handed to the log thread (link_board_serve_log) if the mailbox is free;
 * else dropped (the PC asks again). Its answer is LOG_CHUNKs, or a NACK. */
static void log_request(link_board *l, const link_msg *m, const struct sockaddr_in *from)
{
    const link_log_request *r = &m->u.log_request;
    if (!l->log_path || !l->log_bytes) {
        answer(l, from, m->seq, LINK_LOG_REQUEST, 0, LINK_R_NO_LOG);
        return;
    }
    if (r->chunks < 1 || r->chunks > LINK_LOG_MAX_CHUNKS) {
        answer(l, from, m->seq, LINK_LOG_REQUEST, 0, LINK_R_ARGUMENT);
        return;
    }
    if (__atomic_load_n(&l->log_pending, __ATOMIC_ACQUIRE)) return;
    l->log_offset = r->offset;
    l->log_chunks = r->chunks;
    l->log_peer = *from;
    __atomic_store_n(&l->log_pending, 1, __ATOMIC_RELEASE);
}

void link_board_serve_log(link_board *l)
{
    if (!l || !__atomic_load_n(&l->log_pending, __ATOMIC_ACQUIRE)) return;
    const uint32_t offset = l->log_offset;
    const int chunks = l->log_chunks;
    const struct sockaddr_in peer = l->log_peer;
    __atomic_store_n(&l->log_pending, 0, __ATOMIC_RELEASE);
    const uint64_t size64 = __atomic_load_n(l->log_bytes, __ATOMIC_ACQUIRE);
    const uint32_t size = size64 > UINT32_MAX ? UINT32_MAX : (uint32_t)size64;
    if (!l->log_fh) l->log_fh = fopen(l->log_path, "rb");
    FILE *fh = l->log_fh;
    static link_msg m;                   /* the log thread's only: not on its stack */
    for (int i = 0; i < chunks; ++i) {
        memset(&m, 0, sizeof m);
        m.type = LINK_LOG_CHUNK;
        link_log_chunk *c = &m.u.log_chunk;
        c->offset = offset + (uint32_t)i * LINK_LOG_CHUNK_BYTES;
        if (c->offset < offset) break;                      /* past 4 GiB */
        c->size = size;
        c->flags = __atomic_load_n(l->log_stopping, __ATOMIC_ACQUIRE) ? 1 : 0;
        uint32_t n = c->offset < size ? size - c->offset : 0;
        if (n > LINK_LOG_CHUNK_BYTES) n = LINK_LOG_CHUNK_BYTES;
        if (n) {
            if (!fh || fseek(fh, (long)c->offset, SEEK_SET) || fread(c->data, 1, n, fh) != n) {
                if (fh) clearerr(fh);
                memset(c->data, 0, sizeof c->data);
                n = 0;
                c->flags |= 2;                                 /* the file cannot be read */
            }
        }
        c->n = (uint16_t)n;
        send_to(l, &peer, &m);
        __atomic_add_fetch(&l->log_served, 1, __ATOMIC_RELAXED);
        if (n < LINK_LOG_CHUNK_BYTES) break;                  /* the end of what is on file */
    }
}

/* An answer to one of the newest probes: a round trip of the clock estimate. */
static void probe_answered(link_board *l, const link_msg *m, uint64_t rx_us)
{
    const link_heartbeat *h = &m->u.heartbeat;
    for (int i = 0; i < LINK_BOARD_PROBES; ++i) {
        if (l->probe_t_us[i] && l->probe_seq[i] == h->echo_seq && l->probe_t_us[i] == h->echo_t_us) {
            l->probe_t_us[i] = 0;                              /* one answer per probe */
            if (link_clock_add(&l->clock, h->echo_t_us, m->t_us, rx_us) == LINK_OK) {
                l->probe_answers++;
                return;
            }
            break;
        }
    }
    l->probe_unmatched++;
}

/* An IMU sample: kept unless refused (counted) by its timestamp. */
static void imu_received(link_board *l, int64_t k, const link_imu *imu, uint64_t rx_us)
{
    int age = 0;
    l->imu_received++;
    switch (link_clock_age(&l->clock, imu->taken_us, rx_us, STEWART_SAMPLE_TIME, IMU_MAX_AGE, &age)) {
    case LINK_AGE_OK: break;
    case LINK_AGE_UNSYNCED: l->imu_unsynced++; return;
    case LINK_AGE_FUTURE: l->imu_future++; return;
    default: l->imu_old++; return;
    }
    if (l->imu_period > -1000000 && (int64_t)(imu->taken_us - l->imu.taken_us) < 0) {
        l->imu_reordered++;                                    /* older than the one held */
        return;
    }
    l->imu = *imu;
    l->imu_period = k;
}

/* A PC's authenticated HELLO: answered (the board's nonce, a new session id)
 * and remembered as pending; the session starts with its first datagram
 * (session_started). At most LINK_BOARD_HELLOS_PER_PERIOD answers a period. */
static void hello(link_board *l, const link_msg *m, const struct sockaddr_in *from)
{
    if (l->hellos_this_period >= LINK_BOARD_HELLOS_PER_PERIOD) { l->rx_dropped++; return; }
    l->hellos_this_period++;
    if (m->u.hello.role != 0 || memcmp(m->u.hello.params_sha, l->sha, LINK_SHA_PREFIX)) {
        l->hello_refused++;               /* an operator's PC with other parameters: told so */
        link_msg r;
        memset(&r, 0, sizeof r);
        r.type = LINK_NACK;
        r.u.ack.seq = m->seq;
        r.u.ack.type = LINK_HELLO;
        r.u.ack.reason = LINK_R_PARAMS;
        r.session = UINT64_MAX;           /* no session: a NACK is never of the current one */
        send_to(l, from, &r);
        return;
    }
    link_msg h;
    memset(&h, 0, sizeof h);
    uint64_t id = 0;
    for (int tries = 0; tries < 4 && id == 0; ++tries)     /* 0 is "no session": 2^-64 */
        if (link_random(h.u.hello.nonce, LINK_NONCE_BYTES)
            || link_session_id(&l->key, m->u.hello.nonce, h.u.hello.nonce, &id) != LINK_OK) {
            l->tx_errors++;               /* no randomness: no session (said in the counters) */
            return;
        }
    if (id == 0 || id == UINT64_MAX) return;
    link_pending *p = &l->pending[l->pending_next];
    l->pending_next = (l->pending_next + 1) % LINK_BOARD_PENDING;
    p->session = id;
    p->from = *from;
    p->used = 1;
    h.type = LINK_HELLO;
    h.session = id;
    h.u.hello.role = 1;
    h.u.hello.version = LINK_VERSION;
    memcpy(h.u.hello.params_sha, l->sha, LINK_SHA_PREFIX);
    h.u.hello.rate_hz = (float)l->rate_hz;
    h.u.hello.timeout_periods = (uint16_t)l->timeout_periods;
    h.u.hello.decimation = (uint16_t)l->decimation;
    send_to(l, from, &h);
}

/* The first authenticated datagram of a pending session: it becomes the
 * board's, its sender the peer (the old session's datagrams are unknown
 * from now on). */
static void session_started(link_board *l, board_app *a, int64_t k, link_pending *p,
                            const struct sockaddr_in *from)
{
    __atomic_store_n(&l->session, p->session, __ATOMIC_RELAXED);
    memset(l->pending, 0, sizeof l->pending);
    l->peer = *from;
    l->have_peer = 1;
    l->window_top = 0;
    l->window_bits = 0;
    l->last_rx_seq = l->last_cmd_seq = 0;
    l->have_answer = 0;
    l->traj_upload = 0;               /* the next chunk 0 starts a new upload (a kept one stays ready) */
    l->last_rx_period = k;
    board_app_link_session(a);
    link_clock_init(&l->clock);       /* a new peer: its clock is measured afresh, */
    l->probe_period = k - LINK_BOARD_PROBE_PERIODS;   /* from this period's probe on */
    memset(l->probe_t_us, 0, sizeof l->probe_t_us);
    l->imu_period = -1000000;
    l->imu.taken_us = 0;
}

/* 1 if seq is new in the session (and marks it seen), 0 if seen before or
 * older than the window: a replay (RFC 4303's anti-replay window). */
static int fresh_seq(link_board *l, uint32_t seq)
{
    if (seq == 0) return 0;
    if (l->window_top == 0 || (int32_t)(seq - l->window_top) > 0) {
        const uint32_t ahead = l->window_top ? seq - l->window_top : 64;
        l->window_bits = ahead >= 64 ? 0 : l->window_bits << ahead;
        l->window_bits |= 1;
        l->window_top = seq;
        return 1;
    }
    const uint32_t behind = l->window_top - seq;
    if (behind >= LINK_BOARD_REPLAY_WINDOW) return 0;
    const uint64_t bit = (uint64_t)1 << behind;
    if (l->window_bits & bit) return 0;
    l->window_bits |= bit;
    return 1;
}

static int is_estop(const link_msg *m)
{
    return m->type == LINK_COMMAND && m->u.command.cmd == LINK_CMD_ESTOP;
}

/* A decoded datagram (layout and CRC checked): authenticated, then acted on. */
static void handle(link_board *l, board_app *a, int64_t k, const uint8_t *buf, size_t n,
                   const link_msg *decoded, const struct sockaddr_in *from, uint64_t rx_us)
{
    const link_msg m = *decoded;
    if (!l->key.set) { l->rx_no_key++; return; }
    if (m.type == LINK_HELLO && m.session == 0) {
        if (link_authenticate(buf, n, &l->key) != LINK_OK) { l->rx_bad_mac++; return; }
        hello(l, &m, from);
        return;
    }
    link_pending *starting = NULL;
    if (!(l->session && m.session == l->session)) {
        for (int i = 0; i < LINK_BOARD_PENDING; ++i)
            if (l->pending[i].used && l->pending[i].session == m.session) starting = &l->pending[i];
        if (!starting) { l->rx_unknown++; return; }     /* no MAC computed for a stranger */
    }
    if (link_authenticate(buf, n, &l->key) != LINK_OK) { l->rx_bad_mac++; return; }
    if (starting) session_started(l, a, k, starting, from);
    const int fresh = fresh_seq(l, m.seq);
    if (!fresh) {
        l->rx_replay++;
        if (is_estop(&m)) {               /* the safe direction: done again, never refused */
            execute(l, a, k, &m);
            answer(l, &l->peer, m.seq, LINK_COMMAND, LINK_CMD_ESTOP, LINK_R_OK);
        } else if (m.type == LINK_COMMAND && l->have_answer && m.seq == l->last_cmd_seq) {
            /* the PC's retransmission of the last COMMAND: the same answer, not executed again */
            answer(l, &l->peer, m.seq, LINK_COMMAND, l->answer.cmd, l->answer.reason);
        }
        return;
    }
    l->rx_count++;
    if ((int32_t)(m.seq - l->last_rx_seq) > 0) l->last_rx_seq = m.seq;
    if (m.type == LINK_HEARTBEAT && m.u.heartbeat.echo_t_us) {
        /* an answer to the board's probe: not answered (no ping-pong), and not
         * the PC's liveness (that is its own heartbeats and commands) */
        probe_answered(l, &m, rx_us);
        return;
    }
    l->last_rx_period = k;
    /* answers go to the peer (the address the session started from), never to
     * a datagram's source: an authentic datagram re-sent from elsewhere
     * reflects nothing */
    const struct sockaddr_in *to = &l->peer;
    if (m.type == LINK_HEARTBEAT) {
        link_msg h;
        memset(&h, 0, sizeof h);
        h.type = LINK_HEARTBEAT;
        h.u.heartbeat.echo_t_us = m.t_us;
        h.u.heartbeat.echo_seq = m.seq;
        h.u.heartbeat.rx_count = l->rx_count;
        h.u.heartbeat.rx_bad = l->rx_bad;
        send_to(l, to, &h);
    } else if (m.type == LINK_IMU) {
        imu_received(l, k, &m.u.imu, rx_us);
    } else if (m.type == LINK_TRAJ_CHUNK) {
        answer(l, to, m.seq, LINK_TRAJ_CHUNK, 0, traj_chunk(l, &m.u.traj));
    } else if (m.type == LINK_LOG_REQUEST) {
        log_request(l, &m, to);
    } else if (m.type == LINK_COMMAND) {
        if (!is_estop(&m) && (int32_t)(m.seq - l->last_cmd_seq) <= 0) {
            /* older than the newest command (reordered): not executed. An
             * E-stop is never refused as stale */
            l->rx_stale++;
            answer(l, to, m.seq, LINK_COMMAND, m.u.command.cmd, LINK_R_STALE);
            return;
        }
        if ((int32_t)(m.seq - l->last_cmd_seq) > 0) l->last_cmd_seq = m.seq;
        l->commands++;
        const int reason = execute(l, a, k, &m);
        l->have_answer = 1;
        l->answer.cmd = m.u.command.cmd;
        l->answer.reason = (uint16_t)reason;
        answer(l, to, m.seq, LINK_COMMAND, m.u.command.cmd, reason);
    }
}

/* One datagram read in a period, kept in a reservoir for the passes after the read. */
typedef struct rx_slot {
    uint8_t buf[LINK_MAX_DATAGRAM];
    size_t n;
    struct sockaddr_in from;
    uint64_t rx_us;
    int order;                            /* its place in the period's arrivals */
} rx_slot;

/* the loop's only (not on its stack): E-stop candidates, the others */
static rx_slot estop_slots[LINK_BOARD_MAX_ESTOPS], rx_slots[LINK_BOARD_MAX_RX];

static uint64_t next_random(link_board *l)       /* xorshift64*: which datagrams a flood leaves */
{
    uint64_t x = l->rng ? l->rng : 0x9E3779B97F4A7C15ull;
    x ^= x >> 12;
    x ^= x << 25;
    x ^= x >> 27;
    l->rng = x;
    return x * 0x2545F4914F6CDD1Dull;
}

/* Reservoir sampling (Vitter's algorithm R): the slot for the seen-th
 * candidate of a reservoir of cap (seen counted from 0), or -1 (dropped).
 * Every candidate of the period is kept with the same probability, so a flood
 * cannot push the operator's datagrams out by coming first or last. */
static int reservoir_slot(link_board *l, int seen, int cap)
{
    if (seen < cap) return seen;
    const int j = (int)(next_random(l) % (uint64_t)(seen + 1));
    return j < cap ? j : -1;
}

static void keep(rx_slot *slot, const uint8_t *buf, size_t n, const struct sockaddr_in *from,
                 uint64_t rx_us, int order)
{
    memcpy(slot->buf, buf, n);
    slot->n = n;
    slot->from = *from;
    slot->rx_us = rx_us;
    slot->order = order;
}

static void handle_slot(link_board *l, board_app *a, int64_t k, const rx_slot *s)
{
    static link_msg m;
    if (link_decode(s->buf, s->n, &m) == LINK_OK) handle(l, a, k, s->buf, s->n, &m, &s->from, s->rx_us);
}

/* A datagram's receipt time (CLOCK_MONOTONIC, us): the kernel's stamp
 * (SCM_TIMESTAMPNS, realtime: less realtime_ahead), else the time it was read. */
static uint64_t receipt_us(struct msghdr *mh, uint64_t read_us, int64_t realtime_ahead)
{
    /* read_us: the monotonic time just after recvmsg returned it, never before
     * its arrival (the poll's start would be, for a datagram that came during
     * the drain: an IMU reading "from the future", a probe's round trip too
     * short for its bound) */
    uint64_t rx_us = read_us;
    for (struct cmsghdr *c = CMSG_FIRSTHDR(mh); c; c = CMSG_NXTHDR(mh, c)) {
        if (c->cmsg_level != SOL_SOCKET || c->cmsg_type != SCM_TIMESTAMPNS) continue;
        struct timespec ts;
        memcpy(&ts, CMSG_DATA(c), sizeof ts);
        const uint64_t rt = (uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u;
        const uint64_t mono = rt - (uint64_t)realtime_ahead;
        if (mono <= read_us) rx_us = mono;              /* a realtime step: the read's */
    }
    return rx_us;
}

/* A datagram of a session the board knows (its own, a pending one, or a
 * HELLO outside any): a stranger's costs no MAC and takes no slot. */
static int session_known(const link_board *l, const link_msg *m)
{
    int known = m->type == LINK_HELLO && m->session == 0;
    known |= l->session && m->session == l->session;
    for (int j = 0; !known && j < LINK_BOARD_PENDING; ++j)
        known = l->pending[j].used && l->pending[j].session == m->session;
    return known;
}

/* The reservoir's datagrams other than E-stops handled in the order they came
 * (a few: insertion sort). */
static void handle_in_order(link_board *l, board_app *a, int64_t k, int n_others)
{
    for (int i = 1; i < n_others; ++i) {
        for (int j = i; j > 0 && rx_slots[j].order < rx_slots[j - 1].order; --j) {
            static rx_slot t;
            t = rx_slots[j];
            rx_slots[j] = rx_slots[j - 1];
            rx_slots[j - 1] = t;
        }
    }
    for (int i = 0; i < n_others; ++i) handle_slot(l, a, k, &rx_slots[i]);
}

/* Every LINK_BOARD_PROBE_PERIODS periods with a peer, a HEARTBEAT that probes
 * the PC's clock. */
static void probe_clock(link_board *l, int64_t k)
{
    if (!(l->have_peer && k - l->probe_period >= LINK_BOARD_PROBE_PERIODS)) return;
    link_msg p;
    memset(&p, 0, sizeof p);
    p.type = LINK_HEARTBEAT;
    p.u.heartbeat.rx_count = l->rx_count;
    p.u.heartbeat.rx_bad = l->rx_bad;
    send_to(l, &l->peer, &p);
    const int slot = (int)(l->probes++ % LINK_BOARD_PROBES);
    l->probe_seq[slot] = p.seq;
    l->probe_t_us[slot] = p.t_us;
    l->probe_period = k;
}

void link_board_poll(link_board *l, board_app *a, const rt_tick *tick)
{
    const int64_t k = tick->period;
    const uint32_t lat = tick->latency_ns > 0 ? (uint32_t)(tick->latency_ns / 1000) : 0;
    if (lat > l->latency_max_us) l->latency_max_us = lat;
    const uint64_t poll_us = now_us();
    /* CLOCK_REALTIME - CLOCK_MONOTONIC now: the kernel's receipt times are realtime */
    const int64_t realtime_ahead = (int64_t)(clock_us(CLOCK_REALTIME) - poll_us);
    l->hellos_this_period = 0;
    /* Drain the socket (at most LINK_BOARD_MAX_READ), so that under a flood its
     * queue stays short and nothing waits more than a period. E-stop
     * candidates and the others go into two reservoirs (LINK_BOARD_MAX_ESTOPS,
     * LINK_BOARD_MAX_RX: what the period's MAC budget allows); the E-stops
     * are authenticated and acted on first, then the others in the order they
     * came; what a flood leaves out is counted as dropped. */
    static uint8_t cur[LINK_MAX_DATAGRAM];
    static link_msg m;
    int estops = 0, others = 0, n_read = 0;
    for (; n_read < LINK_BOARD_MAX_READ; ++n_read) {
        struct sockaddr_in from;
        union { char b[CMSG_SPACE(sizeof(struct timespec))]; struct cmsghdr align; } ctl;
        struct iovec iov = {cur, sizeof cur};
        struct msghdr mh;
        memset(&mh, 0, sizeof mh);
        mh.msg_name = &from;
        mh.msg_namelen = sizeof from;
        mh.msg_iov = &iov;
        mh.msg_iovlen = 1;
        mh.msg_control = ctl.b;
        mh.msg_controllen = sizeof ctl.b;
        const ssize_t n = recvmsg(l->fd, &mh, MSG_DONTWAIT);
        if (n < 0) break;                                   /* EAGAIN: nothing more this period */
        if (mh.msg_namelen != sizeof from || from.sin_family != AF_INET
            || (mh.msg_flags & MSG_TRUNC)) { l->rx_bad++; continue; }
        const uint64_t rx_us = receipt_us(&mh, now_us(), realtime_ahead);
        if (link_decode(cur, (size_t)n, &m) != LINK_OK) { l->rx_bad++; continue; }
        if (!l->key.set) { l->rx_no_key++; continue; }
        if (!session_known(l, &m)) { l->rx_unknown++; continue; }
        const int estop = is_estop(&m);
        int *seen = estop ? &estops : &others;
        const int slot = reservoir_slot(l, *seen, estop ? LINK_BOARD_MAX_ESTOPS : LINK_BOARD_MAX_RX);
        if (*seen >= (estop ? LINK_BOARD_MAX_ESTOPS : LINK_BOARD_MAX_RX)) l->rx_dropped++;
        (*seen)++;
        if (slot >= 0) keep(estop ? &estop_slots[slot] : &rx_slots[slot], cur, (size_t)n, &from,
                            rx_us, n_read);
    }
    if (n_read == LINK_BOARD_MAX_READ) l->rx_drained_short++;      /* more may wait: a flood */
    const int n_estops = estops < LINK_BOARD_MAX_ESTOPS ? estops : LINK_BOARD_MAX_ESTOPS;
    for (int i = 0; i < n_estops; ++i) handle_slot(l, a, k, &estop_slots[i]);
    handle_in_order(l, a, k, others < LINK_BOARD_MAX_RX ? others : LINK_BOARD_MAX_RX);
    board_app_link_alive(a, k - l->last_rx_period <= l->timeout_periods);
    probe_clock(l, k);
}

void link_board_sensors(link_board *l, int64_t k, board_sensors *s)
{
    if (!l->imu_from_link) return;
    int age = 0;                          /* the held reading's age now, on the board's clock */
    const int fresh = k - l->imu_period <= STEWART_BOARD_IMU_TIMEOUT_PERIODS
        && link_clock_age(&l->clock, l->imu.taken_us, now_us(), STEWART_SAMPLE_TIME,
                          IMU_MAX_AGE, &age) == LINK_AGE_OK;
    if (fresh) s->age[1] = age;
    for (int i = 0; i < 3; ++i) {
        s->y[6 + i] = fresh ? l->imu.euler[i] : NAN;
        s->y[9 + i] = fresh ? l->imu.rates[i] : NAN;
        s->channel_ok[6 + i] = s->channel_ok[9 + i] = fresh;
    }
}

void link_board_publish(link_board *l, board_app *a, const rt_tick *tick, const board_sensors *s,
                        const double q[6], const double qd[6], const double qdd[6],
                        const board_command *cmd)
{
    if (!l->have_peer || tick->period % l->decimation) return;
    link_msg m = {.type = LINK_TELEMETRY};
    link_telemetry *t = &m.u.telemetry;
    *t = (link_telemetry){
        .t = a->log_t,
        .period = tick->period,
        .state = (uint8_t)a->sv.state,
        .fault = (uint8_t)a->sv.fault,
        .mode = (uint8_t)l->mode,
        .flags = (uint8_t)((a->link_used ? LINK_F_USED : 0) | (a->link_ok ? LINK_F_OK : 0)
                           | (a->io->truth ? LINK_F_TRUTH : 0)),
        .status = a->last_status,
        .misses = (uint32_t)a->sv.misses,
        .latency_us = tick->latency_ns > 0 ? (uint32_t)(tick->latency_ns / 1000) : 0,
        .latency_max_us = l->latency_max_us,
        .rx_bad = l->rx_bad,
        .last_cmd_seq = l->last_cmd_seq,
        .rx_bad_mac = l->rx_bad_mac,
        .rx_replay = l->rx_replay,
        .rx_unknown = l->rx_unknown + l->rx_no_key,
        .rx_dropped = l->rx_dropped,
    };
    stewart_controller_estimate(&a->ctrl, t->estimate);
    memcpy(t->y, s->y, sizeof t->y);
    memcpy(t->ref, q, 6 * sizeof(double));
    memcpy(t->ref + 6, qd, 6 * sizeof(double));
    memcpy(t->ref + 12, qdd, 6 * sizeof(double));
    memcpy(t->force, cmd->force, sizeof t->force);
    memcpy(t->duty, cmd->duty, sizeof t->duty);
    send_to(l, &l->peer, &m);
}

int link_board_reference(void *ctx, int64_t k, double q[6], double qd[6], double qdd[6])
{
    link_board *l = ctx;
    if (l->mode == 1 && l->playing) {
        if (l->play_k0 < 0) l->play_k0 = k;
        const long i = (long)(k - l->play_k0);
        double t, sq[6], sqd[6], sqdd[6];
        if (i < l->playing->n && scenario_sample(l->playing, i, &t, sq, sqd, sqdd) == SCENARIO_OK
            && (l->playing != &l->traj_sc || in_workspace(sq))) {  /* an upload: each sample checked */
            memcpy(l->q, sq, sizeof l->q);
            memcpy(l->qd, sqd, sizeof l->qd);
            memcpy(l->qdd, sqdd, sizeof l->qdd);
            memcpy(q, l->q, sizeof l->q);
            memcpy(qd, l->qd, sizeof l->qd);
            memcpy(qdd, l->qdd, sizeof l->qdd);
            return 0;
        }
        if (i < l->playing->n) l->traj_stopped++;       /* outside the limits: stop there */
        memcpy(l->target, l->q, sizeof l->target);     /* the end: rest at its last pose */
        l->mode = 0;
        l->playing = NULL;
    }
    const double dt = STEWART_SAMPLE_TIME, wn = l->wn;
    for (int i = 0; i < 6; ++i) {
        l->qdd[i] = wn * wn * (l->target[i] - l->q[i]) - 2.0 * wn * l->qd[i];
        l->qd[i] += dt * l->qdd[i];
        l->q[i] += dt * l->qd[i];
    }
    memcpy(q, l->q, sizeof l->q);
    memcpy(qd, l->qd, sizeof l->qd);
    memcpy(qdd, l->qdd, sizeof l->qdd);
    return 0;
}
