#include "slcan.h"

#include <string.h>

static int hex_val(char c)
{
    if (c >= '0' && c <= '9') {
        return c - '0';
    }
    if (c >= 'A' && c <= 'F') {
        return c - 'A' + 10;
    }
    if (c >= 'a' && c <= 'f') {
        return c - 'a' + 10; /* python-can sends upper case, but be lenient on input */
    }
    return -1;
}

static int parse_hex(const char *s, size_t n, uint32_t *out)
{
    uint32_t v = 0;
    for (size_t i = 0; i < n; i++) {
        int d = hex_val(s[i]);
        if (d < 0) {
            return -1;
        }
        v = (v << 4) | (uint32_t)d;
    }
    *out = v;
    return 0;
}

void slcan_reader_init(slcan_reader_t *r)
{
    memset(r, 0, sizeof(*r));
}

slcan_event_t slcan_parse_line(const char *line, size_t len, hal_frame_t *frame)
{
    if (len == 0) {
        return SLCAN_NONE; /* python-can sends a bare "\r" to flush the adapter */
    }
    switch (line[0]) {
    case 'O':
    case 'C':
        return len == 1 ? SLCAN_ACK : SLCAN_INVALID;
    case 'S':
        return (len == 2 && line[1] >= '0' && line[1] <= '8') ? SLCAN_ACK : SLCAN_INVALID;
    case 'V':
        return len == 1 ? SLCAN_VERSION : SLCAN_INVALID;
    case 'N':
        return len == 1 ? SLCAN_SERIAL : SLCAN_INVALID;
    case 't':
    case 'T': {
        const uint8_t ext = line[0] == 'T';
        const size_t id_len = ext ? 8u : 3u;
        uint32_t id;
        uint32_t dlc;
        if (len < 1u + id_len + 1u || parse_hex(line + 1, id_len, &id) != 0) {
            return SLCAN_INVALID;
        }
        if (id > (ext ? 0x1FFFFFFFu : 0x7FFu)) {
            return SLCAN_INVALID;
        }
        if (line[1 + id_len] < '0' || line[1 + id_len] > '8') {
            return SLCAN_INVALID;
        }
        dlc = (uint32_t)(line[1 + id_len] - '0');
        /* exactly the data: trailing characters (e.g. adapter timestamps) are not ours to accept */
        if (len != 1u + id_len + 1u + 2u * dlc) {
            return SLCAN_INVALID;
        }
        hal_frame_t f;
        memset(&f, 0, sizeof(f));
        for (uint32_t i = 0; i < dlc; i++) {
            uint32_t b;
            if (parse_hex(line + 2 + id_len + 2 * i, 2, &b) != 0) {
                return SLCAN_INVALID;
            }
            f.data[i] = (uint8_t)b;
        }
        f.id = id;
        f.len = (uint8_t)dlc;
        f.ext = ext;
        *frame = f;
        return SLCAN_FRAME;
    }
    default:
        return SLCAN_INVALID; /* remote frames, filters, timestamps...: not supported */
    }
}

slcan_event_t slcan_feed(slcan_reader_t *r, uint8_t byte, hal_frame_t *frame)
{
    if (byte == '\r' || byte == '\n' || byte == 0x07) {
        slcan_event_t ev;
        if (r->overflow) {
            ev = SLCAN_INVALID;
        } else {
            ev = slcan_parse_line(r->line, r->len, frame);
        }
        r->len = 0;
        r->overflow = 0;
        return ev;
    }
    if (r->overflow) {
        return SLCAN_NONE;
    }
    if (r->len >= SLCAN_MAX_LINE) {
        r->overflow = 1;
        return SLCAN_NONE;
    }
    r->line[r->len++] = (char)byte;
    return SLCAN_NONE;
}

static const char HEX[] = "0123456789ABCDEF";

static char *put_hex(char *p, uint32_t v, unsigned digits)
{
    for (unsigned i = digits; i > 0; i--) {
        p[i - 1] = HEX[v & 0xFu];
        v >>= 4;
    }
    return p + digits;
}

size_t slcan_format(const hal_frame_t *frame, char *out)
{
    if (frame->len > 8 || frame->id > (frame->ext ? 0x1FFFFFFFu : 0x7FFu)) {
        return 0;
    }
    char *p = out;
    *p++ = frame->ext ? 'T' : 't';
    p = put_hex(p, frame->id, frame->ext ? 8u : 3u);
    *p++ = (char)('0' + frame->len);
    for (uint8_t i = 0; i < frame->len; i++) {
        p = put_hex(p, frame->data[i], 2);
    }
    *p++ = '\r';
    return (size_t)(p - out);
}
