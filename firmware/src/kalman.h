/* Adaptive Kalman filter per IMU axis (paper 1, Sec. III.B and Fig. 5: "filter out impurity mutation
 * information"), in fixed point. Pure: no I/O, no clock; one call per sample (200 Hz).
 *
 * Model (chosen for the AVR): one state per axis, a random walk  x_k = x_{k-1} + w,  z_k = x_k + v,
 * w ~ N(0, Q), v ~ N(0, R_k). A 2-state [value, rate] model would triple the multiplications and
 * need a 2x2 covariance per axis, for a derivative (jerk, angular acceleration) nobody uses and which
 * overshoots on the steps the gate is meant to follow; the 1-state filter costs three 32/16 divisions
 * (one for K, one or two for R), a handful of 32x32 multiplications per step (~2900 AVR cycles, no
 * 64-bit arithmetic) and 23 bytes of RAM per axis.
 *
 * Step:
 *   predict   P- = P + Q
 *   innovate  y = z - x,  S = P- + R  (S >= R >= R_min > 0: kept positive by the R clamp)
 *   classify  large: y^2 >= (g/2)^2 S (beyond g/2 sigma);  outlier: y^2 > g^2 S
 *   detect    (adaptation on) a rise of the noise variance: Page's CUSUM on the large/not-large
 *             indicator (Page 1954; Basseville & Nikiforov 1993, Sec. 2.2): C = C + U for a large
 *             innovation, C = max(0, C - 1) otherwise, U = KALMAN_CUSUM_UP. The segment is the samples
 *             since C last left 0 (the estimate of the change time); their y^2 are summed. When C
 *             reaches KALMAN_CUSUM_ALARM (the alarm sample itself not in the segment) R restarts from
 *             the segment alone: R = max(mean(y^2) - P-, R_min) over its m samples, counted as m updates
 *             (n = m), and P- = max(P-, R) (the filter ran with the old R: its state error is not
 *             known, take it at least R), C = 0. With g = 4 a large innovation has probability 4.6 %
 *             in stationary noise and ~44 % right after a x10 variance step; U : 1 = 4 : 1 is the ratio
 *             of the log-likelihood ratios of the two rates (+2.27 : -0.53), and the alarm level 28
 *             gave no false alarm in 2e7 stationary samples (~28 h at 200 Hz) and a delay of 6 .. 33
 *             samples (median 18) on a x10 step. One-sided: a fall of the noise is followed by the
 *             window alone.
 *   gate      a run = consecutive large innovations all on the same side of x. An outlier is rejected
 *             (x kept, P = P-), unless it is the (N+1)-th or later of a run (N = gate_release): that
 *             sample, inlier or outlier, is released as a genuine change, not an impulse: P- += y^2
 *             (the model admits the jump), then updated, without adapting R from it. In Gaussian
 *             noise a run of 3 (N = 2) has probability ~2 (0.023)^3 = 2.4e-5 per sample.
 *   update    K = P- / S,  x += K y,  P = (1 - K) P-
 *   adapt     Sage-Husa (Sage & Husa, "Adaptive filtering with unknown prior statistics", JACC
 *             1969) on the accepted samples, with the forgetting factor b as its window
 *             W = round(1 / (1 - b)):  n = min(n + 1, W),
 *             R = (1 - 1/n) R + (1/n) (y^2 - P-) = R + (y^2 - S) / n,  R = max(R, R_min):
 *             the sample mean of the first W updates since the (re)start, then exponential forgetting
 *             with factor 1 - 1/W. The relative noise of the estimate is ~sqrt(2/n), then ~sqrt(1/W):
 *             3 % at W = 1000 (b = 0.999) where b = 0.97 gave 17 %.
 * The first sample initialises x = z, P = R = R_init, n = 0.
 *
 * Fixed-point formats: x, z, y in Q8 of the milli-unit (1/256 mm/s^2 or 1/256 mrad/s; int32, clamped
 * to +-2^24); P, Q, R, S in Q4 of the micro-unit^2 (1/16 of 1e-6 (m/s^2)^2, the ConfigCmd raw unit;
 * uint32, saturating); K in Q16. */
#ifndef RAESS_KALMAN_H
#define RAESS_KALMAN_H

#include <stdint.h>

#define KALMAN_Z_MAX (1l << 24)
#define KALMAN_CUSUM_UP 4u     /* change detector: increment for a large innovation (decrement 1) */
#define KALMAN_CUSUM_ALARM 28u /* change detector: alarm level */

enum { KALMAN_INIT = 0, KALMAN_ACCEPTED = 1, KALMAN_REJECTED = 2, KALMAN_RELEASED = 3 };

typedef struct {
    uint32_t q;          /* Q4 */
    uint32_t r_init;     /* Q4 */
    uint32_t r_min;      /* Q4 */
    uint32_t gate2;      /* gate^2 in 1e-4 sigma^2 (gate_sigma raw is 1e-2 sigma) */
    uint16_t w;          /* R's window W = round(1 / (1 - b)), b the forgetting factor: 2 .. 10000 */
    uint8_t release;     /* N: a run's (N+1)-th large same-side innovation is released */
    uint8_t adapt;       /* 0: R fixed at R_init */
    uint8_t gate;        /* 0: no gating */
} kalman_params_t;

typedef struct {
    int32_t x;       /* estimate, Q8 */
    uint32_t p;      /* Q4 */
    uint32_t r;      /* Q4 */
    uint32_t seg;    /* change detector: sum of y^2 over the segment, Q4, saturating */
    uint16_t n;      /* updates of R since its (re)start, at most W */
    uint8_t cusum;   /* change detector statistic C */
    uint8_t seg_n;   /* samples in seg (at most 255: later ones are not added) */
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

/* Restart the R adaptation (R = R_init, n = 0, detector cleared) keeping x and P: after a parameter
 * change. */
void kalman_restart_adaptation(kalman_t *f, const kalman_params_t *p);

/* One sample z (Q8); returns the new estimate (Q8). info may be NULL. */
int32_t kalman_step(kalman_t *f, const kalman_params_t *p, int32_t z, kalman_info_t *info);

/* Estimate in the milli-unit (rounded, saturated to int16: the ImuAccel / ImuGyro raw unit). */
int16_t kalman_milli(const kalman_t *f);

#endif /* RAESS_KALMAN_H */
