/* libFuzzer: the whole receive path of the application, bytes -> SLCAN -> E2E check -> dispatch
 * (HostHeartbeat, ConfigCmd/ConfigAuth pairing, acks, timeouts), over the fake HAL.
 * Input byte 0 selects the mode:
 *   even: the rest is raw serial input (what a noisy link delivers);
 *   odd:  the rest is 10-byte records {id selector, flags, 8 data bytes}; the harness stamps a valid
 *         E2E CRC unless flags bit 0 is set, so the fuzzer gets past the CRC into the handlers.
 * flags bits 1..3 advance the clock by 0..70 ms, to reach the auth timeout. */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "app.h"
#include "e2e.h"
#include "hal_fake.h"
#include "slcan.h"

static const uint16_t IDS[] = {0x18, 0x20, 0x30, 0x31, 0x60, 0x61, 0x70, 0x71, 0x80, 0x81, 0x90, 0x7FF};

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    uint32_t now = 0;
    fake_reset();
    setup();
    loop();
    if (size == 0) {
        return 0;
    }
    const uint8_t mode = data[0];
    data++;
    size--;
    if ((mode & 1u) == 0) {
        for (size_t off = 0; off < size; off += 64) {
            const size_t n = size - off < 64 ? size - off : 64;
            fake_rx(data + off, n);
            fake_set_millis(++now);
            loop();
            fake_tx_clear();
        }
        return 0;
    }
    for (size_t off = 0; off + 10 <= size; off += 10) {
        const uint8_t *rec = data + off;
        hal_frame_t f;
        f.id = IDS[rec[0] % (sizeof(IDS) / sizeof(IDS[0]))];
        f.len = 8;
        f.ext = 0;
        memcpy(f.data, rec + 2, 8);
        if ((rec[1] & 1u) == 0) {
            e2e_protect(f.data, 8, (uint16_t)f.id, (uint8_t)(f.data[1] & 0x0Fu));
        }
        char line[SLCAN_MAX_OUT];
        fake_rx(line, slcan_format(&f, line));
        now += (uint32_t)((rec[1] >> 1) & 7u) * 10u;
        fake_set_millis(now);
        loop();
        fake_tx_clear();
    }
    const link_t *l = app_link();
    if (l->slcan.len > SLCAN_MAX_LINE) {
        abort();
    }
    return 0;
}
