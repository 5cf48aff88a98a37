/* The PC link's codec: see link.h and docs/link.md. */
#include "link.h"

#include <string.h>

uint16_t link_crc16(const uint8_t *p, size_t n)
{
    uint16_t crc = 0xFFFFu;
    if (!p) return crc;
    for (size_t i = 0; i < n; ++i) {
        crc ^= p[i];
        for (int b = 0; b < 8; ++b) crc = (uint16_t)((crc & 1u) ? (crc >> 1) ^ 0x8408u : crc >> 1);
    }
    return crc;
}

size_t link_payload_size(int type)
{
    switch (type) {
    case LINK_HELLO: return 36;
    case LINK_HEARTBEAT: return 20;
    case LINK_COMMAND: return 52;
    case LINK_ACK: case LINK_NACK: return 8;
    case LINK_TELEMETRY: return 492;
    case LINK_IMU: return 56;
    case LINK_TRAJ_CHUNK: return 908;
    case LINK_LOG_REQUEST: return 8;
    case LINK_LOG_CHUNK: return 1036;
    default: return 0;
    }
}

/* a cursor over a buffer whose size has been checked before */
typedef struct cur { uint8_t *p; const uint8_t *r; } cur;

static void w8(cur *c, uint8_t v) { *c->p++ = v; }
static void w16(cur *c, uint16_t v) { w8(c, (uint8_t)v); w8(c, (uint8_t)(v >> 8)); }
static void w32(cur *c, uint32_t v) { w16(c, (uint16_t)v); w16(c, (uint16_t)(v >> 16)); }
static void w64(cur *c, uint64_t v) { w32(c, (uint32_t)v); w32(c, (uint32_t)(v >> 32)); }
static void wf32(cur *c, float v) { uint32_t u; memcpy(&u, &v, 4); w32(c, u); }
static void wf64(cur *c, double v) { uint64_t u; memcpy(&u, &v, 8); w64(c, u); }
static void wf64n(cur *c, const double *v, int n) { for (int i = 0; i < n; ++i) wf64(c, v[i]); }

static uint8_t r8(cur *c) { return *c->r++; }
static uint16_t r16(cur *c) { uint16_t lo = r8(c); return (uint16_t)(lo | (uint16_t)r8(c) << 8); }
static uint32_t r32(cur *c) { uint32_t lo = r16(c); return lo | (uint32_t)r16(c) << 16; }
static uint64_t r64(cur *c) { uint64_t lo = r32(c); return lo | (uint64_t)r32(c) << 32; }
static float rf32(cur *c) { uint32_t u = r32(c); float v; memcpy(&v, &u, 4); return v; }
static double rf64(cur *c) { uint64_t u = r64(c); double v; memcpy(&v, &u, 8); return v; }
static void rf64n(cur *c, double *v, int n) { for (int i = 0; i < n; ++i) v[i] = rf64(c); }

