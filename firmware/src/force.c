#include "force.h"

/* Counts per force: c = F * 512 / FS, here in Q4 (1/16 count) = F * 8192 / FS, floor-rounded. */
uint32_t force_threshold_counts2(int32_t force_raw, int32_t full_scale_raw)
{
    if (force_raw <= 0) {
        return 0;
    }
    if (full_scale_raw <= 0) {
        return 0; /* nonsense configuration: every sample is at or above the threshold (fail safe) */
    }
    const uint32_t f = (uint32_t)force_raw;
    const uint32_t fs = (uint32_t)full_scale_raw;
    /* f * 8192 / fs without overflow: whole part, then the remainder (< fs <= 2^20) at Q4 / 2 */
    const uint32_t whole = f / fs;
    uint32_t q4 = whole >= 2u ? 16383u : whole * 8192u + (((f % fs) * 4096u) / fs) * 2u;
    if (q4 > 16383u) {
        q4 = 16383u; /* beyond 1023 counts: more than any reachable magnitude (sqrt(3) * 512 = 887) */
    }
    return (q4 * q4) >> 8; /* (q4 / 16)^2, floor */
}

void force_init(force_guard_t *g)
{
    g->enter_slow = g->leave_slow = g->enter_stop = g->leave_stop = 0;
    g->mag2 = 0;
    g->c[0] = g->c[1] = g->c[2] = 0;
    g->zone = FORCE_NORMAL;
}

static int32_t minus(int32_t a, int32_t b)
{
    return a > b ? a - b : 0;
}

void force_configure(force_guard_t *g, int32_t eps_low, int32_t eps_high, int32_t hysteresis,
                     int32_t full_scale)
{
    g->enter_slow = force_threshold_counts2(eps_low, full_scale);
    g->leave_slow = force_threshold_counts2(minus(eps_low, hysteresis), full_scale);
    g->enter_stop = force_threshold_counts2(eps_high, full_scale);
    g->leave_stop = force_threshold_counts2(minus(eps_high, hysteresis), full_scale);
}

static int16_t centre(uint16_t a)
{
    if (a > FORCE_ADC_MAX) {
        a = FORCE_ADC_MAX;
    }
    return (int16_t)((int16_t)a - FORCE_ADC_ZERO);
}

force_zone_t force_update(force_guard_t *g, uint16_t a0, uint16_t a1, uint16_t a2)
{
    g->c[0] = centre(a0);
    g->c[1] = centre(a1);
    g->c[2] = centre(a2);
    uint32_t m = 0;
    for (uint8_t i = 0; i < 3; i++) {
        const int16_t v = g->c[i];
        m += (uint32_t)((int32_t)v * v); /* <= 3 * 512^2: fits */
    }
    g->mag2 = m;
    uint8_t z;
    if (m >= g->enter_stop) {
        z = FORCE_STOP;
    } else if (g->zone == FORCE_STOP && m >= g->leave_stop) {
        z = FORCE_STOP;
    } else if (m >= g->enter_slow) {
        z = FORCE_SLOW;
    } else if (g->zone != FORCE_NORMAL && m >= g->leave_slow) {
        z = FORCE_SLOW;
    } else {
        z = FORCE_NORMAL;
    }
    g->zone = z;
    return (force_zone_t)z;
}

uint16_t force_isqrt(uint32_t v)
{
    uint32_t res = 0;
    uint32_t bit = 1ul << 30;
    while (bit > v) {
        bit >>= 2;
    }
    while (bit) {
        if (v >= res + bit) {
            v -= res + bit;
            res = (res >> 1) + bit;
        } else {
            res >>= 1;
        }
        bit >>= 2;
    }
    return (uint16_t)res;
}

void force_frame_values(const force_guard_t *g, int32_t full_scale, int16_t f[3], uint16_t *magnitude)
{
    /* 0.02 N = 200 raw; one count = FS / 512 raw -> c * FS / 102400, rounded to nearest (half away
     * from zero). When FS / 4 is a multiple of 25 (FS = 400000: 25 * 4000), c * FS / 4 / 25600 =
     * c * q / 1024 with q = FS / 100: a shift instead of three 32-bit divisions (the call's FS is a
     * compile-time constant in the application, so the test below folds away). */
    const int32_t fs4 = full_scale / 4;
    const int32_t q = fs4 / 25;
    const uint8_t by_shift = fs4 % 25 == 0 && q > 0 && q <= 8000;
    uint32_t m2 = 0;
    for (uint8_t i = 0; i < 3; i++) {
        int32_t v;
        if (by_shift) {
            const int32_t cq = (int32_t)g->c[i] * q; /* |c| <= 512: |cq| <= 2^22 */
            v = cq >= 0 ? (int32_t)(((uint32_t)cq + 512u) >> 10) : -(int32_t)(((uint32_t)-cq + 512u) >> 10);
        } else {
            const int32_t num = (int32_t)g->c[i] * fs4; /* |c| <= 512, FS/4 <= 200000 */
            v = (num >= 0 ? num + 12800 : num - 12800) / 25600;
        }
        if (v > 2047) {
            v = 2047;
        } else if (v < -2048) {
            v = -2048;
        }
        f[i] = (int16_t)v;
        m2 += (uint32_t)(v * v);
    }
    uint16_t m = force_isqrt(m2);
    *magnitude = m > 4095u ? 4095u : m;
}
