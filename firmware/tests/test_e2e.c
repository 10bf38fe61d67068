#include <string.h>

#include "e2e.h"
#include "test.h"

static void check_value(void)
{
    uint8_t d[8] = {0};
    e2e_protect(d, 8, 0x123, 0);
    CHECK(d[0] == 0xCC);
    memset(d, 0, sizeof(d));
    e2e_protect(d, 8, 0x123, 1);
    CHECK(d[0] == 0x91 && d[1] == 0x01);
}

static void single_bit_errors_detected(void)
{
    uint8_t d[8] = {0, 0x30, 1, 2, 3, 4, 5, 6};
    e2e_protect(d, 8, 0x40, 3);
    for (unsigned bit = 0; bit < 64; bit++) {
        uint8_t x[8];
        memcpy(x, d, 8);
        x[bit / 8] ^= (uint8_t)(1u << (bit % 8));
        e2e_checker_t c;
        e2e_checker_init(&c, 0x40, 8, 3);
        CHECK(e2e_check(&c, x, 8) == E2E_ERROR);
    }
    /* a frame of another ID (masquerade) fails too */
    e2e_checker_t c;
    e2e_checker_init(&c, 0x41, 8, 3);
    CHECK(e2e_check(&c, d, 8) == E2E_ERROR);
}

static void counter_15_and_length(void)
{
    uint8_t d[8] = {0};
    e2e_protect(d, 8, 0x20, 15);
    e2e_checker_t c;
    e2e_checker_init(&c, 0x20, 8, 3);
    CHECK(e2e_check(&c, d, 8) == E2E_ERROR);
    e2e_protect(d, 8, 0x20, 2);
    CHECK(e2e_check(&c, d, 7) == E2E_ERROR);
    CHECK(e2e_check(&c, d, 8) == E2E_OK);
}

static void tx_counter_wraps(void)
{
    e2e_tx_t tx = {0};
    uint8_t d[8] = {0};
    for (unsigned i = 0; i < 30; i++) {
        CHECK(e2e_tx_protect(&tx, d, 8, 0x100) == i % 15);
        CHECK((d[1] & 0x0F) == i % 15);
    }
}

static void sequence(void)
{
    e2e_checker_t c;
    e2e_checker_init(&c, 0x20, 8, 3);
    uint8_t d[8] = {0};
    static const struct {
        uint8_t counter;
        e2e_status_t expect;
    } steps[] = {{13, E2E_OK}, {14, E2E_OK}, {0, E2E_OK}, {0, E2E_REPEATED}, {3, E2E_OK},
                 {8, E2E_WRONGSEQUENCE}, {9, E2E_OK}};
    for (size_t i = 0; i < sizeof(steps) / sizeof(steps[0]); i++) {
        e2e_protect(d, 8, 0x20, steps[i].counter);
        CHECK(e2e_check(&c, d, 8) == steps[i].expect);
    }
}

static void state_machine(void)
{
    const e2e_sm_cfg_t cfg = {8, 2, 4, 1};
    e2e_sm_t sm;
    e2e_sm_init(&sm);
    CHECK(e2e_sm_feed(&sm, &cfg, E2E_ERROR) == E2E_SM_NODATA);
    CHECK(e2e_sm_feed(&sm, &cfg, E2E_OK) == E2E_SM_INIT);
    CHECK(e2e_sm_feed(&sm, &cfg, E2E_OK) == E2E_SM_VALID);
    CHECK(e2e_sm_feed(&sm, &cfg, E2E_ERROR) == E2E_SM_VALID);
    CHECK(e2e_sm_feed(&sm, &cfg, E2E_WRONGSEQUENCE) == E2E_SM_INVALID);
    /* window now OK OK E W: back to VALID only with min_ok_invalid OK and at most
     * max_error_valid errors left in the window, i.e. after 7 more OK */
    for (int i = 0; i < 6; i++) {
        CHECK(e2e_sm_feed(&sm, &cfg, E2E_OK) == E2E_SM_INVALID);
    }
    CHECK(e2e_sm_feed(&sm, &cfg, E2E_OK) == E2E_SM_VALID);
    CHECK(e2e_sm_feed(&sm, &cfg, E2E_REPEATED) == E2E_SM_VALID);
}

void suite_e2e(void)
{
    RUN(check_value);
    RUN(single_bit_errors_detected);
    RUN(counter_15_and_length);
    RUN(tx_counter_wraps);
    RUN(sequence);
    RUN(state_machine);
}
