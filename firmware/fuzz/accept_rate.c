/* How often does a random, syntactically valid frame pass the E2E check? Generates random 8-byte
 * payloads for a known ID (HostHeartbeat), sends each as an SLCAN line through the reader and the
 * checker, and counts acceptances:
 *   - single frame (fresh receiver): CRC-8 matches and counter != 15: expected 1/256 * 15/16;
 *   - stream (one receiver): status OK also needs the counter 1..max_delta ahead: expected about
 *     1/256 * 15/16 * max_delta/15. */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

#include "e2e.h"
#include "raess_config.h"
#include "slcan.h"

static uint64_t g_state = 0x9E3779B97F4A7C15ull;

static uint64_t next_rand(void)
{
    /* xorshift64*: fast and good enough to draw payload bytes */
    g_state ^= g_state >> 12;
    g_state ^= g_state << 25;
    g_state ^= g_state >> 27;
    return g_state * 2685821657736338717ull;
}

int main(int argc, char **argv)
{
    const unsigned long n = argc > 1 ? strtoul(argv[1], NULL, 10) : 4000000ul;
    const uint16_t id = 0x20;
    const uint8_t max_delta = RAESS_CFG_E2E_MAX_DELTA_COUNTER;
    unsigned long single = 0;
    unsigned long stream = 0;
    unsigned long parsed = 0;
    slcan_reader_t r;
    e2e_checker_t persistent;
    slcan_reader_init(&r);
    e2e_checker_init(&persistent, id, 8, max_delta);
    for (unsigned long i = 0; i < n; i++) {
        hal_frame_t f = {id, 8, 0, {0}};
        const uint64_t x = next_rand();
        for (int b = 0; b < 8; b++) {
            f.data[b] = (uint8_t)(x >> (8 * b));
        }
        char line[SLCAN_MAX_OUT];
        const size_t len = slcan_format(&f, line);
        hal_frame_t g;
        slcan_event_t ev = SLCAN_NONE;
        for (size_t k = 0; k < len; k++) {
            ev = slcan_feed(&r, (uint8_t)line[k], &g);
        }
        if (ev != SLCAN_FRAME) {
            continue;
        }
        parsed++;
        e2e_checker_t fresh;
        e2e_checker_init(&fresh, id, 8, max_delta);
        single += e2e_check(&fresh, g.data, g.len) == E2E_OK;
        stream += e2e_check(&persistent, g.data, g.len) == E2E_OK;
    }
    const double p1 = (double)single / (double)parsed;
    const double p2 = (double)stream / (double)parsed;
    const double e1 = 1.0 / 256.0 * 15.0 / 16.0;
    const double e2 = e1 * max_delta / 15.0;
    printf("acceptance of random well-formed frames (id 0x%03X, %lu frames):\n", id, parsed);
    printf("  single frame: %lu accepted = %.6f (1 in %.0f), expected %.6f (1 in %.0f)\n", single, p1,
           p1 > 0 ? 1.0 / p1 : 0.0, e1, 1.0 / e1);
    printf("  stream, max_delta %u: %lu OK = %.6f (1 in %.0f), expected %.6f (1 in %.0f)\n", max_delta,
           stream, p2, p2 > 0 ? 1.0 / p2 : 0.0, e2, 1.0 / e2);
    return (parsed == n && p1 > e1 * 0.8 && p1 < e1 * 1.2) ? 0 : 1;
}
