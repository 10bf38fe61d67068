/* libFuzzer: the SLCAN line reader on arbitrary bytes. Every parsed frame must survive a format ->
 * parse round trip unchanged; the reader must never overrun its line buffer (ASan). */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "slcan.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    slcan_reader_t r;
    slcan_reader_init(&r);
    for (size_t i = 0; i < size; i++) {
        hal_frame_t f;
        if (slcan_feed(&r, data[i], &f) == SLCAN_FRAME) {
            char out[SLCAN_MAX_OUT];
            const size_t n = slcan_format(&f, out);
            if (n < 2 || out[n - 1] != '\r') {
                abort();
            }
            hal_frame_t g;
            if (slcan_parse_line(out, n - 1, &g) != SLCAN_FRAME || g.id != f.id || g.ext != f.ext ||
                g.len != f.len || memcmp(g.data, f.data, f.len) != 0) {
                abort();
            }
        }
    }
    return 0;
}
