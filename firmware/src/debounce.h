/* Pedal debouncer, "stable interval" as in the Bounce2 Arduino library (bounce times from Ganssle,
 * "A Guide to Debouncing": ~1.6 ms typical, 157 ms worst). Pure: the caller samples the pin (at 1 kHz)
 * and passes the clock.
 *
 * A new level is accepted once the raw input has been the same on every sample for `interval` ms
 * (the first sample of the new level and a sample `interval` ms later, both at the new level, and none
 * in between different). So a pulse seen on at most `interval` consecutive 1 ms samples never yields
 * an event. All time arithmetic is unsigned subtraction: millis() rollover is harmless. */
#ifndef RAESS_DEBOUNCE_H
#define RAESS_DEBOUNCE_H

#include <stdint.h>

enum { DEB_EV_NONE = 0, DEB_EV_PRESS = 1, DEB_EV_RELEASE = 2 };

typedef struct {
    uint32_t t_change;  /* last change of the raw level */
    uint32_t t_state;   /* last change of the debounced level */
    uint32_t prev_dur;  /* how long the previous debounced level lasted (press duration at release) */
    uint8_t level;      /* debounced: 1 = pressed */
    uint8_t raw;        /* last raw sample */
    uint8_t presses;    /* wrapping counters (Pedals frame) */
    uint8_t releases;
} debounce_t;

/* Start released at now. */
void deb_init(debounce_t *d, uint32_t now);

/* One sample (pressed = 1). Returns DEB_EV_*. interval in ms (>= 1). */
uint8_t deb_update(debounce_t *d, uint8_t pressed, uint32_t now, uint16_t interval);

/* Time in the current debounced level. */
uint32_t deb_duration(const debounce_t *d, uint32_t now);

#endif /* RAESS_DEBOUNCE_H */
