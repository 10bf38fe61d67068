/* SLCAN (Lawicel ASCII) line reader and frame formatter. Pure: no I/O, no clock. */
#ifndef RAESS_SLCAN_H
#define RAESS_SLCAN_H

#include <stddef.h>
#include <stdint.h>

#include "hal.h"

/* Longest valid line without terminator: 'T' + 8 id + 1 dlc + 16 data. */
#define SLCAN_MAX_LINE 26
/* Longest formatted output line, terminator included. */
#define SLCAN_MAX_OUT (SLCAN_MAX_LINE + 1)

typedef enum {
    SLCAN_NONE = 0, /* no complete line yet (or an empty line) */
    SLCAN_FRAME,    /* a data frame: see *frame */
    SLCAN_ACK,      /* O, C, S0..S8: answer "\r" */
    SLCAN_VERSION,  /* V: answer SLCAN_VERSION_LINE */
    SLCAN_SERIAL,   /* N: answer SLCAN_SERIAL_LINE */
    SLCAN_INVALID   /* rejected line (syntax, range, too long) */
} slcan_event_t;

#define SLCAN_VERSION_LINE "V0100\r"
#define SLCAN_SERIAL_LINE "NRAE1\r"

typedef struct {
    char line[SLCAN_MAX_LINE];
    uint8_t len;
    uint8_t overflow; /* line too long: discard up to the next terminator */
} slcan_reader_t;

void slcan_reader_init(slcan_reader_t *r);

/* Feed one received byte; on a terminator (CR, LF or BEL) classifies the line. */
slcan_event_t slcan_feed(slcan_reader_t *r, uint8_t byte, hal_frame_t *frame);

/* Classify one line (without terminator). */
slcan_event_t slcan_parse_line(const char *line, size_t len, hal_frame_t *frame);

/* Write frame as "tIIIL<HEX>\r" / "TIIIIIIIIL<HEX>\r" into out (>= SLCAN_MAX_OUT bytes).
 * Returns the length, or 0 if the frame is not representable (len > 8, id out of range). */
size_t slcan_format(const hal_frame_t *frame, char *out);

#endif /* RAESS_SLCAN_H */
