/* Adaptive Kalman filter per IMU axis (paper 1, Sec. III.B and Fig. 5: "filter out impurity mutation
 * information"), in fixed point. Pure: no I/O, no clock; one call per sample (200 Hz).
 *
 * Model (chosen for the AVR): one state per axis, a random walk  x_k = x_{k-1} + w,  z_k = x_k + v,
 * w ~ N(0, Q), v ~ N(0, R_k). A 2-state [value, rate] model would triple the multiplications and
 * need a 2x2 covariance per axis, for a derivative (jerk, angular acceleration) nobody uses and which
 * overshoots on the steps the gate is meant to follow; the 1-state filter costs one 32/16 division
 * (two while b^k has not underflowed) and a handful of 32x32 multiplications per step (~3000 AVR cycles,
 * no 64-bit arithmetic) and 16 bytes of RAM per axis.
 *
 * Step (k = number of accepted updates so far + 1):
 *   predict   P- = P + Q
 *   innovate  y = z - x,  S = P- + R  (S >= R >= R_min > 0: kept positive by the R clamp)
 *   gate      a run = consecutive innovations beyond g/2 sigma, all on the same side of x.
 *             y^2 > g^2 S is an outlier and rejected (x kept, P = P-), unless the run has grown past
 *             N (gate_release): then it is a genuine change and released: P- += y^2 (the model admits
 *             the jump), then updated, without adapting R from it. An inlier that is the
 *             KALMAN_RUN_CONFIRM-th or later sample of a run is released the same way (a real step
 *             near the gate gives a mix of outliers and large same-side inliers, and the normal gain
 *             alone would creep up on it); in Gaussian noise a run of 2 has probability ~2 (0.023)^2
 *             per sample, a run of N+1 = 6 ~(0.023)^6.
 *   update    K = P- / S,  x += K y,  P = (1 - K) P-
 *   adapt     Sage-Husa with forgetting factor b (Sage & Husa 1969; ANCHORS.md):
 *             d_k = (1 - b) / (1 - b^k),  R = (1 - d_k) R + d_k (y^2 - P-),  R = max(R, R_min)
 * The first sample initialises x = z, P = R = R_init.
 *
 * Fixed-point formats: x, z, y in Q8 of the milli-unit (1/256 mm/s^2 or 1/256 mrad/s; int32, clamped
 * to +-2^24); P, Q, R, S in Q4 of the micro-unit^2 (1/16 of 1e-6 (m/s^2)^2, the ConfigCmd raw unit;
 * uint32); K, d_k, b, b^k in Q16. */
#ifndef RAESS_KALMAN_H
#define RAESS_KALMAN_H

#include <stdint.h>

#define KALMAN_Z_MAX (1l << 24)
#define KALMAN_RUN_CONFIRM 2u /* an inlier this deep in a run of large same-side innovations is a step */

enum { KALMAN_INIT = 0, KALMAN_ACCEPTED = 1, KALMAN_REJECTED = 2, KALMAN_RELEASED = 3 };

typedef struct {
    uint32_t q;          /* Q4 */
    uint32_t r_init;     /* Q4 */
    uint32_t r_min;      /* Q4 */
    uint32_t gate2;      /* gate^2 in 1e-4 sigma^2 (gate_sigma raw is 1e-2 sigma) */
    uint16_t b;          /* forgetting factor, Q16 */
    uint16_t one_minus_b;
    uint8_t release;     /* consecutive outliers rejected before the gate lets go */
    uint8_t adapt;       /* 0: R fixed at R_init */
    uint8_t gate;        /* 0: no gating */
} kalman_params_t;

typedef struct {
    int32_t x;       /* estimate, Q8 */
    uint32_t p;      /* Q4 */
    uint32_t r;      /* Q4 */
    uint16_t bk;     /* b^k, Q16; 0 once it has underflowed (then d_k = 1 - b) */
    uint8_t outliers; /* length of the current run of large same-side innovations */
    uint8_t run_neg;  /* the run's side: 1 = innovations below the estimate */
    uint8_t init;
} kalman_t;

typedef struct {
    int32_t y;       /* innovation, Q8 */
    uint32_t s;      /* innovation variance, Q4 */
    uint32_t k;      /* gain, Q16 */
    uint8_t outcome; /* KALMAN_* */
} kalman_info_t;

/* Parameters from the ConfigCmd raw units: noises 1e-6, forgetting 1e-4, gate 1e-2 sigma. */
void kalman_params(kalman_params_t *p, int32_t process_noise, int32_t meas_noise_init,
                   int32_t meas_noise_min, int32_t forgetting, int32_t gate_sigma,
                   int32_t gate_release);

void kalman_init(kalman_t *f, const kalman_params_t *p);

/* Restart the R adaptation (R = R_init, k = 1) keeping x and P: after a parameter change. */
void kalman_restart_adaptation(kalman_t *f, const kalman_params_t *p);

/* One sample z (Q8); returns the new estimate (Q8). info may be NULL. */
int32_t kalman_step(kalman_t *f, const kalman_params_t *p, int32_t z, kalman_info_t *info);

/* Estimate in the milli-unit (rounded, saturated to int16: the ImuAccel / ImuGyro raw unit). */
int16_t kalman_milli(const kalman_t *f);

#endif /* RAESS_KALMAN_H */
