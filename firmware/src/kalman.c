#include "kalman.h"

#define U32_MAX 0xFFFFFFFFul

/* C < ALARM before an increment, so C + U fits its byte; and a segment that reaches the alarm has at
 * least one sample besides the alarm's own (C rises by at most U a sample from 0) */
_Static_assert(KALMAN_CUSUM_ALARM + KALMAN_CUSUM_UP <= 255u, "the CUSUM statistic is a uint8_t");
_Static_assert(KALMAN_CUSUM_ALARM > KALMAN_CUSUM_UP, "the segment must not be empty at the alarm");

/* noinline throughout: each helper is used a few times, and on the AVR every inlined copy of 32-bit
 * arithmetic costs flash (the image is within a few hundred bytes of its 16 KB budget); noinline is a
 * GCC/Clang attribute, harmless elsewhere */
__attribute__((noinline)) static uint32_t sat_add(uint32_t a, uint32_t b)
{
    const uint32_t s = a + b;
    return s < a ? U32_MAX : s;
}

__attribute__((noinline)) static int32_t clamp(int32_t v, int32_t lo, int32_t hi)
{
    return v < lo ? lo : v > hi ? hi : v;
}

__attribute__((noinline)) static uint32_t sat_q4(int32_t raw)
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

/* a 64-bit value as its halves: the AVR code never needs 64-bit arithmetic */
typedef struct {
    uint32_t lo, hi;
} u64_t;

/* the full 64-bit product a * b (returned in registers: no memory traffic) */
__attribute__((noinline)) static u64_t mul32(uint32_t a, uint32_t b)
{
    const uint16_t al = (uint16_t)a, ah = (uint16_t)(a >> 16);
    const uint16_t bl = (uint16_t)b, bh = (uint16_t)(b >> 16);
    const uint32_t ll = mul16(al, bl);
    const uint32_t m1 = mul16(al, bh);
    const uint32_t m2 = mul16(ah, bl);
    u64_t r;
    r.hi = mul16(ah, bh);
    const uint32_t mid = m1 + m2;
    if (mid < m1) {
        r.hi += 0x10000ul; /* the carry of the middle sum is worth 2^48 */
    }
    r.lo = ll + (mid << 16);
    r.hi += (mid >> 16) + (r.lo < ll ? 1u : 0u);
    return r;
}

/* (ah:al) > (bh:bl) */
__attribute__((noinline)) static uint8_t gt64(uint32_t ah, uint32_t al, uint32_t bh, uint32_t bl)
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

/* v = num * 2^16 + lo with num < den: floor(v / den) (it fits 16 bits) in the low half, the remainder
 * in the high half (in registers: no memory traffic). Restoring long division of one 32-bit register,
 * remainder : dividend, the quotient bits shifted in as the dividend's bits shift out: a 32/16
 * division instead of libgcc's 32/32 one. */
__attribute__((noinline)) static uint32_t div_q16(uint32_t v, uint16_t den)
{
#if defined(__AVR__)
    /* avr-gcc -Os makes ~22 cycles a bit of the C loop below; this is ~14 (a carry out of the
     * remainder means it exceeds den: subtract, modulo 2^16; inc sets the bit the shift cleared) */
    uint8_t n = 16;
    __asm__("1:\n\t"
            "lsl  %A0\n\t"
            "rol  %B0\n\t"
            "rol  %C0\n\t"
            "rol  %D0\n\t"
            "brcs 2f\n\t"
            "cp   %C0, %A2\n\t"
            "cpc  %D0, %B2\n\t"
            "brcs 3f\n\t"
            "2:\n\t"
            "sub  %C0, %A2\n\t"
            "sbc  %D0, %B2\n\t"
            "inc  %A0\n\t"
            "3:\n\t"
            "dec  %1\n\t"
            "brne 1b"
            : "+r"(v), "+r"(n)
            : "r"(den));
#else
    for (uint8_t i = 0; i < 16u; i++) {
        const uint8_t carry = (uint8_t)(v >> 31);
        v <<= 1;
        if (carry || (uint16_t)(v >> 16) >= den) {
            v = v - ((uint32_t)den << 16) + 1u; /* modulo 2^32: the true 2^16 + r - den < den fits */
        }
    }
#endif
    return v;
}

