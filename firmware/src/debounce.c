#include "debounce.h"

void deb_init(debounce_t *d, uint32_t now)
{
    d->t_change = now;
    d->t_state = now;
    d->prev_dur = 0;
    d->level = 0;
    d->raw = 0;
    d->presses = 0;
    d->releases = 0;
}

uint8_t deb_update(debounce_t *d, uint8_t pressed, uint32_t now, uint16_t interval)
{
    pressed = pressed ? 1u : 0u;
    if (pressed != d->raw) {
        d->raw = pressed; /* the input moved: (re)start the stable interval */
        d->t_change = now;
        return DEB_EV_NONE;
    }
    if (pressed == d->level || (uint32_t)(now - d->t_change) < interval) {
        return DEB_EV_NONE;
    }
    d->level = pressed;
    d->prev_dur = now - d->t_state;
    d->t_state = now;
    if (pressed) {
        d->presses++;
        return DEB_EV_PRESS;
    }
    d->releases++;
    return DEB_EV_RELEASE;
}

uint32_t deb_duration(const debounce_t *d, uint32_t now)
{
    return now - d->t_state;
}
