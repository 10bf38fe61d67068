/* E2E protection, AUTOSAR Profile 11 style (protocol/raess.dbc comment, host/raess/e2e.py).
 * Byte 0 = CRC-8 SAE-J1850 (poly 0x1D, init 0x00, no final XOR) over DataID low, DataID high and
 * bytes 1..n-1; low nibble of byte 1 = alive counter 0..14. Pure: no I/O, no clock. */
#ifndef RAESS_E2E_H
#define RAESS_E2E_H

#include <stdint.h>

#define E2E_COUNTER_MODULUS 15u /* counter 0..14; 15 is never valid */
#define E2E_WINDOW_MAX 16u      /* upper bound of e2e.window_size */

typedef enum { E2E_OK = 0, E2E_REPEATED, E2E_WRONGSEQUENCE, E2E_ERROR } e2e_status_t;

typedef enum { E2E_SM_NODATA = 0, E2E_SM_INIT, E2E_SM_VALID, E2E_SM_INVALID } e2e_sm_state_t;

uint8_t e2e_crc8(uint16_t data_id, const uint8_t *data, uint8_t len);

/* Write counter into byte 1's low nibble, then the CRC into byte 0. len >= 2. */
void e2e_protect(uint8_t *data, uint8_t len, uint16_t data_id, uint8_t counter);

/* Sender side: one alive counter per message. */
typedef struct {
    uint8_t counter;
} e2e_tx_t;

/* Protect with the current counter and advance it (14 wraps to 0). Returns the counter used. */
uint8_t e2e_tx_protect(e2e_tx_t *tx, uint8_t *data, uint8_t len, uint16_t data_id);

/* Receiver side: per-message frame check. */
typedef struct {
    uint16_t data_id;
    uint8_t length;     /* expected DLC */
    uint8_t max_delta;  /* largest counter step still OK (frames lost in between) */
    uint8_t last_counter;
    uint8_t have_last;
} e2e_checker_t;

void e2e_checker_init(e2e_checker_t *c, uint16_t data_id, uint8_t length, uint8_t max_delta);
e2e_status_t e2e_check(e2e_checker_t *c, const uint8_t *data, uint8_t len);

/* Windowed state machine NODATA -> INIT -> VALID <-> INVALID (AUTOSAR E2E_SM). */
typedef struct {
    uint8_t window_size; /* clamped to 1..E2E_WINDOW_MAX */
    uint8_t min_ok_init;
    uint8_t min_ok_invalid;
    uint8_t max_error_valid;
} e2e_sm_cfg_t;

typedef struct {
    uint32_t hist; /* ring of the last window_size statuses, 2 bits each (RAM: 10 receivers on an AVR) */
    uint8_t head;
    uint8_t count;
    uint8_t state; /* e2e_sm_state_t */
} e2e_sm_t;

void e2e_sm_init(e2e_sm_t *sm);
e2e_sm_state_t e2e_sm_feed(e2e_sm_t *sm, const e2e_sm_cfg_t *cfg, e2e_status_t status);

const char *e2e_status_name(e2e_status_t s);

#endif /* RAESS_E2E_H */
