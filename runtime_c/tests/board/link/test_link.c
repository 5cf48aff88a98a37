/* The link codec against the golden vectors (runtime_c/tests/board/link/link_vectors.json,
 * written by runtime_py.link): every vector decodes, carries its tag under the
 * vectors' key (and not under another), its fields are the Python side's, it
 * encodes back to the same bytes; the CRC's check value; the session derived
 * from the vectors' nonces; every truncation and every single-bit flip of
 * every vector is refused, and a flip anywhere in the signed bytes with the
 * CRC made good again is refused by the tag.
 *   test_link VECTORS.json */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "link.h"

static int failures;
#define CHECK(c) do { if (!(c)) { fprintf(stderr, "%s:%d: %s\n", __FILE__, __LINE__, #c); ++failures; } } while (0)

static int hexval(int c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    return -1;
}

static void check_fields(const char *type, const link_msg *m)
{
    CHECK(m->session == 0x0123456789ABCDEFull);
    if (!strcmp(type, "HELLO")) {
        CHECK(m->type == LINK_HELLO && m->seq == 1 && m->t_us == 1000001u);
        CHECK(m->u.hello.version == LINK_VERSION && m->u.hello.nonce[0] == 0xF0 && m->u.hello.nonce[15] == 0xFF);
        CHECK(m->u.hello.role == 1 && m->u.hello.rate_hz == 100.0f && m->u.hello.timeout_periods == 5);
        CHECK(m->u.hello.params_sha[0] == 0xf7 && m->u.hello.params_sha[7] == 0x2a);
    } else if (!strcmp(type, "HEARTBEAT")) {
        CHECK(m->type == LINK_HEARTBEAT && m->u.heartbeat.echo_t_us == 123456789012ull);
        CHECK(m->u.heartbeat.echo_seq == 41 && m->u.heartbeat.rx_count == 40 && m->u.heartbeat.rx_bad == 3);
    } else if (!strcmp(type, "COMMAND")) {
        CHECK(m->type == LINK_COMMAND && m->u.command.cmd == LINK_CMD_POSE);
        CHECK(m->u.command.pose[0] == 0.01 && m->u.command.pose[2] == 0.34 && m->u.command.pose[5] == 0.07);
    } else if (!strcmp(type, "ACK")) {
        CHECK(m->type == LINK_ACK && m->u.ack.seq == 3 && m->u.ack.type == LINK_COMMAND && m->u.ack.reason == 0);
    } else if (!strcmp(type, "NACK")) {
        CHECK(m->type == LINK_NACK && m->u.ack.seq == 9 && m->u.ack.reason == LINK_R_NOT_AT_START);
    } else if (!strcmp(type, "TELEMETRY")) {
        const link_telemetry *t = &m->u.telemetry;
        CHECK(m->type == LINK_TELEMETRY && t->t == 1.25 && t->period == 125 && t->state == 3);
        CHECK(t->flags == (LINK_F_USED | LINK_F_OK) && t->misses == 2 && t->latency_max_us == 812);
        CHECK(t->rx_bad_mac == 5 && t->rx_replay == 6 && t->rx_unknown == 7 && t->rx_dropped == 8);
        CHECK(t->estimate[11] == 0.5 + 0.125 * 11 && t->y[3] == -1.0 + 0.25 * 3);
        CHECK(t->ref[17] == -0.0625 * 17 && t->force[5] == 10.0 + 1.5 * 5 && t->duty[0] == -0.5);
    } else if (!strcmp(type, "IMU")) {
        CHECK(m->type == LINK_IMU && m->u.imu.taken_us == 6999500u);
        CHECK(m->u.imu.euler[2] == 0.03 && m->u.imu.rates[1] == -0.2);
    } else if (!strcmp(type, "TRAJ_CHUNK")) {
        const link_traj_chunk *k = &m->u.traj;
        CHECK(m->type == LINK_TRAJ_CHUNK && k->upload == 77 && k->index == 1 && k->count == 3);
        CHECK(k->rows == 2 && k->total_rows == 34 && k->row[0][0] == 0.16 && k->row[0][6] == 0.01);
        CHECK(k->row[1][3] == 0.325 && k->row[1][5] == -0.02 && k->row[15][6] == 0.0);
    } else if (!strcmp(type, "LOG_REQUEST")) {
        CHECK(m->type == LINK_LOG_REQUEST && m->u.log_request.offset == 4096 && m->u.log_request.chunks == 64);
    } else if (!strcmp(type, "LOG_CHUNK")) {
        const link_log_chunk *k = &m->u.log_chunk;
        CHECK(m->type == LINK_LOG_CHUNK && k->offset == 1024 && k->size == 1030 && k->n == 6 && k->flags == 1);
        CHECK(!memcmp(k->data, "0.01,1", 6) && k->data[6] == 0);
    } else {
        fprintf(stderr, "unknown vector type %s\n", type);
        ++failures;
    }
}

