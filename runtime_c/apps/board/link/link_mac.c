/* The link's message authentication: see link_mac.h. */
#define _POSIX_C_SOURCE 200809L           /* O_CLOEXEC */
#include "link_mac.h"

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "crypto_verify_16.h"
#include "utils.h"

int link_mac_init(link_mac_key *k, const uint8_t key[LINK_KEY_BYTES])
{
    if (!k || !key) return -1;
    crypto_auth_hmacsha256_init(&k->keyed, key, LINK_KEY_BYTES);
    k->set = 1;
    return 0;
}

int link_mac_tag(const link_mac_key *k, const uint8_t *msg, size_t n, uint8_t tag[LINK_TAG_BYTES])
{
    if (!k || !k->set || (!msg && n) || !tag) return -1;
    crypto_auth_hmacsha256_state st = k->keyed;           /* the keyed state, copied */
    uint8_t full[32];
    crypto_auth_hmacsha256_update(&st, msg, n);
    crypto_auth_hmacsha256_final(&st, full);
    memcpy(tag, full, LINK_TAG_BYTES);
    sodium_memzero(full, sizeof full);
    return 0;
}

int link_mac_verify(const link_mac_key *k, const uint8_t *msg, size_t n,
                    const uint8_t tag[LINK_TAG_BYTES])
{
    uint8_t want[LINK_TAG_BYTES];
    if (!tag || link_mac_tag(k, msg, n, want)) return -1;
    const int ok = crypto_verify_16(want, tag) == 0;
    sodium_memzero(want, sizeof want);
    return ok ? 0 : -1;
}

int link_hmac_sha256(const uint8_t *key, size_t key_len, const uint8_t *msg, size_t n,
                     uint8_t out[32])
{
    if ((!key && key_len) || (!msg && n) || !out) return -1;
    crypto_auth_hmacsha256_state st;
    crypto_auth_hmacsha256_init(&st, key, key_len);
    crypto_auth_hmacsha256_update(&st, msg, n);
    crypto_auth_hmacsha256_final(&st, out);
    return 0;
}

int link_random(uint8_t *buf, size_t n)
{
    if (!buf) return -1;
    /* /dev/urandom, not getrandom(2): glibc 2.24 (the myRIO's) has no wrapper */
    const int fd = open("/dev/urandom", O_RDONLY | O_CLOEXEC);
    if (fd < 0) return -1;
    size_t got = 0;
    while (got < n) {
        const ssize_t r = read(fd, buf + got, n - got);
        if (r < 0 && errno == EINTR) continue;
        if (r <= 0) break;
        got += (size_t)r;
    }
    close(fd);
    return got == n ? 0 : -1;
}

static int hex_digit(int c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

int link_key_read(const char *path, uint8_t key[LINK_KEY_BYTES], char *err, size_t size)
{
    if (!path || !key) return -1;
    const int fd = open(path, O_RDONLY | O_CLOEXEC);
    if (fd < 0) {
        snprintf(err, size, "key file %s: %s", path, strerror(errno));
        return -1;
    }
    struct stat st;
    if (fstat(fd, &st) || !S_ISREG(st.st_mode)) {
        snprintf(err, size, "key file %s: not a regular file", path);
        close(fd);
        return -1;
    }
    if (st.st_mode & (S_IRWXG | S_IRWXO)) {
        snprintf(err, size, "key file %s: readable by others (mode %03o): chmod 600 it",
                 path, (unsigned)(st.st_mode & 0777));
        close(fd);
        return -1;
    }
    char text[LINK_KEY_FILE_CHARS + 3];
    const ssize_t n = read(fd, text, sizeof text);
    close(fd);
    size_t len = n > 0 ? (size_t)n : 0;
    while (len && (text[len - 1] == '\n' || text[len - 1] == '\r')) len--;
    int ok = len == LINK_KEY_FILE_CHARS;
    for (size_t i = 0; ok && i < LINK_KEY_BYTES; ++i) {
        const int hi = hex_digit(text[2 * i]), lo = hex_digit(text[2 * i + 1]);
        ok = hi >= 0 && lo >= 0;
        if (ok) key[i] = (uint8_t)(hi << 4 | lo);
    }
    sodium_memzero(text, sizeof text);
    if (!ok) {
        sodium_memzero(key, LINK_KEY_BYTES);
        snprintf(err, size, "key file %s: not a key (64 hex digits on one line; "
                 "runtime_py keygen writes one)", path);
        return -1;
    }
    return 0;
}