/* floor(num / den) for den >= 1: two 16-bit digits of long division (the first only when needed) */
__attribute__((noinline)) static uint32_t div32(uint32_t num, uint16_t den)
{
    uint32_t h = num >> 16; /* the high quotient digit : the remainder so far */
    if ((uint16_t)h >= den) {
        h = div_q16(h, den);
        h = (h >> 16) | (h << 16);
    }
    const uint32_t l = div_q16((h << 16) | (uint16_t)num, den);
    return (h & 0xFFFF0000ul) | (uint16_t)l;
}

/* round(num * 2^16 / den) for 0 <= num <= den, den > 0: den scaled down to 16 bits (relative error
 * < 2^-15) and num by the same shift, the bits it loses kept as the division's low word (so a small
 * ratio keeps its relative precision too) */
__attribute__((noinline)) static uint32_t ratio_q16(uint32_t num, uint32_t den)
{
    uint16_t lo = 0;
    while (den > 0xFFFFu) {
        lo = (uint16_t)((lo >> 1) | ((uint16_t)(num & 1u) << 15));
        num >>= 1;
        den >>= 1;
    }
    if (num >= den) {
        return 65536u;
    }
    const uint32_t qr = div_q16((num << 16) | lo, (uint16_t)den);
    /* floor((N + floor(den / 2)) / den) = q + (rem + floor(den / 2) >= den) */
    return (uint16_t)qr + ((qr >> 16) + (den >> 1) >= den ? 1u : 0u);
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
    /* the window W = round(1 / (1 - b)), b = forgetting 1e-4 clamped to 0.5 .. 0.9999 */
    const uint16_t den = (uint16_t)(10000 - clamp(forgetting, 5000, 9999));
    p->w = (uint16_t)((10000u + den / 2u) / den);
    const uint16_t g = (uint16_t)clamp(gate_sigma, 0, 65535);
    p->gate2 = mul16(g, g);
    p->release = (uint8_t)clamp(gate_release, 0, 255);
    p->adapt = 1;
    p->gate = 1;
}

void kalman_init(kalman_t *f, const kalman_params_t *p)
{
    *f = (kalman_t){0};
    f->p = p->r_init;
    kalman_restart_adaptation(f, p);
}

void kalman_restart_adaptation(kalman_t *f, const kalman_params_t *p)
{
    f->r = p->r_init;
    f->n = 0; /* the first update has d = 1 */
    f->cusum = 0;
}

/* noinline: with -flto avr-gcc inlines it into the main loop, its one caller, where it took ~800 bytes
 * more flash than out of line */
