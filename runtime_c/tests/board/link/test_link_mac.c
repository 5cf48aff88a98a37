/* The link's MAC (board/link_mac.h) against published vectors: RFC 4231's
 * HMAC-SHA-256 test cases (the file given as argv[1]) and FIPS 180-4's
 * SHA-256 examples; the keyed state against the whole HMAC; a flipped bit
 * anywhere refused; the key file's checks. Runs on the host and under
 * qemu-arm (ctest of the myRIO build). */
#define _POSIX_C_SOURCE 200809L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <unistd.h>

#include "check.h"
#include "crypto_hash_sha256.h"
#include "link_mac.h"

static size_t unhex(const char *s, uint8_t *out, size_t cap)
{
    size_t n = 0;
    for (; s[0] && s[1] && n < cap; s += 2) {
        unsigned v;
        if (sscanf(s, "%2x", &v) != 1) break;
        out[n++] = (uint8_t)v;
    }
    return n;
}

static void rfc4231(const char *path)
{
    FILE *fh = fopen(path, "r");
    CHECK(fh != NULL);
    if (!fh) return;
    static char line[4096], sec[16], key_hex[1024], data_hex[2048], mac_hex[128];
    int cases = 0;
    while (fgets(line, sizeof line, fh)) {
        if (line[0] == '#' || line[0] == '\n') continue;
        CHECK(sscanf(line, "%15s %1023s %2047s %127s", sec, key_hex, data_hex, mac_hex) == 4);
        uint8_t key[512], data[1024], mac[32], out[32];
        const size_t nk = unhex(key_hex, key, sizeof key), nd = unhex(data_hex, data, sizeof data);
        const size_t nm = unhex(mac_hex, mac, sizeof mac);
        CHECK(nk * 2 == strlen(key_hex) && nd * 2 == strlen(data_hex) && (nm == 32 || nm == 16));
        CHECK_STATUS(link_hmac_sha256(key, nk, data, nd, out), 0);
        if (memcmp(out, mac, nm)) fprintf(stderr, "RFC 4231 %s: wrong MAC\n", sec);
        CHECK(memcmp(out, mac, nm) == 0);
        cases++;
    }
    fclose(fh);
    CHECK(cases == 7);
}

static void fips180(void)
{
    static const struct { const char *msg, *digest; } v[] = {
        {"", "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"},
        {"abc", "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"},
        {"abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq",
         "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1"},
    };
    for (size_t i = 0; i < sizeof v / sizeof v[0]; ++i) {
        uint8_t out[32], want[32];
        unhex(v[i].digest, want, sizeof want);
        crypto_hash_sha256(out, (const unsigned char *)v[i].msg, strlen(v[i].msg));
        CHECK(memcmp(out, want, 32) == 0);
    }
}

static void keyed_tag(void)
{
    uint8_t key[LINK_KEY_BYTES], msg[496], full[32], tag[LINK_TAG_BYTES];
    for (int i = 0; i < LINK_KEY_BYTES; ++i) key[i] = (uint8_t)(7 * i + 1);
    for (size_t i = 0; i < sizeof msg; ++i) msg[i] = (uint8_t)(i * 13);
    link_mac_key k;
    memset(&k, 0, sizeof k);
    CHECK_STATUS(link_mac_tag(&k, msg, sizeof msg, tag), -1);         /* no key: refused */
    CHECK_STATUS(link_mac_verify(&k, msg, sizeof msg, tag), -1);
    CHECK_STATUS(link_mac_init(&k, key), 0);
    for (size_t n = 0; n <= sizeof msg; n += 31) {         /* every length class of padding */
        CHECK_STATUS(link_mac_tag(&k, msg, n, tag), 0);
        CHECK_STATUS(link_hmac_sha256(key, sizeof key, msg, n, full), 0);
        CHECK(memcmp(tag, full, LINK_TAG_BYTES) == 0);
        CHECK_STATUS(link_mac_verify(&k, msg, n, tag), 0);
    }
    CHECK_STATUS(link_mac_tag(&k, msg, sizeof msg, tag), 0);
    int refused = 0;
    for (size_t bit = 0; bit < 8 * sizeof msg; bit += 37) {       /* a bit flipped in the message */
        msg[bit / 8] ^= (uint8_t)(1u << (bit % 8));
        refused += link_mac_verify(&k, msg, sizeof msg, tag) == -1;
        msg[bit / 8] ^= (uint8_t)(1u << (bit % 8));
    }
    CHECK(refused == (int)((8 * sizeof msg + 36) / 37));
    for (int bit = 0; bit < 8 * LINK_TAG_BYTES; ++bit) {           /* ... or in the tag */
        tag[bit / 8] ^= (uint8_t)(1u << (bit % 8));
        CHECK_STATUS(link_mac_verify(&k, msg, sizeof msg, tag), -1);
        tag[bit / 8] ^= (uint8_t)(1u << (bit % 8));
    }
    CHECK_STATUS(link_mac_verify(&k, msg, sizeof msg - 1, tag), -1);  /* one byte short */
    key[0] ^= 1;                                                      /* another key */
    link_mac_key other;
    CHECK_STATUS(link_mac_init(&other, key), 0);
    CHECK_STATUS(link_mac_verify(&other, msg, sizeof msg, tag), -1);
}

static void write_file(const char *path, const char *text, mode_t mode)
{
    FILE *fh = fopen(path, "w");
    if (fh) { fputs(text, fh); fclose(fh); }
    chmod(path, mode);
}

static void key_file(void)
{
    char path[64], err[256];
    snprintf(path, sizeof path, "test_link_mac_%d.key", (int)getpid());
    const char *hex = "00112233445566778899aabbccddeeff00112233445566778899AABBCCDDEEFF\n";
    uint8_t key[LINK_KEY_BYTES];
    write_file(path, hex, 0600);
    CHECK_STATUS(link_key_read(path, key, err, sizeof err), 0);
    CHECK(key[0] == 0x00 && key[1] == 0x11 && key[15] == 0xff && key[31] == 0xff);
    write_file(path, hex, 0644);                                      /* readable by others */
    CHECK_STATUS(link_key_read(path, key, err, sizeof err), -1);
    CHECK(strstr(err, "readable by others") != NULL);
    write_file(path, "00112233\n", 0600);                             /* too short */
    CHECK_STATUS(link_key_read(path, key, err, sizeof err), -1);
    CHECK(strstr(err, "not a key") != NULL);
    write_file(path, "zz112233445566778899aabbccddeeff00112233445566778899aabbccddeeff\n", 0600);
    CHECK_STATUS(link_key_read(path, key, err, sizeof err), -1);
    unlink(path);
    CHECK_STATUS(link_key_read(path, key, err, sizeof err), -1);      /* missing */
    CHECK(strstr(err, path) != NULL);
}

int main(int argc, char **argv)
{
    CHECK(argc == 2);
    if (argc == 2) rfc4231(argv[1]);
    fips180();
    keyed_tag();
    key_file();
    uint8_t a[16] = {0}, b[16] = {0};
    CHECK_STATUS(link_random(a, sizeof a), 0);
    CHECK_STATUS(link_random(b, sizeof b), 0);
    CHECK(memcmp(a, b, sizeof a) != 0);                 /* 2^-128 to fail by chance */
    return check_report("test_link_mac");
}
