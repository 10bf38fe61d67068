/* A scriptable HAL for unit tests and fuzzing: the test sets the clock and the received bytes, and
 * reads back what the application sent. */
#ifndef RAESS_HAL_FAKE_H
#define RAESS_HAL_FAKE_H

#include <stddef.h>
#include <stdint.h>

#include "hal.h"

void fake_reset(void);
void fake_set_millis(uint32_t ms);
/* Queue bytes for hal_serial_read. */
void fake_rx(const void *buf, size_t n);
/* Everything written by hal_serial_write since the last fake_tx_clear (NUL terminated). */
const char *fake_tx(void);
size_t fake_tx_len(void);
void fake_tx_clear(void);
/* Make hal_serial_write refuse (congested link). */
void fake_tx_block(int blocked);
uint8_t fake_pin(uint8_t pin);

#endif /* RAESS_HAL_FAKE_H */
