/* The link's cost per datagram on the board (bench-c): link_encode (layout,
 * HMAC-SHA256 tag, CRC) and link_decode + link_authenticate of one 492-byte
 * TELEMETRY, N times (--encode-only: the sender's part alone). bench-c counts
 * the instructions of two runs (qemu-arm for the myRIO build) and takes the
 * difference per datagram, so start-up costs cancel.
 *   stewart_bench_link --steps N [--encode-only] */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "link.h"

int main(int argc, char **argv)
{
    long n = 1000;
    int encode_only = 0;
    for (int i = 1; i < argc; ++i) {
        if (!strcmp(argv[i], "--steps") && i + 1 < argc) n = strtol(argv[++i], NULL, 10);
        else if (!strcmp(argv[i], "--encode-only")) encode_only = 1;
        else { fprintf(stderr, "usage: stewart_bench_link [--steps N] [--encode-only]\n"); return 2; }
    }
    uint8_t key_bytes[LINK_KEY_BYTES];
    for (int i = 0; i < LINK_KEY_BYTES; ++i) key_bytes[i] = (uint8_t)(i * 7 + 3);
    link_mac_key key;
    if (link_mac_init(&key, key_bytes)) return 1;
    static link_msg m, back;
    m.type = LINK_TELEMETRY;
    m.session = 0x0123456789ABCDEFull;
    for (int i = 0; i < 12; ++i) m.u.telemetry.estimate[i] = 0.1 * i;
    uint8_t buf[LINK_MAX_DATAGRAM];
    size_t len = 0;
    unsigned long ok = 0;
    for (long i = 0; i < n; ++i) {
        m.seq = (uint32_t)i + 1;
        m.u.telemetry.period = i;
        if (link_encode(&m, &key, buf, sizeof buf, &len) != LINK_OK) return 1;
        ok += encode_only || (link_decode(buf, len, &back) == LINK_OK
                              && link_authenticate(buf, len, &key) == LINK_OK);
    }
    printf("%lu datagrams of %lu bytes encoded, decoded and authenticated\n", ok, (unsigned long)len);
    return ok == (unsigned long)n ? 0 : 1;
}
