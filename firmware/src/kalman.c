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

/* The wide arithmetic, without 64-bit operations: the AVR has an 8x8 multiplier and libgcc's 64-bit
 * multiply, shift and 32-bit division routines were over half of the filter's time. Everything is built
 * from 16x16->32 products (avr-gcc: __umulhisi3, ~20 cycles) and gives exactly the results of the plain
 * 64-bit expressions (noted with each function). noinline: each is used a few times, and on the AVR
 * an inlined copy costs flash (noinline is a GCC/Clang attribute, harmless elsewhere). */

__attribute__((always_inline)) static inline uint32_t mul16(uint16_t a, uint16_t b)
{
#if defined(__AVR__) && defined(__AVR_HAVE_MUL__)
    /* avr-gcc -Os widens this to libgcc's 32x32 __mulsi3 (~3x the time): the four hardware MULs
     * directly, as libgcc's __umulhisi3 does (r0/r1 are MUL's result; r1 is zero again at the end) */
    uint32_t r;
    uint8_t z;
    __asm__("mul  %A2, %A3\n\t"
            "movw %A0, r0\n\t"
            "mul  %B2, %B3\n\t"
            "movw %C0, r0\n\t"
            "clr  %1\n\t"
            "mul  %A2, %B3\n\t"
            "add  %B0, r0\n\t"
            "adc  %C0, r1\n\t"
            "adc  %D0, %1\n\t"
            "mul  %B2, %A3\n\t"
            "add  %B0, r0\n\t"
            "adc  %C0, r1\n\t"
            "adc  %D0, %1\n\t"
            "clr  __zero_reg__"
            : "=&r"(r), "=&r"(z)
            : "r"(a), "r"(b));
    return r;
#else
    return (uint32_t)a * b;
#endif
}

/* a * b = *hi * 2^32 + return value (the full 64-bit product) */
__attribute__((noinline)) static uint32_t mul32(uint32_t a, uint32_t b, uint32_t *hi)
{
    const uint16_t al = (uint16_t)a, ah = (uint16_t)(a >> 16);
    const uint16_t bl = (uint16_t)b, bh = (uint16_t)(b >> 16);
    const uint32_t ll = mul16(al, bl);
    const uint32_t m1 = mul16(al, bh);
    const uint32_t m2 = mul16(ah, bl);
    uint32_t h = mul16(ah, bh);
    const uint32_t mid = m1 + m2;
    if (mid < m1) {
        h += 0x10000ul; /* the carry of the middle sum is worth 2^48 */
    }
    const uint32_t lo = ll + (mid << 16);
    h += (mid >> 16) + (lo < ll ? 1u : 0u);
    *hi = h;
    return lo;
}

/* v, opaque to the optimiser: keeps a shift by 12 as a byte move plus a shift by 4 (avr-gcc -Os
 * otherwise emits a 12-round bit loop) */
static inline uint32_t opaque(uint32_t v)
{
    __asm__("" : "+r"(v));
    return v;
}

/* (ah:al) > (bh:bl) */
static uint8_t gt64(uint32_t ah, uint32_t al, uint32_t bh, uint32_t bl)
{
    return ah > bh || (ah == bh && al > bl);
}

/* round(a * k / 2^16) for k <= 2^16: = min(((uint64_t)a * k + 2^15) >> 16, U32_MAX), never saturates */
__attribute__((noinline)) static uint32_t mul_q16(uint32_t a, uint32_t k)
{
    if (k >= 65536u) {
        return a;
    }
    return mul16((uint16_t)(a >> 16), (uint16_t)k) + ((mul16((uint16_t)a, (uint16_t)k) + 0x8000u) >> 16);
}

/* floor(num * 2^16 / den) for num < den <= 0xFFFF (< 2^16); *rem: the remainder. Restoring long
 * division, 16 quotient bits: a 32/16 division instead of libgcc's 32/32 one. */
__attribute__((noinline)) static uint16_t div_q16(uint16_t num, uint16_t den, uint16_t *rem)
{
    uint16_t r = num;
    uint16_t q = 0;
    for (uint8_t i = 0; i < 16u; i++) {
        const uint8_t carry = (uint8_t)(r >> 15);
        r = (uint16_t)(r << 1);
        q = (uint16_t)(q << 1);
        if (carry || r >= den) {
            r = (uint16_t)(r - den); /* modulo 2^16: the true value 2^16 + r - den < den fits */
            q |= 1u;
        }
    }
    *rem = r;
    return q;
}

/* round(((2^16 - d) r + d y2 - d p) / 2^16), floored at 0, for 1 <= d <= 2^16: the Sage-Husa blend.
 * As 48-bit values (high 32 bits, low 16 bits): (2^16 - d) r + d y2 <= 2^16 max(r, y2) < 2^48. */
