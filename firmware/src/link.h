/* Frame dispatch between the transports (SLCAN serial link, CAN) and the application:
 * receive = bytes -> SLCAN -> known ID / length -> E2E check -> handler (OK frames only);
 * send = E2E stamp (per-message counter) -> every transport. */
#ifndef RAESS_LINK_H
#define RAESS_LINK_H

#include <stdint.h>

#include "e2e.h"
#include "hal.h"
#include "slcan.h"

#define LINK_RX_COUNT 10u /* messages the host sends (DBC sender HOST) */
#define LINK_TX_COUNT 8u  /* messages the firmware sends */

typedef struct {
    e2e_checker_t chk;
    e2e_sm_t sm;
} link_rx_t;

/* Called for each received frame that passed the E2E check with status OK. */
typedef void (*link_handler_t)(const hal_frame_t *f);

typedef struct {
    slcan_reader_t slcan;
    link_rx_t rx[LINK_RX_COUNT];
    e2e_tx_t tx[LINK_TX_COUNT];
    e2e_sm_cfg_t sm_cfg;
    link_handler_t handler;
    uint8_t rejected;     /* mod 256: SLCAN syntax, E2E error, unknown ID, bad length */
    uint8_t e2e_error;    /* sticky: an E2E ERROR was seen */
    uint16_t tx_dropped;  /* frames no transport accepted (saturating) */
} link_t;

void link_init(link_t *l, uint8_t max_delta, const e2e_sm_cfg_t *sm_cfg, link_handler_t handler);

/* Read whatever the transports have received and dispatch it. Never blocks. */
void link_poll(link_t *l);

/* Feed received serial bytes (link_poll does this; exposed for tests and fuzzing). */
void link_rx_bytes(link_t *l, const uint8_t *buf, uint16_t n);

/* Check one received frame and hand it to the handler if OK. Returns its E2E status
 * (E2E_ERROR also for unknown IDs and extended frames). */
e2e_status_t link_rx_frame(link_t *l, const hal_frame_t *f);

/* The receiver state of message id (E2E_SM_NODATA for an ID we do not receive). */
e2e_sm_state_t link_rx_state(const link_t *l, uint16_t id);

/* Stamp counter + CRC into data (8 bytes) and send on every transport.
 * Returns the counter used, and counts a drop if no transport took it. */
uint8_t link_send(link_t *l, uint16_t id, uint8_t data[8]);

#endif /* RAESS_LINK_H */
