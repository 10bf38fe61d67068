/* The application over the fake HAL: what the host sees on the serial link. */
#include <string.h>

#include "app.h"
#include "e2e.h"
#include "hal_fake.h"
#include "raess.h"
#include "slcan.h"
#include "test.h"

static uint8_t g_counter[0x800];

static void start(void)
{
    fake_reset();
    memset(g_counter, 0, sizeof(g_counter));
    setup();
    loop();
}

/* Stamp and send one frame as the host would; returns the counter used. */
static uint8_t host_send(uint16_t id, uint8_t data[8], int corrupt)
{
    const uint8_t c = g_counter[id];
    g_counter[id] = (uint8_t)((c + 1u) % 15u);
    e2e_protect(data, 8, id, c);
    if (corrupt) {
        data[0] ^= 0x5A;
    }
    hal_frame_t f = {id, 8, 0, {0}};
    memcpy(f.data, data, 8);
    char line[SLCAN_MAX_OUT];
    fake_rx(line, slcan_format(&f, line));
    return c;
}

/* Last frame with this id in the captured output. */
static int last_sent(uint16_t id, hal_frame_t *out)
{
    const char *p = fake_tx();
    int found = 0;
    while (*p) {
        const char *end = strchr(p, '\r');
        if (!end) {
            break;
        }
        hal_frame_t f;
        if (slcan_parse_line(p, (size_t)(end - p), &f) == SLCAN_FRAME && f.id == id) {
            *out = f;
            found = 1;
        }
        p = end + 1;
    }
    return found;
}

static uint8_t send_config(uint8_t param_id, int32_t value, int with_auth)
{
    struct raess_config_cmd_t cmd;
    uint8_t d[8];
    memset(&cmd, 0, sizeof(cmd));
    cmd.param_id = param_id;
    cmd.pedal_debounce_ms = value; /* mux signals share the bits: any field of the slot does */
    cmd.force_eps_low = value;
    cmd.host_timeout_ms = value;
    (void)raess_config_cmd_pack(d, &cmd, 8);
    const uint8_t c = host_send(RAESS_CONFIG_CMD_FRAME_ID, d, 0);
    if (with_auth) {
        struct raess_config_auth_t a;
        memset(&a, 0, sizeof(a));
        a.data_counter = c;
        a.mac = 0xDEADBEEFu;
        (void)raess_config_auth_pack(d, &a, 8);
        (void)host_send(RAESS_CONFIG_AUTH_FRAME_ID, d, 0);
    }
    return c;
}

static int get_ack(struct raess_cmd_ack_t *ack)
{
    hal_frame_t f;
    if (!last_sent(RAESS_CMD_ACK_FRAME_ID, &f)) {
        return 0;
    }
    e2e_checker_t chk;
    e2e_checker_init(&chk, RAESS_CMD_ACK_FRAME_ID, 8, 3);
    if (e2e_check(&chk, f.data, f.len) != E2E_OK) {
        return 0;
    }
    return raess_cmd_ack_unpack(ack, f.data, f.len) == 0;
}

static void boots_into_latched_stop(void)
{
    start();
    hal_frame_t f;
    CHECK(last_sent(RAESS_SAFETY_STATE_FRAME_ID, &f));
    struct raess_safety_state_t s;
    CHECK(raess_safety_state_unpack(&s, f.data, 8) == 0);
    CHECK(s.state == RAESS_SAFETY_STATE_STATE_STOP_CHOICE && s.latched == 1 && s.run_permit == 0);
    CHECK(s.reason == RAESS_SAFETY_STATE_REASON_POWER_ON_CHOICE);
    CHECK(s.active_profile == RAESS_CFG_DEFAULT_PROFILE);
    CHECK(fake_pin(HAL_PIN_RUN_PERMIT) == 0);
    CHECK(last_sent(RAESS_FW_STATUS_FRAME_ID, &f));
}

static void periods(void)
{
    start();
    fake_tx_clear();
    int safety = 0;
    int status = 0;
    for (uint32_t t = 1; t <= 1000; t++) {
        fake_set_millis(t);
        loop();
        hal_frame_t f;
        if (last_sent(RAESS_SAFETY_STATE_FRAME_ID, &f)) {
            safety++;
        }
        if (last_sent(RAESS_FW_STATUS_FRAME_ID, &f)) {
            status++;
        }
        fake_tx_clear();
    }
    CHECK(safety == 100 && status == 10);
}

static void config_ok_applies(void)
{
    start();
    const uint8_t c = send_config(RAESS_CFG_PEDAL_DEBOUNCE_MS_ID, 25, 1);
    loop();
    struct raess_cmd_ack_t ack;
    CHECK(get_ack(&ack));
    CHECK(ack.result == RAESS_CMD_ACK_RESULT_OK_CHOICE && ack.acked_counter == c);
    CHECK(ack.acked_id == RAESS_CONFIG_CMD_FRAME_ID && ack.param_id == RAESS_CFG_PEDAL_DEBOUNCE_MS_ID);
    CHECK(ack.detail == 0);
    CHECK(cfg_get(app_cfg(), RAESS_CFG_PEDAL_DEBOUNCE_MS_ID) == 25);
}