/* The hex string of "name": "..." in text into out; its bytes (0: not found). */
static size_t hex_field(const char *text, const char *name, uint8_t *out, size_t cap)
{
    char pat[48];
    snprintf(pat, sizeof pat, "\"%s\": \"", name);
    const char *h = strstr(text, pat);
    if (!h) return 0;
    h += strlen(pat);
    size_t n = 0;
    while (n < cap && hexval(h[0]) >= 0 && hexval(h[1]) >= 0) {
        out[n++] = (uint8_t)(hexval(h[0]) << 4 | hexval(h[1]));
        h += 2;
    }
    return n;
}

/* The clock estimate (link_clock_*) on round trips written out by hand: the
 * peer's clock runs 4.999 s ahead of one's own. */
static void test_clock(void)
{
    link_clock c;
    int64_t off = 0, bound = 0;
    int age = -1;
    link_clock_init(&c);
    CHECK(link_clock_estimate(&c, 0, &off, &bound) == LINK_ERR_ARGUMENT);
    CHECK(link_clock_age(&c, 0, 0, 0.01, 10, &age) == LINK_AGE_UNSYNCED && age == -1);
    const int64_t ahead = 4999000;                 /* peer = own + ahead */
    /* sent at own 1000, answered at own 1500 (the peer's 1500 + ahead), back at own 2000 */
    CHECK(link_clock_add(&c, 1000, 1500 + ahead, 2000) == LINK_OK);
    /* a slower round trip whose answer came late on the way out: a worse offset */
    CHECK(link_clock_add(&c, 10000, 17000 + ahead, 19000) == LINK_OK);
    CHECK(link_clock_add(&c, 5000, 4000, 4000) == LINK_ERR_ARGUMENT);   /* back before sent */
    CHECK(link_clock_estimate(&c, 2000, &off, &bound) == LINK_OK);
    CHECK(off == ahead && bound == 500);           /* the least round trip's: 1000 / 2 */
    CHECK(link_clock_estimate(&c, 2000 + 1000000, &off, &bound) == LINK_OK && bound == 700);  /* 200 ppm */
    /* a reading the peer took 50 ms before own 150000: 5 samples of 10 ms */
    CHECK(link_clock_age(&c, 100000 + ahead, 150000, 0.01, 10, &age) == LINK_AGE_OK && age == 5);
    CHECK(link_clock_age(&c, 145800 + ahead, 150000, 0.01, 10, &age) == LINK_AGE_OK && age == 0);
    /* ahead of now: within the bound (500 us) it is now, beyond it refused */
    CHECK(link_clock_age(&c, 150400 + ahead, 150000, 0.01, 10, &age) == LINK_AGE_OK && age == 0);
    age = -1;
    CHECK(link_clock_age(&c, 150600 + ahead, 150000, 0.01, 10, &age) == LINK_AGE_FUTURE && age == -1);
    /* older than max_samples: refused; at it: kept */
    CHECK(link_clock_age(&c, 50000 + ahead, 150000, 0.01, 10, &age) == LINK_AGE_OK && age == 10);
    age = -1;
    CHECK(link_clock_age(&c, 49000 + ahead, 150000, 0.01, 10, &age) == LINK_AGE_OLD && age == -1);
    /* the peer's clock behind one's own (origins unrelated: the differences wrap) */
    link_clock_init(&c);
    CHECK(link_clock_add(&c, 7000000, 500 + 200, 7000400) == LINK_OK);   /* peer = own - 6999500 */
    CHECK(link_clock_estimate(&c, 7000400, &off, &bound) == LINK_OK && off == -6999500 && bound == 200);
    CHECK(link_clock_age(&c, 7050000 - 6999500, 7080000, 0.01, 10, &age) == LINK_AGE_OK && age == 3);
    /* the window: LINK_CLOCK_SAMPLES later round trips push the best one out */
    link_clock_init(&c);
    CHECK(link_clock_add(&c, 0, 100 + ahead, 200) == LINK_OK);
    for (int i = 1; i <= LINK_CLOCK_SAMPLES; ++i)
        CHECK(link_clock_add(&c, 1000u * (unsigned)i, 1000u * (unsigned)i + 400 + ahead, 1000u * (unsigned)i + 800) == LINK_OK);
    CHECK(link_clock_estimate(&c, 20000, &off, &bound) == LINK_OK && bound == 400 && off == ahead);
}

/* One golden vector (its message type and bytes): decoded, its fields, the
 * tag under the key and not another, encoded back byte for byte; every
 * signed byte's flip refused by the tag, every truncation and bit flip by
 * the decoder. */