int link_encode(const link_msg *m, const link_mac_key *key, uint8_t *buf, size_t size, size_t *len)
{
    if (!m || !buf || !len || !key || !key->set) return LINK_ERR_ARGUMENT;
    const size_t pl = link_payload_size(m->type);
    if (!pl) return LINK_ERR_ARGUMENT;
    if (size < LINK_OVERHEAD + pl) return LINK_ERR_SPACE;
    cur c = {buf, NULL};
    w16(&c, LINK_MAGIC);
    w8(&c, LINK_VERSION);
    w8(&c, m->type);
    w32(&c, m->seq);
    w64(&c, m->t_us);
    w64(&c, m->session);
    w16(&c, (uint16_t)pl);
    switch (m->type) {
    case LINK_HELLO: {
        const link_hello *h = &m->u.hello;
        w8(&c, h->role); w8(&c, h->version); w16(&c, h->reserved);
        for (int i = 0; i < LINK_SHA_PREFIX; ++i) w8(&c, h->params_sha[i]);
        wf32(&c, h->rate_hz); w16(&c, h->timeout_periods); w16(&c, h->decimation);
        for (int i = 0; i < LINK_NONCE_BYTES; ++i) w8(&c, h->nonce[i]);
        break;
    }
    case LINK_HEARTBEAT: {
        const link_heartbeat *h = &m->u.heartbeat;
        w64(&c, h->echo_t_us); w32(&c, h->echo_seq); w32(&c, h->rx_count); w32(&c, h->rx_bad);
        break;
    }
    case LINK_COMMAND: {
        const link_command *k = &m->u.command;
        w8(&c, k->cmd); w8(&c, k->arg); w16(&c, k->reserved); wf64n(&c, k->pose, 6);
        break;
    }
    case LINK_ACK: case LINK_NACK: {
        const link_ack *a = &m->u.ack;
        w32(&c, a->seq); w8(&c, a->type); w8(&c, a->cmd); w16(&c, a->reason);
        break;
    }
    case LINK_TELEMETRY: {
        const link_telemetry *t = &m->u.telemetry;
        wf64(&c, t->t); w64(&c, (uint64_t)t->period);
        w8(&c, t->state); w8(&c, t->fault); w8(&c, t->mode); w8(&c, t->flags);
        w32(&c, (uint32_t)t->status); w32(&c, t->misses); w32(&c, t->latency_us);
        w32(&c, t->latency_max_us); w32(&c, t->rx_bad); w32(&c, t->last_cmd_seq);
        w32(&c, t->rx_bad_mac); w32(&c, t->rx_replay); w32(&c, t->rx_unknown); w32(&c, t->rx_dropped);
        wf64n(&c, t->estimate, 12); wf64n(&c, t->y, 12); wf64n(&c, t->ref, 18);
        wf64n(&c, t->force, 6); wf64n(&c, t->duty, 6);
        break;
    }
    case LINK_IMU:
        w64(&c, m->u.imu.taken_us); wf64n(&c, m->u.imu.euler, 3); wf64n(&c, m->u.imu.rates, 3);
        break;
    case LINK_TRAJ_CHUNK: {
        const link_traj_chunk *k = &m->u.traj;
        w16(&c, k->upload); w16(&c, k->index); w16(&c, k->count); w16(&c, k->rows);
        w32(&c, k->total_rows); wf64n(&c, &k->row[0][0], LINK_TRAJ_CHUNK_ROWS * 7);
        break;
    }
    case LINK_LOG_REQUEST:
        w32(&c, m->u.log_request.offset); w16(&c, m->u.log_request.chunks);
        w16(&c, m->u.log_request.reserved);
        break;
    case LINK_LOG_CHUNK: {
        const link_log_chunk *k = &m->u.log_chunk;
        w32(&c, k->offset); w32(&c, k->size); w16(&c, k->n); w8(&c, k->flags); w8(&c, k->reserved);
        memcpy(c.p, k->data, LINK_LOG_CHUNK_BYTES);
        c.p += LINK_LOG_CHUNK_BYTES;
        break;
    }
    default: return LINK_ERR_ARGUMENT;
    }
    if ((size_t)(c.p - buf) != LINK_HEADER_SIZE + pl) return LINK_ERR_ARGUMENT;  /* never */
    if (link_mac_tag(key, buf, LINK_HEADER_SIZE + pl, c.p)) return LINK_ERR_ARGUMENT;
    c.p += LINK_TAG_BYTES;
    w16(&c, link_crc16(buf, LINK_HEADER_SIZE + pl + LINK_TAG_BYTES));
    *len = LINK_OVERHEAD + pl;
    return LINK_OK;
}

