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
    case LINK_HELLO: return LINK_HELLO_SIZE;
    case LINK_HEARTBEAT: return LINK_HEARTBEAT_SIZE;
    case LINK_COMMAND: return LINK_COMMAND_SIZE;
    case LINK_ACK: case LINK_NACK: return LINK_ACK_SIZE;
    case LINK_TELEMETRY: return LINK_TELEMETRY_SIZE;
    case LINK_IMU: return LINK_IMU_SIZE;
    case LINK_TRAJ_CHUNK: return LINK_TRAJ_CHUNK_SIZE;
    case LINK_LOG_REQUEST: return LINK_LOG_REQUEST_SIZE;
    case LINK_LOG_CHUNK: return LINK_LOG_CHUNK_SIZE;
    default: return 0;
    }
}

int link_encode(const link_msg *m, const link_mac_key *key, uint8_t *buf, size_t size, size_t *len)
{
    if (!m || !buf || !len || !key || !key->set) return LINK_ERR_ARGUMENT;
    const size_t pl = link_payload_size(m->type);
    if (!pl) return LINK_ERR_ARGUMENT;
    if (size < LINK_OVERHEAD + pl) return LINK_ERR_SPACE;
    const link_header h = {LINK_MAGIC, LINK_VERSION, m->type, m->seq, m->t_us, m->session,
                           (uint16_t)pl};
    uint8_t *p = link_put_header(buf, &h);
    switch (m->type) {
    case LINK_HELLO: p = link_put_hello(p, &m->u.hello); break;
    case LINK_HEARTBEAT: p = link_put_heartbeat(p, &m->u.heartbeat); break;
    case LINK_COMMAND: p = link_put_command(p, &m->u.command); break;
    case LINK_ACK: case LINK_NACK: p = link_put_ack(p, &m->u.ack); break;
    case LINK_TELEMETRY: p = link_put_telemetry(p, &m->u.telemetry); break;
    case LINK_IMU: p = link_put_imu(p, &m->u.imu); break;
    case LINK_TRAJ_CHUNK: p = link_put_traj_chunk(p, &m->u.traj); break;
    case LINK_LOG_REQUEST: p = link_put_log_request(p, &m->u.log_request); break;
    case LINK_LOG_CHUNK: p = link_put_log_chunk(p, &m->u.log_chunk); break;
    default: return LINK_ERR_ARGUMENT;
    }
    if ((size_t)(p - buf) != LINK_HEADER_SIZE + pl) return LINK_ERR_ARGUMENT;  /* never */
    if (link_mac_tag(key, buf, LINK_HEADER_SIZE + pl, p)) return LINK_ERR_ARGUMENT;
    p = link_put_u16(p + LINK_TAG_BYTES, link_crc16(buf, LINK_HEADER_SIZE + pl + LINK_TAG_BYTES));
    *len = LINK_OVERHEAD + pl;
    return LINK_OK;
}

int link_decode(const uint8_t *buf, size_t len, link_msg *m)
{
    if (!m) return LINK_ERR_ARGUMENT;
    memset(m, 0, sizeof *m);
    if (!buf) return LINK_ERR_ARGUMENT;
    if (len < LINK_SHARED_SIZE) return LINK_ERR_SHORT;  /* magic .. t_us: what every version shares */
    link_header h;
    const uint8_t *r = link_get_u16(buf, &h.magic);
    if (h.magic != LINK_MAGIC) return LINK_ERR_MAGIC;
    r = link_get_u64(link_get_u32(link_get_u8(link_get_u8(r, &h.version), &h.type), &h.seq), &h.t_us);
    if (h.version != LINK_VERSION) {     /* another layout past t_us (version 2: len at 16) */
        m->version = h.version;
        m->type = h.type;
        m->seq = h.seq;
        m->t_us = h.t_us;
        return LINK_ERR_VERSION;
    }
    if (len < LINK_OVERHEAD) return LINK_ERR_SHORT;
    r = link_get_header(buf, &h);
    const size_t pl = h.len;
    if (len < LINK_OVERHEAD + pl) return LINK_ERR_SHORT;
    if (len > LINK_OVERHEAD + pl) return LINK_ERR_LENGTH;
    const size_t at_crc = LINK_HEADER_SIZE + pl + LINK_TAG_BYTES;
    const uint16_t crc = (uint16_t)(buf[at_crc] | buf[at_crc + 1] << 8);
    if (crc != link_crc16(buf, at_crc)) return LINK_ERR_CRC;
    m->version = h.version;
    m->type = h.type;
    m->seq = h.seq;
    m->t_us = h.t_us;
    m->session = h.session;
    memcpy(m->tag, buf + LINK_HEADER_SIZE + pl, LINK_TAG_BYTES);
    const size_t want = link_payload_size(h.type);
    if (!want) return LINK_ERR_TYPE;
    if (pl != want) return LINK_ERR_LENGTH;
    switch (h.type) {
    case LINK_HELLO: link_get_hello(r, &m->u.hello); break;
    case LINK_HEARTBEAT: link_get_heartbeat(r, &m->u.heartbeat); break;
    case LINK_COMMAND: link_get_command(r, &m->u.command); break;
    case LINK_ACK: case LINK_NACK: link_get_ack(r, &m->u.ack); break;
    case LINK_TELEMETRY: link_get_telemetry(r, &m->u.telemetry); break;
    case LINK_IMU: link_get_imu(r, &m->u.imu); break;
    case LINK_TRAJ_CHUNK: link_get_traj_chunk(r, &m->u.traj); break;
    case LINK_LOG_REQUEST: link_get_log_request(r, &m->u.log_request); break;
    case LINK_LOG_CHUNK: link_get_log_chunk(r, &m->u.log_chunk); break;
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
