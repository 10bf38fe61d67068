#include <string.h>

#include "slcan.h"
#include "test.h"

static slcan_event_t feed_str(slcan_reader_t *r, const char *s, hal_frame_t *f)
{
    slcan_event_t last = SLCAN_NONE;
    for (; *s; s++) {
        slcan_event_t ev = slcan_feed(r, (uint8_t)*s, f);
        if (ev != SLCAN_NONE) {
            last = ev;
        }
    }
    return last;
}

static void parse_standard(void)
{
    slcan_reader_t r;
    hal_frame_t f;
    slcan_reader_init(&r);
    CHECK(feed_str(&r, "t1238DEADBEEF0011aabb\r", &f) == SLCAN_FRAME);
    CHECK(f.id == 0x123 && f.len == 8 && f.ext == 0);
    CHECK(f.data[0] == 0xDE && f.data[3] == 0xEF && f.data[6] == 0xAA && f.data[7] == 0xBB);
}

static void parse_extended_and_bel(void)
{
    slcan_reader_t r;
    hal_frame_t f;
    slcan_reader_init(&r);
    CHECK(feed_str(&r, "T1FFFFFFF20102\a", &f) == SLCAN_FRAME);
    CHECK(f.id == 0x1FFFFFFF && f.ext == 1 && f.len == 2 && f.data[1] == 0x02);
    CHECK(feed_str(&r, "t0000\r", &f) == SLCAN_FRAME && f.len == 0);
}

static void commands(void)
{
    hal_frame_t f;
    CHECK(slcan_parse_line("", 0, &f) == SLCAN_NONE);
    CHECK(slcan_parse_line("O", 1, &f) == SLCAN_ACK);
    CHECK(slcan_parse_line("C", 1, &f) == SLCAN_ACK);
    CHECK(slcan_parse_line("S0", 2, &f) == SLCAN_ACK);
    CHECK(slcan_parse_line("S8", 2, &f) == SLCAN_ACK);
    CHECK(slcan_parse_line("S9", 2, &f) == SLCAN_INVALID);
    CHECK(slcan_parse_line("V", 1, &f) == SLCAN_VERSION);
    CHECK(slcan_parse_line("N", 1, &f) == SLCAN_SERIAL);
    CHECK(slcan_parse_line("OO", 2, &f) == SLCAN_INVALID);
}

static void python_can_open_sequence(void)
{
    /* what python-can sends on open with a bitrate: C, S6, an empty line, O, O */
    slcan_reader_t r;
    hal_frame_t f;
    int acks = 0;
    int bad = 0;
    slcan_reader_init(&r);
    const char *s = "C\rS6\r\rO\rO\r";
    for (; *s; s++) {
        slcan_event_t ev = slcan_feed(&r, (uint8_t)*s, &f);
        acks += ev == SLCAN_ACK;
        bad += ev == SLCAN_INVALID;
    }
    CHECK(acks == 4 && bad == 0);
}

static void invalid_lines(void)
{
    static const char *const bad[] = {"t12",         "t7FF9",      "t8000",        "t0012zz",
                                      "t001200",     "t00120000X", "T1234567",     "T2000000000",
                                      "r1230",       "x",          "t0108000000000000000"};
    hal_frame_t f;
    for (size_t i = 0; i < sizeof(bad) / sizeof(bad[0]); i++) {
        CHECK(slcan_parse_line(bad[i], strlen(bad[i]), &f) == SLCAN_INVALID);
    }
}

static void overlong_line_is_discarded(void)
{
    slcan_reader_t r;
    hal_frame_t f;
    slcan_reader_init(&r);
    char line[300];
    memset(line, 'A', sizeof(line) - 2);
    line[0] = 't';
    line[sizeof(line) - 2] = '\r';
    line[sizeof(line) - 1] = 0;
    CHECK(feed_str(&r, line, &f) == SLCAN_INVALID);
    /* the reader is back in sync for the next line */
    CHECK(feed_str(&r, "t0011FF\r", &f) == SLCAN_FRAME && f.id == 1 && f.data[0] == 0xFF);
}

static void format_uppercase_roundtrip(void)
{
    hal_frame_t f = {0x10, 8, 0, {0xab, 0xcd, 0xef, 0x01, 0x23, 0x45, 0x67, 0x89}};
    char out[SLCAN_MAX_OUT + 1];
    size_t n = slcan_format(&f, out);
    out[n] = 0;
    CHECK(strcmp(out, "t0108ABCDEF0123456789\r") == 0);
    hal_frame_t g;
    CHECK(slcan_parse_line(out, n - 1, &g) == SLCAN_FRAME);
    CHECK(g.id == f.id && g.len == f.len && memcmp(g.data, f.data, 8) == 0);
    hal_frame_t e = {0x12345678, 1, 1, {0x5a}};
    n = slcan_format(&e, out);
    out[n] = 0;
    CHECK(strcmp(out, "T1234567815A\r") == 0);
    hal_frame_t bad = {0x800, 1, 0, {0}};
    CHECK(slcan_format(&bad, out) == 0);
}

void suite_slcan(void)
{
    RUN(parse_standard);
    RUN(parse_extended_and_bel);
    RUN(commands);
    RUN(python_can_open_sequence);
    RUN(invalid_lines);
    RUN(overlong_line_is_discarded);
    RUN(format_uppercase_roundtrip);
}
