#include "safety.h"

void safety_init(safety_t *s, uint16_t host_timeout_ms)
{
    s->host.last_uptime = 0;
    s->host.off_cur = s->host.off_prev = 0;
    s->host.bucket_start = 0;
    s->host.timeout_ms = host_timeout_ms;
    s->host.seen = 0;
    s->latched = 1; /* a reset or brown-out starts stopped, permit low */
    s->reason = SAFETY_REASON_POWER_ON;
    s->zone = FORCE_NORMAL;
    s->unsafe = 0;
}

void safety_set_host_timeout(safety_t *s, uint16_t ms)
{
    s->host.timeout_ms = ms;
}

void safety_latch(safety_t *s, uint8_t reason)
{
    if (!s->latched) {
        s->latched = 1;
        s->reason = reason;
    }
}

void safety_force(safety_t *s, force_zone_t zone)
{
    s->zone = (uint8_t)zone;
    if (zone == FORCE_STOP) {
        safety_latch(s, SAFETY_REASON_FORCE_HIGH);
    }
}

static uint32_t host_offset(const safety_host_t *h)
{
    return (int32_t)(h->off_cur - h->off_prev) < 0 ? h->off_cur : h->off_prev;
}

uint32_t safety_host_age(const safety_t *s, uint32_t now)
{
    const safety_host_t *h = &s->host;
    if (!h->seen) {
        return 0xFFFFFFFFul;
    }
    const int32_t age = (int32_t)(now - host_offset(h) - h->last_uptime);
    return age < 0 ? 0u : (uint32_t)age; /* negative: clock jitter, the model is a lower bound */
}

uint8_t safety_host_fresh(const safety_t *s, uint32_t now)
{
    return safety_host_age(s, now) < s->host.timeout_ms;
}

uint8_t safety_heartbeat(safety_t *s, uint32_t now, uint32_t host_uptime_ms, uint8_t e2e_valid)
{
    safety_host_t *h = &s->host;
    if (!e2e_valid) {
        return 0; /* cyclic data is used only while its receiver state is VALID */
    }
    if (h->seen) {
        const int32_t step = (int32_t)(host_uptime_ms - h->last_uptime);
        if (step <= 0) {
            if (step >= -SAFETY_HOST_RESTART_MS) {
                return 0; /* repeated or reordered: not a new heartbeat */
            }
            h->seen = 0; /* the host restarted: its clock is a new one */
        }
    }
    const uint32_t off = now - host_uptime_ms;
    if (!h->seen) {
        h->off_cur = h->off_prev = off;
        h->bucket_start = now;
        h->seen = 1;
    } else if ((uint32_t)(now - h->bucket_start) >= SAFETY_OFFSET_BUCKET_MS) {
        h->off_prev = h->off_cur; /* slide: the oldest bucket is forgotten */
        h->off_cur = off;
        h->bucket_start = now;
    } else if ((int32_t)(off - h->off_cur) < 0) {
        h->off_cur = off;
    }
    h->last_uptime = host_uptime_ms;
    return safety_host_fresh(s, now);
}

void safety_tick(safety_t *s, uint32_t now)
{
    if (!safety_host_fresh(s, now)) {
        safety_latch(s, SAFETY_REASON_HOST_LOST);
    }
}

uint8_t safety_clear(safety_t *s, uint8_t clear_reason, uint32_t now)
{
    if (!s->latched) {
        return SAFETY_CLEAR_NOT_LATCHED;
    }
    if (clear_reason != s->reason) {
        return SAFETY_CLEAR_WRONG_REASON;
    }
    /* stricter than "force above eps_L": the zone must have left SLOW through the hysteresis band */
    s->unsafe = s->zone != FORCE_NORMAL ? SAFETY_UNSAFE_FORCE
                : !safety_host_fresh(s, now) ? SAFETY_UNSAFE_HOST
                                             : 0u;
    if (s->unsafe) {
        return SAFETY_CLEAR_REFUSED_UNSAFE;
    }
    s->latched = 0;
    s->reason = SAFETY_REASON_NONE;
    return SAFETY_CLEAR_OK;
}

uint8_t safety_state(const safety_t *s)
{
    if (s->latched) {
        return SAFETY_STOP;
    }
    return s->zone == FORCE_NORMAL ? SAFETY_NORMAL : SAFETY_SLOW;
}

uint8_t safety_permit(const safety_t *s)
{
    return s->latched ? 0u : 1u;
}
