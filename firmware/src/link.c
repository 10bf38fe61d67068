#include "link.h"

#include <string.h>

#include "raess.h"

/* Index tables in code rather than const arrays: on the AVR const data is copied to RAM. */
static int rx_index(uint32_t id)
{
    switch (id) {
    case RAESS_STOP_REQUEST_FRAME_ID: return 0;
    case RAESS_HOST_HEARTBEAT_FRAME_ID: return 1;
    case RAESS_STOP_CLEAR_REQ_FRAME_ID: return 2;
    case RAESS_STOP_CLEAR_AUTH_FRAME_ID: return 3;
    case RAESS_PROFILE_CMD_FRAME_ID: return 4;
    case RAESS_PROFILE_AUTH_FRAME_ID: return 5;
    case RAESS_MODE_CMD_FRAME_ID: return 6;
    case RAESS_MODE_AUTH_FRAME_ID: return 7;
    case RAESS_CONFIG_CMD_FRAME_ID: return 8;
    case RAESS_CONFIG_AUTH_FRAME_ID: return 9;
    default: return -1;
    }
}

static uint16_t rx_id(unsigned idx)
{
    switch (idx) {
    case 0: return RAESS_STOP_REQUEST_FRAME_ID;
    case 1: return RAESS_HOST_HEARTBEAT_FRAME_ID;
    case 2: return RAESS_STOP_CLEAR_REQ_FRAME_ID;
    case 3: return RAESS_STOP_CLEAR_AUTH_FRAME_ID;
    case 4: return RAESS_PROFILE_CMD_FRAME_ID;
    case 5: return RAESS_PROFILE_AUTH_FRAME_ID;
    case 6: return RAESS_MODE_CMD_FRAME_ID;
    case 7: return RAESS_MODE_AUTH_FRAME_ID;
    case 8: return RAESS_CONFIG_CMD_FRAME_ID;
    default: return RAESS_CONFIG_AUTH_FRAME_ID;
    }
}

static int tx_index(uint16_t id)
{
    switch (id) {
    case RAESS_SAFETY_STATE_FRAME_ID: return 0;
    case RAESS_FORCE_FRAME_ID: return 1;
    case RAESS_PEDALS_FRAME_ID: return 2;
    case RAESS_CMD_ACK_FRAME_ID: return 3;
    case RAESS_IMU_ACCEL_FRAME_ID: return 4;
    case RAESS_IMU_GYRO_FRAME_ID: return 5;
    case RAESS_FW_STATUS_FRAME_ID: return 6;
    case RAESS_AUTH_STATUS_FRAME_ID: return 7;
    default: return -1;
    }
}

void link_init(link_t *l, uint8_t max_delta, const e2e_sm_cfg_t *sm_cfg, link_handler_t handler)
{
    memset(l, 0, sizeof(*l));
    slcan_reader_init(&l->slcan);
    for (unsigned i = 0; i < LINK_RX_COUNT; i++) {
        /* every message of the catalogue is 8 bytes long */
        e2e_checker_init(&l->rx[i].chk, rx_id(i), 8u, max_delta);
        e2e_sm_init(&l->rx[i].sm);
    }
    l->sm_cfg = *sm_cfg;
    l->handler = handler;
}

static void reject(link_t *l)
{
    l->rejected++; /* wraps mod 256 by design (FwStatus.RejectedFrames) */
}

e2e_status_t link_rx_frame(link_t *l, const hal_frame_t *f)
{
    const int idx = f->ext ? -1 : rx_index(f->id);
    if (idx < 0) {
        reject(l);
        return E2E_ERROR;
    }
    link_rx_t *rx = &l->rx[idx];
    const e2e_status_t st = e2e_check(&rx->chk, f->data, f->len);
    e2e_sm_feed(&rx->sm, &l->sm_cfg, st);
    if (st == E2E_ERROR) {
        l->e2e_error = 1;
        reject(l);
    } else if (st == E2E_OK && l->handler) {
        l->handler(f);
    }
    return st;
}

e2e_sm_state_t link_rx_state(const link_t *l, uint16_t id)
{
    const int idx = rx_index(id);
    return idx < 0 ? E2E_SM_NODATA : (e2e_sm_state_t)l->rx[idx].sm.state;
}

static void answer(const char *s)
{
    /* answers are best effort, like frames: python-can never waits for them */
    (void)hal_serial_write((const uint8_t *)s, (uint16_t)strlen(s));
}

void link_rx_bytes(link_t *l, const uint8_t *buf, uint16_t n)
{
    for (uint16_t i = 0; i < n; i++) {
        hal_frame_t f;
        switch (slcan_feed(&l->slcan, buf[i], &f)) {
        case SLCAN_FRAME:
            (void)link_rx_frame(l, &f);
            break;
        case SLCAN_ACK:
            answer("\r");
            break;
        case SLCAN_VERSION:
            answer(SLCAN_VERSION_LINE);
            break;
        case SLCAN_SERIAL:
            answer(SLCAN_SERIAL_LINE);
            break;
        case SLCAN_INVALID:
            reject(l);
            break;
        default:
            break;
        }
    }
}

void link_poll(link_t *l)
{
    uint8_t buf[64];
    uint16_t n;
    /* bounded: a flood of input cannot starve the tick */
    for (uint8_t round = 0; round < 8u && (n = hal_serial_read(buf, sizeof(buf))) > 0; round++) {
        link_rx_bytes(l, buf, n);
    }
    hal_frame_t f;
    for (uint8_t k = 0; k < 32u && hal_can_read(&f); k++) {
        (void)link_rx_frame(l, &f);
    }
}

uint8_t link_send(link_t *l, uint16_t id, uint8_t data[8])
{
    const int idx = tx_index(id);
    if (idx < 0) {
        return 0xFFu; /* not a message this node sends: never put an unprotected frame on the link */
    }
    const uint8_t counter = e2e_tx_protect(&l->tx[idx], data, 8u, id);
    hal_frame_t f;
    f.id = id;
    f.len = 8;
    f.ext = 0;
    memcpy(f.data, data, 8);
    char line[SLCAN_MAX_OUT];
    const size_t n = slcan_format(&f, line);
    const bool serial_ok = hal_serial_write((const uint8_t *)line, (uint16_t)n);
    const bool can_ok = hal_can_write(&f);
    if (!serial_ok && !can_ok && l->tx_dropped < 0xFFFFu) {
        l->tx_dropped++;
    }
    return counter;
}
