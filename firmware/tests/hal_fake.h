/* A scriptable HAL for unit tests and fuzzing: the test sets the clock, the received bytes and the
 * sensor inputs (ADC, pins, IMU registers), and reads back what the application sent. */
#ifndef RAESS_HAL_FAKE_H
#define RAESS_HAL_FAKE_H

#include <stddef.h>
#include <stdint.h>

#include "hal.h"

void fake_reset(void);
void fake_set_millis(uint32_t ms);
/* Advance the clock by ms on every serial read that returns data: time passes inside a tick. */
void fake_millis_per_read(uint32_t ms);
/* Queue bytes for hal_serial_read. */
void fake_rx(const void *buf, size_t n);
/* Everything written by hal_serial_write since the last fake_tx_clear (NUL terminated). */
const char *fake_tx(void);
size_t fake_tx_len(void);
void fake_tx_clear(void);
/* Make hal_serial_write refuse (congested link). */
void fake_tx_block(int blocked);
/* Level of an output pin as last written. */
uint8_t fake_pin(uint8_t pin);
/* Inputs: ADC counts (default 512), input pin levels (default high: pedals released). */
void fake_set_adc(uint8_t ch, uint16_t counts);
void fake_set_input(uint8_t pin, uint8_t level);
/* IMU at 0x68: the 14 data registers 0x3B..0x48; absent = NACK on every access. */
void fake_set_imu(const uint8_t regs[14]);
void fake_imu_absent(int absent);
/* What was last written to IMU register reg. */
uint8_t fake_imu_reg(uint8_t reg);
/* The EEPROM stand-in: kept across fake_reset (a reset keeps the EEPROM); erase = blank (0xFF). */
void fake_nv_erase(void);
uint8_t *fake_nv(void);
/* After each write, hal_nv_ready() reads false for this many calls (programming time). */
void fake_nv_set_busy(unsigned calls);
unsigned fake_nv_writes(void);
/* Number of hal_mark(m) calls since reset. */
unsigned fake_marks(uint8_t m);

#endif /* RAESS_HAL_FAKE_H */