int link_decode(const uint8_t *buf, size_t len, link_msg *m)
{
    if (!m) return LINK_ERR_ARGUMENT;
    memset(m, 0, sizeof *m);
    if (!buf) return LINK_ERR_ARGUMENT;
    if (len < 16) return LINK_ERR_SHORT;  /* magic .. t_us: what every version shares */
    cur c = {NULL, buf};
    if (r16(&c) != LINK_MAGIC) return LINK_ERR_MAGIC;
    const uint8_t version = r8(&c), type = r8(&c);
    const uint32_t seq = r32(&c);
    const uint64_t t_us = r64(&c);
    if (version != LINK_VERSION) {       /* another layout past t_us (version 2: len at 16) */
        m->version = version;
        m->type = type;
        m->seq = seq;
        m->t_us = t_us;
        return LINK_ERR_VERSION;
    }
    if (len < LINK_OVERHEAD) return LINK_ERR_SHORT;
    const uint64_t session = r64(&c);
    const size_t pl = r16(&c);
    if (len < LINK_OVERHEAD + pl) return LINK_ERR_SHORT;
    if (len > LINK_OVERHEAD + pl) return LINK_ERR_LENGTH;
    const size_t at_crc = LINK_HEADER_SIZE + pl + LINK_TAG_BYTES;
    const uint16_t crc = (uint16_t)(buf[at_crc] | buf[at_crc + 1] << 8);
    if (crc != link_crc16(buf, at_crc)) return LINK_ERR_CRC;
    m->version = version;
    m->type = type;
    m->seq = seq;
    m->t_us = t_us;
    m->session = session;
    memcpy(m->tag, buf + LINK_HEADER_SIZE + pl, LINK_TAG_BYTES);
    const size_t want = link_payload_size(type);
    if (!want) return LINK_ERR_TYPE;
    if (pl != want) return LINK_ERR_LENGTH;
    switch (type) {
    case LINK_HELLO: {
        link_hello *h = &m->u.hello;
        h->role = r8(&c); h->version = r8(&c); h->reserved = r16(&c);
        for (int i = 0; i < LINK_SHA_PREFIX; ++i) h->params_sha[i] = r8(&c);
        h->rate_hz = rf32(&c); h->timeout_periods = r16(&c); h->decimation = r16(&c);
        for (int i = 0; i < LINK_NONCE_BYTES; ++i) h->nonce[i] = r8(&c);
        break;
    }
    case LINK_HEARTBEAT: {
        link_heartbeat *h = &m->u.heartbeat;
        h->echo_t_us = r64(&c); h->echo_seq = r32(&c); h->rx_count = r32(&c); h->rx_bad = r32(&c);
        break;
    }
    case LINK_COMMAND: {
        link_command *k = &m->u.command;
        k->cmd = r8(&c); k->arg = r8(&c); k->reserved = r16(&c); rf64n(&c, k->pose, 6);
        break;
    }
    case LINK_ACK: case LINK_NACK: {
        link_ack *a = &m->u.ack;
        a->seq = r32(&c); a->type = r8(&c); a->cmd = r8(&c); a->reason = r16(&c);
        break;
    }
    case LINK_TELEMETRY: {
        link_telemetry *t = &m->u.telemetry;
        t->t = rf64(&c); t->period = (int64_t)r64(&c);
        t->state = r8(&c); t->fault = r8(&c); t->mode = r8(&c); t->flags = r8(&c);
        t->status = (int32_t)r32(&c); t->misses = r32(&c); t->latency_us = r32(&c);
        t->latency_max_us = r32(&c); t->rx_bad = r32(&c); t->last_cmd_seq = r32(&c);
        t->rx_bad_mac = r32(&c); t->rx_replay = r32(&c); t->rx_unknown = r32(&c);
        t->rx_dropped = r32(&c);
        rf64n(&c, t->estimate, 12); rf64n(&c, t->y, 12); rf64n(&c, t->ref, 18);
        rf64n(&c, t->force, 6); rf64n(&c, t->duty, 6);
        break;
    }
    case LINK_IMU:
        m->u.imu.taken_us = r64(&c); rf64n(&c, m->u.imu.euler, 3); rf64n(&c, m->u.imu.rates, 3);
        break;
    case LINK_TRAJ_CHUNK: {
        link_traj_chunk *k = &m->u.traj;
        k->upload = r16(&c); k->index = r16(&c); k->count = r16(&c); k->rows = r16(&c);
        k->total_rows = r32(&c); rf64n(&c, &k->row[0][0], LINK_TRAJ_CHUNK_ROWS * 7);
        break;
    }
    case LINK_LOG_REQUEST:
        m->u.log_request.offset = r32(&c); m->u.log_request.chunks = r16(&c);
        m->u.log_request.reserved = r16(&c);
        break;
    case LINK_LOG_CHUNK: {
        link_log_chunk *k = &m->u.log_chunk;
        k->offset = r32(&c); k->size = r32(&c); k->n = r16(&c); k->flags = r8(&c); k->reserved = r8(&c);
        memcpy(k->data, c.r, LINK_LOG_CHUNK_BYTES);
        c.r += LINK_LOG_CHUNK_BYTES;
        break;
    }
    default: return LINK_ERR_TYPE;
    }
    return LINK_OK;
}

