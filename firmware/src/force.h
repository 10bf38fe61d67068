/* Force guard (paper 1, Sec. III.C and Fig. 6, safety monitoring layer): the zone of the endoscope
 * contact force against the active tissue profile. Pure: ADC counts in, zone out; no I/O, no clock.
 *
 * The three channels A0..A2 are counts 0..1023 with 512 = 0 N and full scale +-FS
 * (firmware.force.adc_full_scale_n). The magnitude is compared squared, in counts^2, against
 * thresholds converted once per configuration change: |F| >= eps  <=>  sum (c_i - 512)^2 >= (eps*512/FS)^2.
 * Thresholds are rounded down (the zone is entered at, or a fraction of a count before, eps), so
 * rounding can only make the guard stricter.
 *
 * Zones with hysteresis h: NORMAL -> SLOW at |F| >= eps_L, SLOW -> NORMAL below eps_L - h;
 * STOP at |F| >= eps_H (at once, no hysteresis on entry), STOP -> SLOW below eps_H - h. The stop
 * latch itself lives in safety.c: the zone only says what the force is doing now. */
#ifndef RAESS_FORCE_H
#define RAESS_FORCE_H

#include <stdint.h>

#define FORCE_ADC_ZERO 512
#define FORCE_ADC_MAX 1023

typedef enum { FORCE_NORMAL = 0, FORCE_SLOW = 1, FORCE_STOP = 2 } force_zone_t;

typedef struct {
    uint32_t enter_slow; /* counts^2 */
    uint32_t leave_slow;
    uint32_t enter_stop;
    uint32_t leave_stop;
    uint32_t mag2;      /* last sample's squared magnitude, counts^2 */
    int16_t c[3];       /* last sample, counts relative to 512 */
    uint8_t zone;       /* force_zone_t */
} force_guard_t;

/* Threshold in counts^2 for a force in 0.1 mN (the DBC ForceEps* raw unit), floor-rounded. */
uint32_t force_threshold_counts2(int32_t force_raw, int32_t full_scale_raw);

/* Thresholds from eps_L, eps_H, hysteresis (0.1 mN) and the ADC full scale (0.1 mN). Keeps the zone. */
void force_configure(force_guard_t *g, int32_t eps_low, int32_t eps_high, int32_t hysteresis,
                     int32_t full_scale);

/* Start in NORMAL with no sample. */
void force_init(force_guard_t *g);

/* One sample of A0, A1, A2 (counts); returns the new zone. */
force_zone_t force_update(force_guard_t *g, uint16_t a0, uint16_t a1, uint16_t a2);

/* The last sample for the Force frame, in its raw unit 0.02 N: per axis and magnitude (saturated to
 * the signal ranges -2048..2047 and 0..4095). */
void force_frame_values(const force_guard_t *g, int32_t full_scale, int16_t f[3], uint16_t *magnitude);

/* floor(sqrt(v)) */
uint16_t force_isqrt(uint32_t v);

#endif /* RAESS_FORCE_H */