static void config_out_of_range_not_applied(void)
{
    start();
    send_config(RAESS_CFG_PEDAL_DEBOUNCE_MS_ID, RAESS_CFG_PEDAL_DEBOUNCE_MS_MAX + 1, 1);
    loop();
    struct raess_cmd_ack_t ack;
    CHECK(get_ack(&ack) && ack.result == RAESS_CMD_ACK_RESULT_OUT_OF_RANGE_CHOICE);
    CHECK(cfg_get(app_cfg(), RAESS_CFG_PEDAL_DEBOUNCE_MS_ID) == RAESS_CFG_PEDAL_DEBOUNCE_MS);
}

static void config_unknown_param(void)
{
    start();
    send_config(42, 1, 1);
    loop();
    struct raess_cmd_ack_t ack;
    CHECK(get_ack(&ack) && ack.result == RAESS_CMD_ACK_RESULT_UNKNOWN_PARAM_CHOICE);
    CHECK(ack.param_id == 0 && ack.detail == 42);
}

static void config_auth_timeout(void)
{
    start();
    fake_set_millis(10);
    const uint8_t c = send_config(RAESS_CFG_HOST_TIMEOUT_MS_ID, 200, 0);
    loop();
    struct raess_cmd_ack_t ack;
    fake_tx_clear();
    fake_set_millis(10 + APP_AUTH_TIMEOUT_MS);
    loop();
    CHECK(!get_ack(&ack)); /* still within the window */
    fake_set_millis(11 + APP_AUTH_TIMEOUT_MS);
    loop();
    CHECK(get_ack(&ack) && ack.result == RAESS_CMD_ACK_RESULT_AUTH_TIMEOUT_CHOICE);
    CHECK(ack.acked_counter == c);
    CHECK(cfg_get(app_cfg(), RAESS_CFG_HOST_TIMEOUT_MS_ID) == RAESS_CFG_HOST_TIMEOUT_MS);
    CHECK(app_fault_flags() & APP_FAULT_AUTH);
}

static void config_wrong_data_counter(void)
{
    start();
    struct raess_config_cmd_t cmd;
    uint8_t d[8];
    memset(&cmd, 0, sizeof(cmd));
    cmd.param_id = RAESS_CFG_HOST_TIMEOUT_MS_ID;
    cmd.host_timeout_ms = 200;
    (void)raess_config_cmd_pack(d, &cmd, 8);
    const uint8_t c = host_send(RAESS_CONFIG_CMD_FRAME_ID, d, 0);
    struct raess_config_auth_t a;
    memset(&a, 0, sizeof(a));
    a.data_counter = (uint8_t)((c + 1u) % 15u);
    (void)raess_config_auth_pack(d, &a, 8);
    (void)host_send(RAESS_CONFIG_AUTH_FRAME_ID, d, 0);
    loop();
    struct raess_cmd_ack_t ack;
    CHECK(get_ack(&ack) && ack.result == RAESS_CMD_ACK_RESULT_AUTH_FAILED_CHOICE);
    CHECK(cfg_get(app_cfg(), RAESS_CFG_HOST_TIMEOUT_MS_ID) == RAESS_CFG_HOST_TIMEOUT_MS);
}

static void rejects_are_counted(void)
{
    start();
    const uint8_t before = app_link()->rejected;
    uint8_t d[8] = {0};
    host_send(RAESS_HOST_HEARTBEAT_FRAME_ID, d, 1); /* bad CRC */
    fake_rx("t12\r", 4);                            /* syntax */
    fake_rx("t7FF0\r", 6);                          /* unknown id */
    fake_rx("t0201FF\r", 8);                        /* bad length */
    fake_rx("T0000002080000000000000000\r", 27);    /* extended id */
    memset(d, 0, sizeof(d));
    host_send(RAESS_HOST_HEARTBEAT_FRAME_ID, d, 0); /* good */
    loop();
    CHECK((uint8_t)(app_link()->rejected - before) == 5);
    CHECK(app_fault_flags() & APP_FAULT_E2E);
}

static void slcan_answers(void)
{
    start();
    fake_tx_clear();
    fake_rx("V\rN\rO\r", 6);
    loop();
    CHECK(strstr(fake_tx(), SLCAN_VERSION_LINE) != NULL);
    CHECK(strstr(fake_tx(), SLCAN_SERIAL_LINE) != NULL);
}

static void congested_link_drops_not_blocks(void)
{
    start();
    fake_tx_block(1);
    for (uint32_t t = 1; t <= 200; t++) {
        fake_set_millis(t);
        loop();
    }
    CHECK(app_link()->tx_dropped >= 20);
    fake_tx_block(0);
}

void suite_app(void)
{
    RUN(boots_into_latched_stop);
    RUN(periods);
    RUN(config_ok_applies);
    RUN(config_out_of_range_not_applied);
    RUN(config_unknown_param);
    RUN(config_auth_timeout);
    RUN(config_wrong_data_counter);
    RUN(rejects_are_counted);
    RUN(slcan_answers);
    RUN(congested_link_drops_not_blocks);
}
