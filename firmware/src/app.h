/* The application, Arduino style: the target's main calls setup() once, then loop() forever
 * (natively once per 1 ms tick; on the AVR whenever an interrupt wakes it).
 *
 * Each 1 ms tick: force sample (A0..A2) -> force guard -> safety -> run permit (D7) written at once;
 * received frames (heartbeat, stop, authenticated commands); watchdog; permit again; SafetyState sent
 * first in the tick whenever anything in it changed, else every 10 ms; pedals (D2, D3) sampled and
 * debounced; the IMU (MPU-6050 at 0x68) read every 5 ms (200 Hz) and its six axes filtered two per
 * tick over the next three ticks; telemetry at the DBC cycle times, phase-shifted so that no tick
 * carries more than a couple of frames. */
#ifndef RAESS_APP_H
#define RAESS_APP_H

#include <stdint.h>

#include "cfg.h"
#include "debounce.h"
#include "force.h"
#include "kalman.h"
#include "link.h"
#include "safety.h"
#include "secoc.h"

/* An authenticated command acts only if its auth frame arrives within this time (the host sends the
 * pair back to back; the bound only limits how long a data frame may wait). */
#define APP_AUTH_TIMEOUT_MS 100u

/* A command's MAC (16 half SipRounds, ~2.5 ticks of the AVR in all) is computed half a round per tick,
 * in the three ticks of five that filter at most one IMU axis: the force guard must run in every tick
 * (measured in `make bench`, avr). The verdict is due this long after the auth frame, on every target
 * (the AVR's ticks may run late; a native and an AVR build in lockstep give the same frames). */
#define APP_MAC_VERDICT_MS 40u

/* FwStatus.FaultFlags bits (DBC comment). */
#define APP_FAULT_IMU (1u << 0)
#define APP_FAULT_FORCE (1u << 1)
#define APP_FAULT_CONFIG (1u << 3)
#define APP_FAULT_E2E (1u << 4)
#define APP_FAULT_AUTH (1u << 5)

/* MPU-6050 */
#define APP_IMU_ADDR 0x68u
#define APP_IMU_REG_DATA 0x3Bu       /* ACCEL_XOUT_H .. GYRO_ZOUT_L, 14 bytes big-endian */
#define APP_IMU_REG_GYRO_CONFIG 0x1Bu
#define APP_IMU_REG_ACCEL_CONFIG 0x1Cu
#define APP_IMU_REG_PWR_MGMT_1 0x6Bu
#define APP_IMU_REG_WHO_AM_I 0x75u
#define APP_IMU_WHO_AM_I 0x68u
#define APP_IMU_ACCEL_FS 0x08u /* AFS_SEL = 1: +-4 g, 8192 LSB/g */
#define APP_IMU_GYRO_FS 0x08u  /* FS_SEL = 1: +-500 deg/s, 65.5 LSB/(deg/s) */
#define APP_IMU_PERIOD_MS (1000u / RAESS_CFG_IMU_RATE_HZ)

void setup(void);
void loop(void);

/* IMU counts -> filter input (Q8 of mm/s^2 or mrad/s): exposed for tests. */
int32_t app_accel_q8(int16_t counts);
int32_t app_gyro_q8(int16_t counts);

/* Read-only views for tests. */
const link_t *app_link(void);
const cfg_t *app_cfg(void);
const safety_t *app_safety(void);
const force_guard_t *app_force(void);
const debounce_t *app_pedal(uint8_t right);
const kalman_t *app_kalman(uint8_t axis); /* 0..2 accel x, y, z; 3..5 gyro x, y, z */
const kalman_params_t *app_kalman_params(void);
uint8_t app_profile(void);
uint8_t app_mode(void);
uint8_t app_fault_flags(void);
const secoc_t *app_secoc(void);
uint16_t app_auth_rejects(void);

#endif /* RAESS_APP_H */
