#include "kalman.h"

#define U32_MAX 0xFFFFFFFFul

static uint32_t sat_add(uint32_t a, uint32_t b)
{
    const uint32_t s = a + b;
    return s < a ? U32_MAX : s;
}

static uint32_t sat_q4(int32_t raw)
{
    if (raw <= 0) {
        return 0;
    }
    return (uint32_t)raw > (U32_MAX >> 4) ? U32_MAX : (uint32_t)raw << 4;
}

/* The 64-bit arithmetic, each kind in one function (an inline 64-bit operation costs the AVR ~100
 * bytes of flash every time it appears; noinline is a GCC/Clang attribute, harmless elsewhere). */

/* (a * b) >> sh, rounded to nearest if rnd, saturated to 32 bits */
__attribute__((noinline)) static uint32_t mul_shr(uint32_t a, uint32_t b, uint8_t sh, uint8_t rnd)
{
    uint64_t v = (uint64_t)a * b;
    if (rnd) {
        v += (uint64_t)1u << (sh - 1u);
    }
    v >>= sh;
    return v > U32_MAX ? U32_MAX : (uint32_t)v;
}

/* a * b > c * d */
__attribute__((noinline)) static uint8_t mul_gt(uint32_t a, uint32_t b, uint32_t c, uint32_t d)
{
    return (uint64_t)a * b > (uint64_t)c * d;
}

/* round(((2^16 - d) r + d y2 - d p) / 2^16), floored at 0: the Sage-Husa blend in one place */
__attribute__((noinline)) static uint32_t blend_q16(uint32_t r, uint32_t y2, uint32_t p, uint32_t d)
{
    const uint64_t keep = (uint64_t)(65536u - d) * r + (uint64_t)d * y2;
    const uint64_t minus = (uint64_t)d * p;
    if (keep <= minus) {
        return 0;
    }
    const uint64_t v = (keep - minus + 32768u) >> 16;
    return v > U32_MAX ? U32_MAX : (uint32_t)v;
}

/* |y| < g/2 sigma: an inlier that clearly ends a run of outliers (y^2 * 4 * 10^4 < g^2 S) */
static uint8_t y2_small(uint32_t y2, uint32_t s, uint32_t gate2)
{
    return mul_gt(gate2, s, y2, 40000u);
}

/* num / den in Q16 for 0 <= num <= den, den > 0: both scaled down to 16 bits first, so a 32-bit
 * division does (relative error < 2^-15) */
static uint32_t ratio_q16(uint32_t num, uint32_t den)
{
    while (den > 0xFFFFu) {
        num >>= 1;
        den >>= 1;
    }
    if (den == 0) {
        return 65536u;
    }
    return ((num << 16) + (den >> 1)) / den;
}

void kalman_params(kalman_params_t *p, int32_t process_noise, int32_t meas_noise_init,
                   int32_t meas_noise_min, int32_t forgetting, int32_t gate_sigma,
                   int32_t gate_release)
{
    p->q = sat_q4(process_noise);
    p->r_min = sat_q4(meas_noise_min);
    if (p->r_min == 0) {
        p->r_min = 1; /* R, and so S, strictly positive */
    }
    p->r_init = sat_q4(meas_noise_init);
    if (p->r_init < p->r_min) {
        p->r_init = p->r_min;
    }
    if (forgetting < 0) {
        forgetting = 0;
    } else if (forgetting > 9999) {
        forgetting = 9999;
    }
    uint32_t b = ((uint32_t)forgetting * 65536u + 5000u) / 10000u;
    if (b < 32768u) {
        b = 32768u; /* b >= 0.5: keeps (1 - b) << 16 within 32 bits */
    }
    p->b = (uint16_t)b;
    p->one_minus_b = (uint16_t)(65536u - b);
    if (gate_sigma < 0) {
        gate_sigma = 0;
    } else if (gate_sigma > 65535) {
        gate_sigma = 65535;
    }
    p->gate2 = (uint32_t)gate_sigma * (uint32_t)gate_sigma;
    p->release = (uint8_t)(gate_release < 0 ? 0 : gate_release > 255 ? 255 : gate_release);
    p->adapt = 1;
    p->gate = 1;
}