__attribute__((noinline)) int32_t kalman_step(kalman_t *f, const kalman_params_t *p, int32_t z,
                                              kalman_info_t *info)
{
    z = clamp(z, -KALMAN_Z_MAX, KALMAN_Z_MAX);
    uint32_t r = f->r;
    if (r < p->r_min) {
        r = p->r_min; /* R_min may have been raised at run time */
    }
    int32_t y = 0;
    uint32_t s = r;
    uint32_t k = 65536u;
    uint8_t outcome = KALMAN_INIT;
    if (!f->init) {
        f->init = 1;
        f->x = z;
        f->p = r;
    } else {
        uint32_t p_prior = sat_add(f->p, p->q);
        y = z - f->x; /* |y| < 2^25 */
        s = sat_add(p_prior, r);
        const uint32_t uy = y < 0 ? 0u - (uint32_t)y : (uint32_t)y;
        /* y^2 >> 12 (Q16 -> Q4) = the high half of (2^10 y)^2, saturated from |y| >= 2^22 (16 m/s^2) */
        const uint32_t y2 = uy >= (1ul << 22) ? U32_MAX : mul32(uy << 10, uy << 10).hi;
        outcome = KALMAN_ACCEPTED;
        uint8_t large = 0;
        uint8_t outlier = 0;
        if (p->gate || p->adapt) {
            /* G = g^2 S and Y = 10^4 y^2 (both in 1e-4 sigma^2 units) */
            const u64_t g2s = mul32(p->gate2, s);
            const u64_t y4 = mul32(y2, 10000u); /* < 2^46 */
            /* large: beyond g/2 sigma, i.e. not G > 4 Y */
            large = !gt64(g2s.hi, g2s.lo, (y4.hi << 2) | ((uint8_t)(y4.lo >> 24) >> 6), y4.lo << 2);
            outlier = p->gate && gt64(y4.hi, y4.lo, g2s.hi, g2s.lo); /* y^2 / S > g^2 */
        }
        if (p->gate && large) {
            /* the run: consecutive large innovations on one side */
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
        if (p->adapt) {
            /* the change detector (CUSUM on the large indicator) */
            if (large) {
                if (!f->cusum) {
                    f->seg = 0; /* a new segment: the change would have started here */
                    f->seg_n = 0;
                }
                f->cusum = (uint8_t)(f->cusum + KALMAN_CUSUM_UP);
            } else if (f->cusum) {
                f->cusum--;
            }
            if (f->cusum >= KALMAN_CUSUM_ALARM) {
                /* the noise has risen: R from the segment alone, worth its m >= 1 samples; P- at least R */
                const uint32_t m = div32(f->seg, f->seg_n);
                r = m > sat_add(p_prior, p->r_min) ? m - p_prior : p->r_min;
                f->n = f->seg_n;
                f->cusum = 0;
                if (p_prior < r) {
                    p_prior = r;
                }
                s = sat_add(p_prior, r);
            } else if (f->cusum && f->seg_n < 255u) {
                f->seg = sat_add(f->seg, y2);
                f->seg_n++;
            }
        }
        if (f->outliers > p->release) {
            /* the gate lets go: a real change, not an impulse */
            p_prior = sat_add(p_prior, y2);
            s = sat_add(p_prior, r);
            outcome = KALMAN_RELEASED;
            f->outliers = 0;
        } else if (outlier) {
            outcome = KALMAN_REJECTED; /* prediction only */
        }
        if (outcome == KALMAN_REJECTED) {
            f->p = p_prior;
            k = 0;
        } else {
            /* K = P- / S in Q16 and P = (1 - K) P- = K R: with a = min(P-, R) and L = a / S <= 1/2 (the
             * smaller of K and 1 - K), P = a (1 - L), whose factor 1 - L >= 1/2 keeps its relative
             * precision (after a release K ~ 1 and 1 - K is a few LSB) */
            const uint32_t a = p_prior <= r ? p_prior : r;
            const uint32_t l = ratio_q16(a, s);
            k = a == p_prior ? l : 65536u - l;
            const uint32_t dx = mul_q16(uy, k); /* |K y| <= |y| */
            f->x = (int32_t)((uint32_t)f->x + (y < 0 ? 0u - dx : dx));
            f->p = mul_q16(a, 65536u - l);
        }
        if (p->adapt && outcome == KALMAN_ACCEPTED) {
            /* R = (1 - 1/n) R + (1/n) (y^2 - P-) = R + (y^2 - S) / n, n = min(updates, W): exact to
             * the Q4 LSB (a weight in Q16 would be 0.7 % off at W = 1000); floored at 0, then R_min */
            if (f->n < p->w) {
                f->n++;
            }
            if (y2 >= s) {
                r = sat_add(r, div32(y2 - s, f->n));
            } else {
                const uint32_t dec = div32(s - y2, f->n);
                r = dec < r ? r - dec : 0u;
            }
            if (r < p->r_min) {
                r = p->r_min;
            }
        }
    }
    f->r = r;
    if (info) {
        info->y = y;
        info->s = s;
        info->k = k;
        info->outcome = outcome;
    }
    return f->x;
}

int16_t kalman_milli(const kalman_t *f)
{
    /* round half away from zero: floor((x + 128) / 2^8) for x >= 0, floor((x + 127) / 2^8) below
     * (GCC's >> of a negative int32 is arithmetic: a shift, not a libgcc division on the AVR);
     * |x| <= 2^24 + 2^25: no overflow */
    const int32_t x = f->x;
    return (int16_t)clamp((x + (x < 0 ? 127 : 128)) >> 8, -32768, 32767);
}