int link_authenticate(const uint8_t *buf, size_t len, const link_mac_key *key)
{
    if (!buf || len < LINK_OVERHEAD) return LINK_ERR_MAC;
    const size_t signed_bytes = len - LINK_TAG_BYTES - 2;
    return link_mac_verify(key, buf, signed_bytes, buf + signed_bytes) ? LINK_ERR_MAC : LINK_OK;
}

int link_session_id(const link_mac_key *key, const uint8_t nonce_pc[LINK_NONCE_BYTES],
                    const uint8_t nonce_board[LINK_NONCE_BYTES], uint64_t *session)
{
    static const char label[] = "stewart-link-session";
    uint8_t in[sizeof label - 1 + 2 * LINK_NONCE_BYTES], tag[LINK_TAG_BYTES];
    if (!nonce_pc || !nonce_board || !session) return LINK_ERR_ARGUMENT;
    memcpy(in, label, sizeof label - 1);
    memcpy(in + sizeof label - 1, nonce_pc, LINK_NONCE_BYTES);
    memcpy(in + sizeof label - 1 + LINK_NONCE_BYTES, nonce_board, LINK_NONCE_BYTES);
    if (link_mac_tag(key, in, sizeof in, tag)) return LINK_ERR_ARGUMENT;
    uint64_t id = 0;
    for (int i = 7; i >= 0; --i) id = id << 8 | tag[i];
    *session = id;
    return LINK_OK;
}

const char *link_status_name(int status)
{
    switch (status) {
    case LINK_OK: return "ok";
    case LINK_ERR_ARGUMENT: return "argument";
    case LINK_ERR_SPACE: return "space";
    case LINK_ERR_SHORT: return "short";
    case LINK_ERR_MAGIC: return "magic";
    case LINK_ERR_VERSION: return "version";
    case LINK_ERR_CRC: return "crc";
    case LINK_ERR_TYPE: return "type";
    case LINK_ERR_LENGTH: return "length";
    case LINK_ERR_MAC: return "mac";
    default: return "?";
    }
}

/* ---- the peer's clock ---- */

void link_clock_init(link_clock *c)
{
    if (c) memset(c, 0, sizeof *c);
}

int link_clock_add(link_clock *c, uint64_t t1_us, uint64_t peer_us, uint64_t t4_us)
{
    if (!c || t4_us < t1_us) return LINK_ERR_ARGUMENT;
    const int64_t rtt = (int64_t)(t4_us - t1_us);
    c->rtt_us[c->next] = rtt;
    /* differences first: the two clocks' origins are unrelated (wraps cancel) */
    c->offset_us[c->next] = (int64_t)(peer_us - t1_us) - rtt / 2;
    c->at_us[c->next] = t4_us;
    c->next = (c->next + 1) % LINK_CLOCK_SAMPLES;
    if (c->n < LINK_CLOCK_SAMPLES) c->n++;
    return LINK_OK;
}

int link_clock_estimate(const link_clock *c, uint64_t now_us, int64_t *offset_us, int64_t *bound_us)
{
    if (!c || !offset_us || !bound_us || c->n < 1) return LINK_ERR_ARGUMENT;
    int best = 0;
    for (int i = 1; i < c->n; ++i) if (c->rtt_us[i] < c->rtt_us[best]) best = i;
    const int64_t since = now_us > c->at_us[best] ? (int64_t)(now_us - c->at_us[best]) : 0;
    *offset_us = c->offset_us[best];
    *bound_us = (c->rtt_us[best] + 1) / 2 + since / (1000000 / LINK_CLOCK_DRIFT_PPM);
    return LINK_OK;
}

int link_clock_age(const link_clock *c, uint64_t taken_us, uint64_t now_us, double sample_s,
                   int max_samples, int *age)
{
    int64_t offset, bound;
    if (!age || !(sample_s > 0) || link_clock_estimate(c, now_us, &offset, &bound) != LINK_OK)
        return LINK_AGE_UNSYNCED;
    /* own time of the reading = taken - offset; its age now - (taken - offset) */
    const int64_t age_us = (int64_t)(now_us - taken_us) + offset;
    if (age_us < -bound) return LINK_AGE_FUTURE;
    const double samples = (double)age_us / (sample_s * 1e6);
    if (samples > (double)max_samples) return LINK_AGE_OLD;
    *age = samples > 0 ? (int)(samples + 0.5) : 0;           /* nearest (no libm) */
    return LINK_AGE_OK;
}