void kalman_init(kalman_t *f, const kalman_params_t *p)
{
    f->x = 0;
    f->p = p->r_init;
    f->outliers = 0;
    f->run_neg = 0;
    f->init = 0;
    kalman_restart_adaptation(f, p);
}

void kalman_restart_adaptation(kalman_t *f, const kalman_params_t *p)
{
    f->r = p->r_init;
    f->bk = p->b; /* b^1: the first update has d_1 = 1 */
}

int32_t kalman_step(kalman_t *f, const kalman_params_t *p, int32_t z, kalman_info_t *info)
{
    kalman_info_t dummy;
    kalman_info_t *inf = info ? info : &dummy;
    if (z > KALMAN_Z_MAX) {
        z = KALMAN_Z_MAX;
    } else if (z < -KALMAN_Z_MAX) {
        z = -KALMAN_Z_MAX;
    }
    if (f->r < p->r_min) {
        f->r = p->r_min; /* R_min may have been raised at run time */
    }
    if (!f->init) {
        f->init = 1;
        f->x = z;
        f->p = f->r;
        inf->y = 0;
        inf->s = f->r;
        inf->k = 65536u;
        inf->outcome = KALMAN_INIT;
        return f->x;
    }
    uint32_t p_prior = sat_add(f->p, p->q);
    const int32_t y = z - f->x; /* |y| < 2^25 */
    uint32_t s = sat_add(p_prior, f->r);
    const uint32_t uy = y < 0 ? (uint32_t)-y : (uint32_t)y;
    const uint32_t y2 = mul_shr(uy, uy, 12, 0); /* Q16 -> Q4, saturated (|y| > 16 m/s^2) */
    uint8_t outcome = KALMAN_ACCEPTED;
    /* the run: consecutive innovations on one side, each beyond g/2 sigma */
    if (p->gate && !y2_small(y2, s, p->gate2)) {
        if (f->outliers && (y < 0) != (f->run_neg != 0)) {
            f->outliers = 0; /* the other side starts a new run */
        }
        f->run_neg = y < 0;
        if (f->outliers < 255u) {
            f->outliers++;
        }
    } else {
        f->outliers = 0;
    }
    const uint8_t outlier = p->gate && mul_gt(y2, 10000u, p->gate2, s); /* y^2 / S > g^2 */
    if (f->outliers > p->release || (!outlier && f->outliers >= KALMAN_RUN_CONFIRM)) {
        /* the gate lets go: a real change, not an impulse */
        p_prior = sat_add(p_prior, y2);
        s = sat_add(p_prior, f->r);
        outcome = KALMAN_RELEASED;
        f->outliers = 0;
    } else if (outlier) {
        /* rejected, prediction only */
        f->p = p_prior;
        inf->y = y;
        inf->s = s;
        inf->k = 0;
        inf->outcome = KALMAN_REJECTED;
        return f->x;
    }
    const uint32_t k = ratio_q16(p_prior, s);
    const uint32_t dx = mul_shr(uy, k, 16, 1); /* |K y| <= |y| */
    f->x += y < 0 ? -(int32_t)dx : (int32_t)dx;
    f->p = mul_shr(65536u - k, p_prior, 16, 1);
    if (p->adapt && outcome == KALMAN_ACCEPTED) {
        uint32_t d = p->one_minus_b;
        if (f->bk) {
            d = ((uint32_t)p->one_minus_b << 16) / (65536u - f->bk);
            if (d > 65536u) {
                d = 65536u;
            }
            f->bk = (uint16_t)mul_shr(f->bk, p->b, 16, 1);
        }
        /* R = (1 - d) R + d (y^2 - P-), as (2^16 - d) R + d y^2 - d P-, floored at 0, then R_min */
        const uint32_t r = blend_q16(f->r, y2, p_prior, d);
        f->r = r < p->r_min ? p->r_min : r;
    }
    inf->y = y;
    inf->s = s;
    inf->k = k;
    inf->outcome = outcome;
    return f->x;
}

int16_t kalman_milli(const kalman_t *f)
{
    const int32_t x = f->x;
    int32_t m = x >= 0 ? (x + 128) / 256 : -((-x + 128) / 256);
    if (m > 32767) {
        m = 32767;
    } else if (m < -32768) {
        m = -32768;
    }
    return (int16_t)m;
}
