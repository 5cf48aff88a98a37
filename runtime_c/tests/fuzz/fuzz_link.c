/* libFuzzer harness of the link decoder (make fuzz-link; tests/test_link.py):
 *   clang -fsanitize=fuzzer,address,undefined -I runtime_c/apps/board \
 *         -I runtime_c/third_party/libsodium/include runtime_c/tests/fuzz/fuzz_link.c \
 *         runtime_c/apps/board/link/link.c runtime_c/apps/board/link/link_mac.c runtime_c/third_party/libsodium/src/*.c
 * Any bytes: link_decode returns a status; a decoded message encodes back to
 * the same bytes (the layouts are canonical). */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "link.h"

/* the golden vectors' key (runtime_py.link.GOLDEN_KEY): the seeds authenticate */
static const uint8_t KEY[LINK_KEY_BYTES] = {
    0x40, 0x41, 0x42, 0x43, 0x44, 0x45, 0x46, 0x47, 0x48, 0x49, 0x4a, 0x4b, 0x4c, 0x4d, 0x4e, 0x4f,
    0x50, 0x51, 0x52, 0x53, 0x54, 0x55, 0x56, 0x57, 0x58, 0x59, 0x5a, 0x5b, 0x5c, 0x5d, 0x5e, 0x5f};

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static link_mac_key key;
    if (!key.set) link_mac_init(&key, KEY);
    link_msg m;
    const int st = link_decode(data, size, &m);
    if (st == LINK_OK) {
        uint8_t out[LINK_MAX_DATAGRAM];
        size_t len = 0;
        const int authentic = link_authenticate(data, size, &key) == LINK_OK;
        if (link_encode(&m, &key, out, sizeof out, &len) != LINK_OK || len != size)
            abort();
        /* the layout is canonical: the same bytes up to the tag; the same tag
         * (and CRC) exactly when the input was authentic */
        const size_t signed_bytes = size - LINK_TAG_BYTES - 2;
        if (memcmp(out, data, signed_bytes) || authentic != !memcmp(out, data, size))
            abort();
    } else if (st > 0 || st < LINK_ERR_MAC) {
        abort();
    }
    return 0;
}
