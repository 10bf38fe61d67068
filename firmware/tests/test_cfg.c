#include <string.h>

#include "cfg.h"
#include "raess_config.h"
#include "test.h"

static void defaults_from_header(void)
{
    cfg_t c;
    cfg_init(&c);
    CHECK(cfg_defaults_valid());
    CHECK(cfg_get(&c, RAESS_CFG_PEDAL_DEBOUNCE_MS_ID) == RAESS_CFG_PEDAL_DEBOUNCE_MS);
    CHECK(cfg_get(&c, RAESS_CFG_HOST_TIMEOUT_MS_ID) == RAESS_CFG_HOST_TIMEOUT_MS);
    CHECK(cfg_get(&c, RAESS_CFG_FORCE_EPS_HIGH_ID) == RAESS_CFG_FORCE_EPS_HIGH);
    CHECK(cfg_get(&c, 0) == 0);
}

static void range_edges(void)
{
    cfg_t c;
    cfg_init(&c);
    const uint8_t id = RAESS_CFG_PEDAL_DEBOUNCE_MS_ID;
    CHECK(cfg_set(&c, id, RAESS_CFG_PEDAL_DEBOUNCE_MS_MIN) == CFG_OK);
    CHECK(cfg_set(&c, id, RAESS_CFG_PEDAL_DEBOUNCE_MS_MAX) == CFG_OK);
    CHECK(cfg_get(&c, id) == RAESS_CFG_PEDAL_DEBOUNCE_MS_MAX);
    CHECK(cfg_set(&c, id, RAESS_CFG_PEDAL_DEBOUNCE_MS_MAX + 1) == CFG_OUT_OF_RANGE);
    CHECK(cfg_set(&c, id, RAESS_CFG_PEDAL_DEBOUNCE_MS_MIN - 1) == CFG_OUT_OF_RANGE);
    CHECK(cfg_get(&c, id) == RAESS_CFG_PEDAL_DEBOUNCE_MS_MAX); /* a rejected value is not applied */
    CHECK(cfg_set(&c, 0, 1) == CFG_UNKNOWN_PARAM);
    CHECK(cfg_set(&c, RAESS_CFG_PARAM_COUNT + 1, 1) == CFG_UNKNOWN_PARAM);
    CHECK(cfg_check(RAESS_CFG_IMU_FORGETTING_ID, RAESS_CFG_IMU_FORGETTING_MAX + 1) == CFG_OUT_OF_RANGE);
}

static void every_param_checked(void)
{
    cfg_t c;
    cfg_init(&c);
#define X(id, NAME, sig, d, lo, hi)                                                            \
    CHECK(cfg_check(id, (int32_t)(lo)) == CFG_OK);                                             \
    CHECK(cfg_check(id, (int32_t)(hi)) == CFG_OK);                                             \
    CHECK(cfg_check(id, (int32_t)(hi) + 1) == CFG_OUT_OF_RANGE);                               \
    CHECK(cfg_check(id, (int32_t)(lo) - 1) == CFG_OUT_OF_RANGE);                               \
    CHECK(cfg_get(&c, id) == (int32_t)(d));
    RAESS_CFG_PARAMS(X)
#undef X
}

static uint8_t apply(cfg_t *c, const struct raess_config_cmd_t *cmd, uint8_t *id)
{
    uint8_t d[8];
    (void)raess_config_cmd_pack(d, cmd, 8);
    return (uint8_t)cfg_apply_payload(c, d, id);
}

static void apply_payload_reads_the_muxed_value(void)
{
    cfg_t c;
    cfg_init(&c);
    uint8_t id = 0;
    struct raess_config_cmd_t cmd;
    memset(&cmd, 0, sizeof(cmd));
    cmd.param_id = RAESS_CONFIG_CMD_PARAM_ID_PEDAL_DEBOUNCE_MS_CHOICE;
    cmd.pedal_debounce_ms = 25;
    CHECK(apply(&c, &cmd, &id) == CFG_OK && id == cmd.param_id);
    CHECK(cfg_get(&c, cmd.param_id) == 25);
    cmd.pedal_debounce_ms = -1; /* outside the DBC signal range */
    CHECK(apply(&c, &cmd, &id) == CFG_OUT_OF_RANGE);
    cmd.pedal_debounce_ms = 500; /* in the DBC range, outside the configuration's */
    CHECK(apply(&c, &cmd, &id) == CFG_OUT_OF_RANGE);
    CHECK(cfg_get(&c, cmd.param_id) == 25);
    cmd.param_id = RAESS_CONFIG_CMD_PARAM_ID_FORCE_EPS_HIGH_CHOICE;
    cmd.force_eps_high = 300000; /* a large value: all four bytes matter */
    CHECK(apply(&c, &cmd, &id) == CFG_OK && cfg_get(&c, cmd.param_id) == 300000);
    cmd.param_id = 99;
    CHECK(apply(&c, &cmd, &id) == CFG_UNKNOWN_PARAM && id == 99);
}

void suite_cfg(void)
{
    RUN(defaults_from_header);
    RUN(range_edges);
    RUN(every_param_checked);
    RUN(apply_payload_reads_the_muxed_value);
}
