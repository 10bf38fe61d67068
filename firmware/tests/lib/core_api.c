/* A small C API over the pure cores for the Python tests (firmware/tests/py, via ctypes):
 * build/lib/libraess_core.so. Objects live in buffers the caller allocates (core_sizeof_*); batch
 * calls keep the per-sample ctypes overhead out of the comparisons and the benchmark. */
#include <stddef.h>
#include <stdint.h>

#include "debounce.h"
#include "e2e.h"
#include "force.h"
#include "kalman.h"
#include "safety.h"
#include "slcan.h"

enum { CORE_KALMAN = 1, CORE_KALMAN_PARAMS, CORE_DEBOUNCE, CORE_FORCE, CORE_SAFETY };

size_t core_sizeof(int what)
{
    switch (what) {
    case CORE_KALMAN: return sizeof(kalman_t);
    case CORE_KALMAN_PARAMS: return sizeof(kalman_params_t);
    case CORE_DEBOUNCE: return sizeof(debounce_t);
    case CORE_FORCE: return sizeof(force_guard_t);
    case CORE_SAFETY: return sizeof(safety_t);
    default: return 0;
    }
}

/* ---- kalman ---- */

void core_kalman_params(kalman_params_t *p, int32_t q, int32_t r_init, int32_t r_min, int32_t forgetting,
                        int32_t gate_sigma, int32_t release, int adapt, int gate)
{
    kalman_params(p, q, r_init, r_min, forgetting, gate_sigma, release);
    p->adapt = adapt ? 1u : 0u;
    p->gate = gate ? 1u : 0u;
}

/* n samples z (Q8); per sample: estimate x (Q8), R (Q4), P (Q4), outcome. Any output may be NULL. */
void core_kalman_run(kalman_t *f, const kalman_params_t *p, const int32_t *z, int32_t n, int32_t *x,
                     uint32_t *r, uint32_t *pp, uint8_t *outcome)
{
    for (int32_t i = 0; i < n; i++) {
        kalman_info_t info;
        const int32_t v = kalman_step(f, p, z[i], &info);
        if (x) {
            x[i] = v;
        }
        if (r) {
            r[i] = f->r;
        }
        if (pp) {
            pp[i] = f->p;
        }
        if (outcome) {
            outcome[i] = info.outcome;
        }
    }
}

/* The benchmark: n steps over the m samples of z (repeated), no outputs; returns the last x. */
int32_t core_kalman_bench(kalman_t *f, const kalman_params_t *p, const int32_t *z, int32_t m, int32_t n)
{
    int32_t x = 0;
    for (int32_t i = 0; i < n; i++) {
        x = kalman_step(f, p, z[i % m], NULL);
    }
    return x;
}

/* ---- debounce ---- */

/* raw[i] sampled at t0 + i ms (uint32 arithmetic: may wrap); events out per sample (DEB_EV_*). */
void core_deb_run(debounce_t *d, const uint8_t *raw, uint32_t t0, int32_t n, uint16_t interval,
                  uint8_t *events)
{
    for (int32_t i = 0; i < n; i++) {
        events[i] = deb_update(d, raw[i], t0 + (uint32_t)i, interval);
    }
}

/* level, presses, releases, prev_dur, duration at now */
void core_deb_get(const debounce_t *d, uint32_t now, uint32_t out[5])
{
    out[0] = d->level;
    out[1] = d->presses;
    out[2] = d->releases;
    out[3] = d->prev_dur;
    out[4] = deb_duration(d, now);
}

/* ---- force guard + safety: one 1 ms tick as app.c runs it (force first, then the watchdog) ---- */

/* Returns the zone; out = latched, reason, state, permit after the tick. */
int core_safety_force_tick(safety_t *s, force_guard_t *g, uint16_t a0, uint16_t a1, uint16_t a2,
                           uint32_t now, int watchdog, uint8_t out[4])
{
    const force_zone_t z = force_update(g, a0, a1, a2);
    safety_force(s, z);
    if (watchdog) {
        safety_tick(s, now);
    }
    out[0] = s->latched;
    out[1] = s->reason;
    out[2] = safety_state(s);
    out[3] = safety_permit(s);
    return (int)z;
}

void core_force_thresholds(const force_guard_t *g, uint32_t out[4])
{
    out[0] = g->enter_slow;
    out[1] = g->leave_slow;
    out[2] = g->enter_stop;
    out[3] = g->leave_stop;
}

void core_safety_get(const safety_t *s, uint8_t out[5])
{
    out[0] = s->latched;
    out[1] = s->reason;
    out[2] = safety_state(s);
    out[3] = safety_permit(s);
    out[4] = s->zone;
}

/* keep e2e and slcan in the library (they are pure cores too): a trivial user of each */
uint8_t core_e2e_crc8(uint16_t data_id, const uint8_t *data, uint8_t len)
{
    return e2e_crc8(data_id, data, len);
}

int core_slcan_parse(const char *line, size_t n, hal_frame_t *f)
{
    return (int)slcan_parse_line(line, n, f);
}
