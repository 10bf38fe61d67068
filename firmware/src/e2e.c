#include "e2e.h"

#include <string.h>

/* Nibble table driven: 16 bytes (a 256-byte table would cost the AVR an eighth of its RAM, as const
 * data is copied to RAM there), 2 lookups per byte instead of 8 bitwise rounds. CRC_NIBBLE[n] is the
 * CRC register after 4 rounds of polynomial 0x1D (MSB first) starting from n << 4. */
static const uint8_t CRC_NIBBLE[16] = {0x00, 0x1D, 0x3A, 0x27, 0x74, 0x69, 0x4E, 0x53,
                                       0xE8, 0xF5, 0xD2, 0xCF, 0x9C, 0x81, 0xA6, 0xBB};

static uint8_t crc8_byte(uint8_t crc, uint8_t b)
{
    crc ^= b;
    crc = (uint8_t)((uint8_t)(crc << 4) ^ CRC_NIBBLE[crc >> 4]);
    crc = (uint8_t)((uint8_t)(crc << 4) ^ CRC_NIBBLE[crc >> 4]);
    return crc;
}

uint8_t e2e_crc8(uint16_t data_id, const uint8_t *data, uint8_t len)
{
    uint8_t crc = 0x00;
    crc = crc8_byte(crc, (uint8_t)(data_id & 0xFFu));
    crc = crc8_byte(crc, (uint8_t)(data_id >> 8));
    for (uint8_t i = 1; i < len; i++) {
        crc = crc8_byte(crc, data[i]);
    }
    return crc;
}

void e2e_protect(uint8_t *data, uint8_t len, uint16_t data_id, uint8_t counter)
{
    data[1] = (uint8_t)((data[1] & 0xF0u) | (counter & 0x0Fu));
    data[0] = e2e_crc8(data_id, data, len);
}

uint8_t e2e_tx_protect(e2e_tx_t *tx, uint8_t *data, uint8_t len, uint16_t data_id)
{
    const uint8_t used = tx->counter;
    e2e_protect(data, len, data_id, used);
    tx->counter = (uint8_t)((used + 1u) % E2E_COUNTER_MODULUS);
    return used;
}

void e2e_checker_init(e2e_checker_t *c, uint16_t data_id, uint8_t length, uint8_t max_delta)
{
    memset(c, 0, sizeof(*c));
    c->data_id = data_id;
    c->length = length;
    c->max_delta = max_delta;
}

e2e_status_t e2e_check(e2e_checker_t *c, const uint8_t *data, uint8_t len)
{
    if (len != c->length || len < 2) {
        return E2E_ERROR;
    }
    const uint8_t counter = data[1] & 0x0Fu;
    if (counter >= E2E_COUNTER_MODULUS || data[0] != e2e_crc8(c->data_id, data, len)) {
        return E2E_ERROR;
    }
    if (!c->have_last) {
        c->have_last = 1;
        c->last_counter = counter;
        return E2E_OK;
    }
    const uint8_t delta =
        (uint8_t)((counter + E2E_COUNTER_MODULUS - c->last_counter) % E2E_COUNTER_MODULUS);
    if (delta == 0) {
        return E2E_REPEATED;
    }
    /* a wrong sequence also resynchronises, so one lost burst costs one frame, not all that follow */
    c->last_counter = counter;
    return delta <= c->max_delta ? E2E_OK : E2E_WRONGSEQUENCE;
}

void e2e_sm_init(e2e_sm_t *sm)
{
    memset(sm, 0, sizeof(*sm));
    sm->state = E2E_SM_NODATA;
}

e2e_sm_state_t e2e_sm_feed(e2e_sm_t *sm, const e2e_sm_cfg_t *cfg, e2e_status_t status)
{
    uint8_t size = cfg->window_size;
    if (size == 0) {
        size = 1;
    }
    if (size > E2E_WINDOW_MAX) {
        size = E2E_WINDOW_MAX;
    }
    if (sm->state == E2E_SM_NODATA && status == E2E_ERROR) {
        return E2E_SM_NODATA; /* garbage alone does not prove a sender exists */
    }
    const uint8_t sh = (uint8_t)(2u * sm->head);
    sm->hist = (sm->hist & ~((uint32_t)3u << sh)) | ((uint32_t)((uint8_t)status & 3u) << sh);
    sm->head = (uint8_t)((sm->head + 1u) % size);
    if (sm->count < size) {
        sm->count++;
    }
    uint8_t ok = 0;
    uint8_t err = 0;
    for (uint8_t i = 0; i < sm->count; i++) {
        /* ERROR and WRONGSEQUENCE are errors (lost frames on a safety link), REPEATED neither */
        const uint8_t h = (uint8_t)((sm->hist >> (2u * i)) & 3u);
        if (h == E2E_OK) {
            ok++;
        } else if (h == E2E_ERROR || h == E2E_WRONGSEQUENCE) {
            err++;
        }
    }
    switch (sm->state) {
    case E2E_SM_NODATA:
    case E2E_SM_INIT:
        if (err > cfg->max_error_valid) {
            sm->state = E2E_SM_INVALID;
        } else if (ok >= cfg->min_ok_init) {
            sm->state = E2E_SM_VALID;
        } else {
            sm->state = E2E_SM_INIT;
        }
        break;
    case E2E_SM_VALID:
        if (err > cfg->max_error_valid) {
            sm->state = E2E_SM_INVALID;
        }
        break;
    default:
        if (ok >= cfg->min_ok_invalid && err <= cfg->max_error_valid) {
            sm->state = E2E_SM_VALID;
        }
        break;
    }
    return (e2e_sm_state_t)sm->state;
}

const char *e2e_status_name(e2e_status_t s)
{
    switch (s) {
    case E2E_OK:
        return "OK";
    case E2E_REPEATED:
        return "REPEATED";
    case E2E_WRONGSEQUENCE:
        return "WRONGSEQUENCE";
    default:
        return "ERROR";
    }
}
