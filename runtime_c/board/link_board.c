/* The board's end of the PC link: see link_board.h and docs/link.md. */
#define _POSIX_C_SOURCE 200809L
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

#include "stewart.h"
#include <stewart/stewart_params.h>
#include "stewart_board_config.h"

static uint64_t now_us(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u;
}

static int hexval(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

int link_board_open(link_board *l, const char *spec, int timeout_periods, int decimation,
                    const double start_pose[6], double rate_hz, char *err, size_t size)
{
    memset(l, 0, sizeof *l);
    l->fd = -1;
    char host[256] = "127.0.0.1";
    const char *colon = strrchr(spec, ':'), *port_s = spec;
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
    return 0;
}

void link_board_close(link_board *l)
{
    if (l && l->fd >= 0) close(l->fd);
    if (l) l->fd = -1;
}

static void send_to(link_board *l, const struct sockaddr_in *to, link_msg *m)
{
    uint8_t buf[LINK_MAX_DATAGRAM];
    size_t len;
    m->seq = ++l->tx_seq;
    m->t_us = now_us();
    if (link_encode(m, buf, sizeof buf, &len) != LINK_OK
        || sendto(l->fd, buf, len, MSG_DONTWAIT, (const struct sockaddr *)to, sizeof *to) < 0)
        l->tx_errors++;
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
    double s[6], w[stewart_leg_lengths_SZ_W];
    const double *arg[stewart_leg_lengths_SZ_ARG] = {q};
    double *res[stewart_leg_lengths_SZ_RES] = {s};
    if (stewart_leg_lengths(arg, res, NULL, w, 0)) return 0;
    for (int i = 0; i < 6; ++i)
        if (!(s[i] >= STEWART_BOARD_LEG_MIN_LENGTH && s[i] <= STEWART_BOARD_LEG_MAX_LENGTH)) return 0;
    return 1;
}

/* A new COMMAND: its reason (LINK_R_OK: done). */
static int execute(link_board *l, board_app *a, int64_t k, const link_msg *m)
{
    const link_command *c = &m->u.command;
    supervisor *sv = &a->sv;
    char why[SV_REASON_MAX];
    snprintf(why, sizeof why, "the link's command %u (seq %lu)", (unsigned)c->cmd, (unsigned long)m->seq);
    switch (c->cmd) {
    case LINK_CMD_HOLD: {
        if (sv->state != SV_RUN) return LINK_R_STATE;
        double xi_hat[12];
        stewart_controller_estimate(&a->ctrl, xi_hat);
        memcpy(a->q_hold, xi_hat, sizeof a->q_hold);
        a->hold_start = k;
        sv_apply(sv, SV_EV_HOLD, k, "the link's hold");
        return LINK_R_OK;
    }
    case LINK_CMD_RESUME:
        if (sv->state != SV_HOLD || a->stop) return LINK_R_STATE;
        sv_apply(sv, SV_EV_RESUME, k, "the link's resume");
        a->run_start = k;
        rest_at(l, a->q_hold);
        return LINK_R_OK;
    case LINK_CMD_POSE:
        if (!in_workspace(c->pose)) return LINK_R_ARGUMENT;
        if (sv->state != SV_RUN) return LINK_R_STATE;
        memcpy(l->target, c->pose, sizeof l->target);
        l->mode = 0;
        l->playing = NULL;
        return LINK_R_OK;
    case LINK_CMD_SCENARIO: {
        if (c->arg > 2 || !l->scenarios[c->arg]) return LINK_R_ARGUMENT;
        if (sv->state != SV_RUN) return LINK_R_STATE;
        const scenario *sc = l->scenarios[c->arg];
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
    case LINK_CMD_RESET:
        if (sv->state != SV_FAULT) return LINK_R_STATE;
        if (a->link_used && !a->link_ok) return LINK_R_STATE;
        sv_apply(sv, SV_EV_RESET, k, "the link's reset");
        a->started = 0;
        a->run_start = a->hold_start = a->homing_deadline = -1;
        stewart_controller_reset(&a->ctrl);
        homing_init(&a->home, a->sc->xi0, a->rate_hz);
        rest_at(l, l->start);
        return LINK_R_OK;
    case LINK_CMD_ESTOP:
        sv_fault(sv, SV_SRC_ESTOP, k, why);
        a->io->safe(a->io);
        return LINK_R_OK;
    case LINK_CMD_SHUTDOWN:
        a->signals[1] = SIGTERM;
        a->signals[0]++;
        return LINK_R_OK;
    default:
        return LINK_R_UNKNOWN;
    }
}

static int same_peer(const link_board *l, const struct sockaddr_in *from)
{
    return l->have_peer && l->peer.sin_addr.s_addr == from->sin_addr.s_addr
        && l->peer.sin_port == from->sin_port;
}

static void handle(link_board *l, board_app *a, int64_t k, const uint8_t *buf, size_t n,
                   const struct sockaddr_in *from)
{
    link_msg m;
    const int st = link_decode(buf, n, &m);
    if (st == LINK_ERR_VERSION && m.type == LINK_HELLO) {
        answer(l, from, m.seq, LINK_HELLO, 0, LINK_R_VERSION);
        return;
    }
    if (st != LINK_OK) { l->rx_bad++; return; }
    if (m.type == LINK_HELLO) {
        if (m.u.hello.role != 0 || memcmp(m.u.hello.params_sha, l->sha, LINK_SHA_PREFIX)) {
            answer(l, from, m.seq, LINK_HELLO, 0, LINK_R_PARAMS);
            return;
        }
        l->peer = *from;
        l->have_peer = 1;
        l->last_rx_seq = l->last_cmd_seq = m.seq;
        l->have_answer = 0;
        l->last_rx_period = k;
        l->rx_count++;
        a->link_used = 1;
        a->link_ok = 1;
        link_msg h;
        memset(&h, 0, sizeof h);
        h.type = LINK_HELLO;
        h.u.hello.role = 1;
        h.u.hello.version = LINK_VERSION;
        memcpy(h.u.hello.params_sha, l->sha, LINK_SHA_PREFIX);
        h.u.hello.rate_hz = (float)l->rate_hz;
        h.u.hello.timeout_periods = (uint16_t)l->timeout_periods;
        h.u.hello.decimation = (uint16_t)l->decimation;
        send_to(l, from, &h);
        return;
    }
    if (!same_peer(l, from)) {
        if (m.type == LINK_COMMAND) answer(l, from, m.seq, LINK_COMMAND, m.u.command.cmd, LINK_R_NO_HELLO);
        return;
    }
    l->rx_count++;
    l->last_rx_period = k;
    if ((int32_t)(m.seq - l->last_rx_seq) > 0) l->last_rx_seq = m.seq;
    if (m.type == LINK_HEARTBEAT) {
        link_msg h;
        memset(&h, 0, sizeof h);
        h.type = LINK_HEARTBEAT;
        h.u.heartbeat.echo_t_us = m.t_us;
        h.u.heartbeat.echo_seq = m.seq;
        h.u.heartbeat.rx_count = l->rx_count;
        h.u.heartbeat.rx_bad = l->rx_bad;
        send_to(l, from, &h);
    } else if (m.type == LINK_IMU) {
        l->imu = m.u.imu;
        l->imu_period = k;
    } else if (m.type == LINK_COMMAND) {
        if (l->have_answer && m.seq == l->last_cmd_seq) {       /* a duplicate: the same answer */
            answer(l, from, m.seq, LINK_COMMAND, l->answer.cmd, l->answer.reason);
            return;
        }
        if ((int32_t)(m.seq - l->last_cmd_seq) <= 0) {          /* older than the newest: not executed */
            l->rx_stale++;
            answer(l, from, m.seq, LINK_COMMAND, m.u.command.cmd, LINK_R_STALE);
            return;
        }
        l->last_cmd_seq = m.seq;
        l->commands++;
        const int reason = execute(l, a, k, &m);
        l->have_answer = 1;
        l->answer.cmd = m.u.command.cmd;
        l->answer.reason = (uint16_t)reason;
        answer(l, from, m.seq, LINK_COMMAND, m.u.command.cmd, reason);
    }
}

void link_board_poll(link_board *l, board_app *a, const rt_tick *tick)
{
    const int64_t k = tick->period;
    const uint32_t lat = tick->latency_ns > 0 ? (uint32_t)(tick->latency_ns / 1000) : 0;
    if (lat > l->latency_max_us) l->latency_max_us = lat;
    for (int i = 0; i < LINK_BOARD_MAX_RX; ++i) {
        uint8_t buf[LINK_MAX_DATAGRAM + 1];
        struct sockaddr_in from;
        socklen_t flen = sizeof from;
        const ssize_t n = recvfrom(l->fd, buf, sizeof buf, MSG_DONTWAIT, (struct sockaddr *)&from, &flen);
        if (n < 0) break;                                   /* EAGAIN: nothing more this period */
        if (flen != sizeof from || from.sin_family != AF_INET) { l->rx_bad++; continue; }
        handle(l, a, k, buf, (size_t)n, &from);
    }
    if (a->link_used) a->link_ok = k - l->last_rx_period <= l->timeout_periods;
}

void link_board_sensors(link_board *l, int64_t k, board_sensors *s)
{
    if (!l->imu_from_link) return;
    const int fresh = k - l->imu_period <= STEWART_BOARD_IMU_TIMEOUT_PERIODS;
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
    link_msg m;
    memset(&m, 0, sizeof m);
    m.type = LINK_TELEMETRY;
    link_telemetry *t = &m.u.telemetry;
    t->t = a->log_t;
    t->period = tick->period;
    t->state = (uint8_t)a->sv.state;
    t->fault = (uint8_t)a->sv.fault;
    t->mode = (uint8_t)l->mode;
    t->flags = (uint8_t)((a->link_used ? LINK_F_USED : 0) | (a->link_ok ? LINK_F_OK : 0)
                         | (a->io->truth ? LINK_F_TRUTH : 0));
    t->status = a->last_status;
    t->misses = (uint32_t)a->sv.misses;
    t->latency_us = tick->latency_ns > 0 ? (uint32_t)(tick->latency_ns / 1000) : 0;
    t->latency_max_us = l->latency_max_us;
    t->rx_bad = l->rx_bad;
    t->last_cmd_seq = l->last_cmd_seq;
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
        double t;
        if (i < l->playing->n && scenario_sample(l->playing, i, &t, l->q, l->qd, l->qdd) == SCENARIO_OK) {
            memcpy(q, l->q, sizeof l->q);
            memcpy(qd, l->qd, sizeof l->qd);
            memcpy(qdd, l->qdd, sizeof l->qdd);
            return 0;
        }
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