__attribute__((noinline)) static uint32_t blend_q16(uint32_t r, uint32_t y2, uint32_t p, uint32_t d)
{
    if (d >= 65536u) {
        return y2 > p ? y2 - p : 0u;
    }
    const uint16_t e = (uint16_t)(65536u - d);
    const uint16_t dd = (uint16_t)d;
    /* each sum is a convex combination times 2^16 of 16-bit halves: < 2^32 */
    const uint32_t kl = mul16(e, (uint16_t)r) + mul16(dd, (uint16_t)y2);
    const uint32_t kh = mul16(e, (uint16_t)(r >> 16)) + mul16(dd, (uint16_t)(y2 >> 16)) + (kl >> 16);
    const uint32_t ml = mul16(dd, (uint16_t)p);
    const uint32_t mh = mul16(dd, (uint16_t)(p >> 16)) + (ml >> 16);
    const uint16_t kl16 = (uint16_t)kl, ml16 = (uint16_t)ml;
    if (kh < mh || (kh == mh && kl16 <= ml16)) {
        return 0;
    }
    const int32_t low = (int32_t)kl16 + 32768 - (int32_t)ml16; /* -32767 .. 98303 */
    uint32_t v = kh - mh;
    if (low < 0) {
        v -= 1u;
    } else if (low >= 65536) {
        v += 1u;
    }
    return v;
}

/* num / den in Q16 for 0 <= num <= den, den > 0: both scaled down to 16 bits first (relative error
 * < 2^-15), then round(num * 2^16 / den) */
static uint32_t ratio_q16(uint32_t num, uint32_t den)
{
    while (den > 0xFFFFu) {
        num >>= 1;
        den >>= 1;
    }
    if (den == 0 || num >= den) {
        return 65536u;
    }
    uint16_t rem;
    const uint32_t q = div_q16((uint16_t)num, (uint16_t)den, &rem);
    /* floor((num 2^16 + floor(den / 2)) / den) = q + (rem + floor(den / 2) >= den) */
    return q + ((uint32_t)rem + (den >> 1) >= den ? 1u : 0u);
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
    /* y^2 >> 12: Q16 -> Q4, saturated (|y| > 16 m/s^2) */
    uint32_t hi;
    uint32_t y2 = mul32(uy, uy, &hi);
    y2 = (hi >> 12) ? U32_MAX : (opaque(hi << 16) << 4) | (opaque(y2 >> 8) >> 4);
    uint8_t outcome = KALMAN_ACCEPTED;
    uint8_t outlier = 0;
    if (p->gate) {
        /* G = g^2 S and Y = 10^4 y^2 (both in 1e-4 sigma^2 units), as 64-bit values */
        uint32_t g_hi;
        const uint32_t g_lo = mul32(p->gate2, s, &g_hi);
        uint32_t y_hi;
        const uint32_t y_lo = mul32(y2, 10000u, &y_hi); /* < 2^46 */
        /* the run: consecutive innovations on one side, each beyond g/2 sigma
         * (not y^2 * 4 * 10^4 < g^2 S) */
        if (!gt64(g_hi, g_lo, (y_hi << 2) | ((uint8_t)(y_lo >> 24) >> 6), y_lo << 2)) {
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
        outlier = gt64(y_hi, y_lo, g_hi, g_lo); /* y^2 / S > g^2 */
    } else {
        f->outliers = 0;
    }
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
    const uint32_t dx = mul_q16(uy, k); /* |K y| <= |y| */
    f->x += y < 0 ? -(int32_t)dx : (int32_t)dx;
    f->p = mul_q16(p_prior, 65536u - k);
    if (p->adapt && outcome == KALMAN_ACCEPTED) {
        uint32_t d = p->one_minus_b;
        if (f->bk) {
            /* d = min((1 - b) 2^16 / (2^16 - b^k), 2^16), floor; once b^k has underflowed to 0 (after
             * ~360 updates at b = 0.97) d is the constant 1 - b and no division is left */
            const uint32_t den = 65536u - f->bk; /* 1 .. 65535 */
            if (p->one_minus_b >= den) {
                d = 65536u;
            } else {
                uint16_t rem;
                d = div_q16(p->one_minus_b, (uint16_t)den, &rem);
            }
            f->bk = (uint16_t)mul_q16(f->bk, p->b);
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
    const int32_t x = f->x; /* |x| <= 2^24 + 2^25: no overflow below */
    /* round half away from zero; unsigned shifts, not a signed division (a libgcc call on the AVR) */
    int32_t m = x >= 0 ? (int32_t)(((uint32_t)x + 128u) >> 8) : -(int32_t)(((uint32_t)-x + 128u) >> 8);
    if (m > 32767) {
        m = 32767;
    } else if (m < -32768) {
        m = -32768;
    }
    return (int16_t)m;
}