static void check_vector(const char *type, uint8_t *bytes, size_t len, const link_mac_key *key,
                         const link_mac_key *other)
{
    link_msg m;
    const int st = link_decode(bytes, len, &m);
    CHECK(st == LINK_OK);
    if (st != LINK_OK) { fprintf(stderr, "%s: %s\n", type, link_status_name(st)); return; }
    check_fields(type, &m);
    CHECK(link_authenticate(bytes, len, key) == LINK_OK);
    CHECK(link_authenticate(bytes, len, other) == LINK_ERR_MAC);
    uint8_t again[LINK_MAX_DATAGRAM];
    size_t len2 = 0;
    CHECK(link_encode(&m, key, again, sizeof again, &len2) == LINK_OK);
    CHECK(len2 == len && !memcmp(again, bytes, len));
    CHECK(link_encode(&m, key, again, len - 1, &len2) == LINK_ERR_SPACE);
    CHECK(link_encode(&m, NULL, again, sizeof again, &len2) == LINK_ERR_ARGUMENT);
    /* a flip in the signed bytes with the CRC made good: the layout may
     * pass, the tag never does */
    for (size_t i = 0; i + LINK_TAG_BYTES + 2 < len; ++i) {
        memcpy(again, bytes, len);
        again[i] ^= 0x01;
        const uint16_t crc = link_crc16(again, len - 2);
        again[len - 2] = (uint8_t)crc;
        again[len - 1] = (uint8_t)(crc >> 8);
        CHECK(link_authenticate(again, len, key) == LINK_ERR_MAC);
    }
    for (size_t cut = 0; cut < len; ++cut) CHECK(link_decode(bytes, cut, &m) != LINK_OK);
    for (size_t i = 0; i < len; ++i)
        for (int b = 0; b < 8; ++b) {
            bytes[i] ^= (uint8_t)(1u << b);
            CHECK(link_decode(bytes, len, &m) != LINK_OK);
            bytes[i] ^= (uint8_t)(1u << b);
        }
}

int main(int argc, char **argv)
{
    test_clock();
    if (argc != 2) { fprintf(stderr, "usage: test_link VECTORS.json\n"); return 2; }
    FILE *fh = fopen(argv[1], "rb");
    if (!fh) { perror(argv[1]); return 2; }
    static char text[1 << 17];
    const size_t n = fread(text, 1, sizeof text - 1, fh);
    fclose(fh);
    text[n] = '\0';

    CHECK(link_crc16((const uint8_t *)"123456789", 9) == 0x6F91);
    uint8_t key_bytes[LINK_KEY_BYTES], nonces[2][LINK_NONCE_BYTES], other_bytes[LINK_KEY_BYTES];
    CHECK(hex_field(text, "key", key_bytes, sizeof key_bytes) == LINK_KEY_BYTES);
    CHECK(hex_field(text, "nonce_pc", nonces[0], LINK_NONCE_BYTES) == LINK_NONCE_BYTES);
    CHECK(hex_field(text, "nonce_board", nonces[1], LINK_NONCE_BYTES) == LINK_NONCE_BYTES);
    uint8_t sid[8];
    CHECK(hex_field(text, "session_le", sid, 8) == 8);
    link_mac_key key, other;
    link_mac_init(&key, key_bytes);
    memcpy(other_bytes, key_bytes, sizeof other_bytes);
    other_bytes[31] ^= 0x80;
    link_mac_init(&other, other_bytes);
    uint64_t session = 0, want = 0;
    for (int i = 7; i >= 0; --i) want = want << 8 | sid[i];
    CHECK(link_session_id(&key, nonces[0], nonces[1], &session) == LINK_OK && session == want);
    CHECK(link_session_id(&other, nonces[0], nonces[1], &session) == LINK_OK && session != want);

    int vectors = 0;
    const char *p = text;
    while ((p = strstr(p, "\"type\": \"")) != NULL) {
        p += 9;
        char type[32] = "";
        size_t k = 0;
        while (*p && *p != '"' && k + 1 < sizeof type) type[k++] = *p++;
        type[k] = '\0';
        const char *h = strstr(p, "\"hex\": \"");
        if (!h) break;
        h += 8;
        uint8_t bytes[LINK_MAX_DATAGRAM];
        size_t len = 0;
        while (hexval(h[0]) >= 0 && hexval(h[1]) >= 0 && len < sizeof bytes) {
            bytes[len++] = (uint8_t)(hexval(h[0]) << 4 | hexval(h[1]));
            h += 2;
        }
        p = h;
        ++vectors;
        check_vector(type, bytes, len, &key, &other);
    }
    CHECK(vectors == 10);
    link_msg m;
    memset(&m, 0, sizeof m);
    m.type = 99;
    uint8_t buf[64];
    size_t len;
    CHECK(link_encode(&m, &key, buf, sizeof buf, &len) == LINK_ERR_ARGUMENT);
    CHECK(link_decode(NULL, 10, &m) == LINK_ERR_ARGUMENT);
    if (failures) { fprintf(stderr, "test_link: %d failures\n", failures); return 1; }
    printf("test_link: %d vectors decoded, re-encoded byte for byte, every truncation and bit flip refused, "
           "every signed byte's flip refused by the tag\n", vectors);
    return 0;
}
