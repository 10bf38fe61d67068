/* The application over the fake HAL: what the host sees on the serial link. */
#include <string.h>

#include "app.h"
#include "e2e.h"
#include "hal_fake.h"
#include "raess.h"
#include "raess_key.h"
#include "secoc.h"
#include "slcan.h"
#include "test.h"

static uint8_t g_counter[0x800];
static const uint8_t KEY[SECOC_KEY_LEN] = RAESS_KEY_BYTES;
static uint32_t g_fresh; /* the host's freshness counter */

static void start(void)
{
    fake_reset();
    memset(g_counter, 0, sizeof(g_counter));
    setup();
    g_fresh = app_secoc()->floor;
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

/* The auth frame (ID + 1) for a data frame already sent with counter, freshness and key. */
static void send_auth_frame(uint16_t id, const uint8_t payload[8], uint8_t counter, uint32_t fresh,
                            const uint8_t *key)
{
    struct raess_config_auth_t a;
    uint8_t d[8];
    memset(&a, 0, sizeof(a));
    a.data_counter = counter;
    a.freshness_low = (uint16_t)fresh;
    a.mac = secoc_mac(key, id, payload, fresh);
    (void)raess_config_auth_pack(d, &a, 8);
    (void)host_send((uint16_t)(id + 1u), d, 0);
}

/* A command as the host sends it: the data frame, then its authentic auth frame. */
static uint8_t send_authed(uint16_t id, uint8_t d[8])
{
    const uint8_t c = host_send(id, d, 0);
    send_auth_frame(id, d, c, ++g_fresh, KEY);
    return c;
}

/* Enough ticks for a command's MAC (half a SipRound in 3 ticks of 5) and its verdict, which is due
 * APP_MAC_VERDICT_MS after the auth frame: the clock advances 1 ms a tick. */
static void settle(void)
{
    for (unsigned k = 0; k <= APP_MAC_VERDICT_MS + 5u; k++) {
        loop();
        fake_set_millis(hal_millis() + 1u);
    }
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
    cmd.force_eps_high = value;
    cmd.force_hysteresis = value;
    cmd.imu_process_noise = value;
    cmd.imu_meas_noise_init = value;
    cmd.imu_meas_noise_min = value;
    cmd.imu_forgetting = value;
    cmd.imu_gate_sigma = value;
    cmd.imu_gate_release = value;
    (void)raess_config_cmd_pack(d, &cmd, 8);
    return with_auth ? send_authed(RAESS_CONFIG_CMD_FRAME_ID, d) : host_send(RAESS_CONFIG_CMD_FRAME_ID, d, 0);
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
    for (uint32_t t = 1; t < 10; t++) {
        fake_set_millis(t);
        loop();
    }
    CHECK(last_sent(RAESS_FW_STATUS_FRAME_ID, &f)); /* phase 9 ms of its period */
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
    settle();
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
    settle();
    struct raess_cmd_ack_t ack;
    CHECK(get_ack(&ack) && ack.result == RAESS_CMD_ACK_RESULT_OUT_OF_RANGE_CHOICE);
    CHECK(cfg_get(app_cfg(), RAESS_CFG_PEDAL_DEBOUNCE_MS_ID) == RAESS_CFG_PEDAL_DEBOUNCE_MS);
}

static void config_unknown_param(void)
{
    start();
    send_config(42, 1, 1);
    settle();
    struct raess_cmd_ack_t ack;
    CHECK(get_ack(&ack) && ack.result == RAESS_CMD_ACK_RESULT_UNKNOWN_PARAM_CHOICE);
    CHECK(ack.param_id == 0 && ack.detail == 42);
}

static void config_auth_timeout(void)
{
    start();
    fake_set_millis(10);
    const uint8_t c = send_config(RAESS_CFG_HOST_TIMEOUT_MS_ID, 200, 0);
    settle();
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

/* A ConfigCmd data frame HOST_TIMEOUT_MS = ms, sent without its auth frame; d keeps the payload. */
static uint8_t send_host_timeout_data(uint8_t d[8], uint32_t ms)
{
    struct raess_config_cmd_t cmd;
    memset(&cmd, 0, sizeof(cmd));
    cmd.param_id = RAESS_CFG_HOST_TIMEOUT_MS_ID;
    cmd.host_timeout_ms = ms;
    (void)raess_config_cmd_pack(d, &cmd, 8);
    return host_send(RAESS_CONFIG_CMD_FRAME_ID, d, 0);
}

/* The clock moves on while a tick reads the link (a slow read, an interrupt, a loaded host): a data frame
 * stamped later than the tick's start must not look 4 billion ms old (seen as AUTH_TIMEOUT in the vcan VM). */
static void config_auth_in_a_later_tick_while_the_clock_runs_on(void)
{
    start();
    fake_set_millis(10);
    fake_millis_per_read(1);
    uint8_t d[8];
    const uint8_t c = send_host_timeout_data(d, 200);
    fake_tx_clear();
    loop(); /* the data frame alone, read 1 ms into the tick */
    struct raess_cmd_ack_t ack;
    CHECK(!get_ack(&ack));
    send_auth_frame(RAESS_CONFIG_CMD_FRAME_ID, d, c, ++g_fresh, KEY);
    settle();
    fake_millis_per_read(0);
    CHECK(get_ack(&ack) && ack.result == RAESS_CMD_ACK_RESULT_OK_CHOICE && ack.acked_counter == c);
    CHECK(cfg_get(app_cfg(), RAESS_CFG_HOST_TIMEOUT_MS_ID) == 200);
}

static void config_wrong_data_counter(void)
{
    start();
    uint8_t d[8];
    const uint8_t c = send_host_timeout_data(d, 200);
    struct raess_config_auth_t a;
    memset(&a, 0, sizeof(a));
    a.data_counter = (uint8_t)((c + 1u) % 15u);
    (void)raess_config_auth_pack(d, &a, 8);
    (void)host_send(RAESS_CONFIG_AUTH_FRAME_ID, d, 0);
    settle();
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

static int get_safety(struct raess_safety_state_t *s)
{
    hal_frame_t f;
    return last_sent(RAESS_SAFETY_STATE_FRAME_ID, &f) && raess_safety_state_unpack(s, f.data, 8) == 0;
}

static uint32_t g_t;

static void tick(void)
{
    g_t++;
    fake_set_millis(g_t);
    if (g_t % 20u == 0) {
        struct raess_host_heartbeat_t hb;
        uint8_t d[8];
        memset(&hb, 0, sizeof(hb));
        hb.host_uptime_ms = g_t + 777u;
        (void)raess_host_heartbeat_pack(d, &hb, 8);
        (void)host_send(RAESS_HOST_HEARTBEAT_FRAME_ID, d, 0);
    }
    loop();
}

static uint8_t send_clear(uint8_t reason)
{
    struct raess_stop_clear_req_t c;
    uint8_t d[8];
    memset(&c, 0, sizeof(c));
    c.clear_reason = reason;
    (void)raess_stop_clear_req_pack(d, &c, 8);
    (void)send_authed(RAESS_STOP_CLEAR_REQ_FRAME_ID, d);
    fake_tx_clear();
    for (unsigned k = 0; k <= APP_MAC_VERDICT_MS + 5u; k++) { /* the verdict is due 40 ms after the auth */
        tick();
    }
    struct raess_cmd_ack_t ack;
    return get_ack(&ack) && ack.acked_id == RAESS_STOP_CLEAR_REQ_FRAME_ID ? ack.result : 0xFF;
}

static void start_running(void)
{
    start();
    g_t = 0;
    for (int i = 0; i < 60; i++) {
        tick();
    }
}

static void clear_then_force_stop_in_the_same_tick(void)
{
    start_running();
    CHECK(send_clear(RAESS_SAFETY_STATE_REASON_POWER_ON_CHOICE) == RAESS_CMD_ACK_RESULT_OK_CHOICE);
    CHECK(fake_pin(HAL_PIN_RUN_PERMIT) == 1);
    tick();
    fake_tx_clear();
    fake_set_adc(1, 512 + 60); /* 4.7 N > eps_H of the default profile (mucosa, 3.56 N) */
    tick();
    CHECK(fake_pin(HAL_PIN_RUN_PERMIT) == 0);
    struct raess_safety_state_t st;
    CHECK(get_safety(&st));
    CHECK(st.state == RAESS_SAFETY_STATE_STATE_STOP_CHOICE && st.reason == RAESS_SAFETY_STATE_REASON_FORCE_HIGH_CHOICE);
    CHECK(st.uptime_ms == g_t && st.run_permit == 0);
    CHECK(send_clear(RAESS_SAFETY_STATE_REASON_FORCE_HIGH_CHOICE) == RAESS_CMD_ACK_RESULT_REFUSED_UNSAFE_CHOICE);
    fake_set_adc(1, 512);
    tick();
    CHECK(send_clear(RAESS_SAFETY_STATE_REASON_HOST_LOST_CHOICE) == RAESS_CMD_ACK_RESULT_WRONG_REASON_CHOICE);
    CHECK(send_clear(RAESS_SAFETY_STATE_REASON_FORCE_HIGH_CHOICE) == RAESS_CMD_ACK_RESULT_OK_CHOICE);
    CHECK(send_clear(RAESS_SAFETY_STATE_REASON_FORCE_HIGH_CHOICE) == RAESS_CMD_ACK_RESULT_NOT_LATCHED_CHOICE);
    CHECK(fake_pin(HAL_PIN_RUN_PERMIT) == 1);
}

static void host_lost_stops(void)
{
    start_running();
    CHECK(send_clear(RAESS_SAFETY_STATE_REASON_POWER_ON_CHOICE) == RAESS_CMD_ACK_RESULT_OK_CHOICE);
    uint32_t t = 0;
    for (; t < 150 && fake_pin(HAL_PIN_RUN_PERMIT); t++) {
        g_t++;
        fake_set_millis(g_t);
        loop(); /* no heartbeats */
    }
    CHECK(t >= 80 && t <= 101);
    CHECK(app_safety()->reason == RAESS_SAFETY_STATE_REASON_HOST_LOST_CHOICE);
}

static void operator_stop_request(void)
{
    start_running();
    CHECK(send_clear(RAESS_SAFETY_STATE_REASON_POWER_ON_CHOICE) == RAESS_CMD_ACK_RESULT_OK_CHOICE);
    uint8_t d[8] = {0};
    (void)host_send(RAESS_STOP_REQUEST_FRAME_ID, d, 0);
    tick();
    CHECK(fake_pin(HAL_PIN_RUN_PERMIT) == 0);
    CHECK(app_safety()->reason == RAESS_SAFETY_STATE_REASON_OPERATOR_STOP_CHOICE);
}

static void config_takes_effect_on_the_cores(void)
{
    start();
    send_config(RAESS_CFG_IMU_GATE_SIGMA_ID, 250, 1);
    settle();
    CHECK(app_kalman_params()->gate2 == 250u * 250u);
    send_config(RAESS_CFG_FORCE_EPS_HIGH_ID, 100000, 1); /* 10 N */
    settle();
    CHECK(app_force()->enter_stop == force_threshold_counts2(100000, RAESS_CFG_FORCE_ADC_FULL_SCALE_RAW));
    send_config(RAESS_CFG_FORCE_EPS_LOW_ID, 200000, 1); /* above eps_H: refused */
    settle();
    struct raess_cmd_ack_t ack;
    CHECK(get_ack(&ack) && ack.result == RAESS_CMD_ACK_RESULT_OUT_OF_RANGE_CHOICE);
    send_config(RAESS_CFG_HOST_TIMEOUT_MS_ID, 300, 1);
    settle();
    CHECK(app_safety()->host.timeout_ms == 300);
}

static void profile_and_mode_commands(void)
{
    start();
    struct raess_profile_cmd_t p;
    uint8_t d[8];
    memset(&p, 0, sizeof(p));
    p.profile_id = 1; /* ethmoidal sinus */
    (void)raess_profile_cmd_pack(d, &p, 8);
    (void)send_authed(RAESS_PROFILE_CMD_FRAME_ID, d);
    settle();
    struct raess_cmd_ack_t ack;
    CHECK(get_ack(&ack) && ack.result == RAESS_CMD_ACK_RESULT_OK_CHOICE && app_profile() == 1);
    CHECK(cfg_get(app_cfg(), RAESS_CFG_FORCE_EPS_HIGH_ID) == 260000);
    p.profile_id = RAESS_CFG_TISSUE_COUNT;
    (void)raess_profile_cmd_pack(d, &p, 8);
    (void)send_authed(RAESS_PROFILE_CMD_FRAME_ID, d);
    settle();
    CHECK(get_ack(&ack) && ack.result == RAESS_CMD_ACK_RESULT_UNKNOWN_PROFILE_CHOICE && app_profile() == 1);
    struct raess_mode_cmd_t m;
    memset(&m, 0, sizeof(m));
    m.mode = 2;
    (void)raess_mode_cmd_pack(d, &m, 8);
    (void)send_authed(RAESS_MODE_CMD_FRAME_ID, d);
    settle();
    CHECK(get_ack(&ack) && ack.result == RAESS_CMD_ACK_RESULT_OK_CHOICE && app_mode() == 2);
    memset(d, 0, sizeof(d));
    d[2] = 9; /* Mode 9: outside 0..3 */
    (void)send_authed(RAESS_MODE_CMD_FRAME_ID, d);
    settle();
    CHECK(get_ack(&ack) && ack.result == RAESS_CMD_ACK_RESULT_BAD_MODE_CHOICE && app_mode() == 2);
}

static void imu_is_configured_and_filtered(void)
{
    fake_reset();
    uint8_t regs[14] = {0};
    regs[4] = 0x20; /* accel z = 0x2000 = 8192 counts = 1 g */
    fake_set_imu(regs);
    setup();
    CHECK(fake_imu_reg(APP_IMU_REG_ACCEL_CONFIG) == APP_IMU_ACCEL_FS);
    CHECK(fake_imu_reg(APP_IMU_REG_GYRO_CONFIG) == APP_IMU_GYRO_FS);
    CHECK((app_fault_flags() & APP_FAULT_IMU) == 0);
    for (uint32_t t = 0; t < 200; t++) {
        fake_set_millis(t);
        loop();
    }
    CHECK(kalman_milli(app_kalman(2)) >= 9800 && kalman_milli(app_kalman(2)) <= 9813);
    CHECK(fake_marks(HAL_MARK_FILTER) == 6u * 40u); /* one marker per axis step */
    fake_reset();
    fake_imu_absent(1);
    setup();
    CHECK(app_fault_flags() & APP_FAULT_IMU);
}

static void pedal_press_is_reported(void)
{
    start();
    fake_tx_clear();
    fake_set_input(HAL_PIN_PEDAL_LEFT, 0); /* pressed: pulled low */
    for (uint32_t t = 1; t <= 25; t++) {
        fake_set_millis(t);
        loop();
    }
    CHECK(app_pedal(0)->level == 1 && app_pedal(0)->presses == 1);
    hal_frame_t f;
    struct raess_pedals_t pd;
    CHECK(last_sent(RAESS_PEDALS_FRAME_ID, &f) && raess_pedals_unpack(&pd, f.data, 8) == 0);
    CHECK(pd.left_pressed == 1 && pd.left_press_count == 1);
}

/* ---- authenticated commands (secoc.h) ------------------------------------------------------ */

static struct raess_cmd_ack_t config_ack(void)
{
    struct raess_cmd_ack_t ack;
    memset(&ack, 0xFF, sizeof(ack));
    (void)get_ack(&ack);
    return ack;
}

static void pack_timeout(uint8_t d[8], int32_t ms)
{
    struct raess_config_cmd_t cmd;
    memset(&cmd, 0, sizeof(cmd));
    cmd.param_id = RAESS_CFG_HOST_TIMEOUT_MS_ID;
    cmd.host_timeout_ms = ms;
    (void)raess_config_cmd_pack(d, &cmd, 8);
}

/* Frames exactly as given (no new E2E stamp): what a recorder would replay. */
static void send_raw(uint16_t id, const uint8_t d[8])
{
    hal_frame_t f = {id, 8, 0, {0}};
    memcpy(f.data, d, 8);
    char line[SLCAN_MAX_OUT];
    fake_rx(line, slcan_format(&f, line));
}

/* A genuine HOST_TIMEOUT_MS = 300 command whose data and auth frames are kept, byte for byte, in d and
 * auth (what a recorder on the bus would have); returns the data frame's counter. */
static uint8_t send_recorded(uint8_t d[8], uint8_t auth[8])
{
    pack_timeout(d, 300);
    const uint8_t c = host_send(RAESS_CONFIG_CMD_FRAME_ID, d, 0);
    struct raess_config_auth_t a;
    memset(&a, 0, sizeof(a));
    a.data_counter = c;
    a.freshness_low = (uint16_t)++g_fresh;
    a.mac = secoc_mac(KEY, RAESS_CONFIG_CMD_FRAME_ID, d, g_fresh);
    (void)raess_config_auth_pack(auth, &a, 8);
    (void)host_send(RAESS_CONFIG_AUTH_FRAME_ID, auth, 0);
    return c;
}

static void auth_status(struct raess_auth_status_t *st)
{
    hal_frame_t f;
    memset(st, 0, sizeof(*st));
    CHECK(last_sent(RAESS_AUTH_STATUS_FRAME_ID, &f) && raess_auth_status_unpack(st, f.data, 8) == 0);
}

static void wrong_key_and_missing_mac_are_refused_and_counted(void)
{
    start();
    uint8_t d[8];
    uint8_t bad_key[SECOC_KEY_LEN];
    memcpy(bad_key, KEY, sizeof(bad_key));
    bad_key[5] ^= 0x01u; /* one bit off */
    pack_timeout(d, 300);
    uint8_t c = host_send(RAESS_CONFIG_CMD_FRAME_ID, d, 0);
    send_auth_frame(RAESS_CONFIG_CMD_FRAME_ID, d, c, ++g_fresh, bad_key);
    fake_tx_clear();
    settle();
    struct raess_cmd_ack_t ack = config_ack();
    CHECK(ack.result == RAESS_CMD_ACK_RESULT_AUTH_FAILED_CHOICE && ack.detail == 1);
    CHECK(app_safety()->host.timeout_ms == RAESS_CFG_HOST_TIMEOUT_MS);
    /* the layout's placeholder (MAC 0) is no longer enough */
    pack_timeout(d, 300);
    c = host_send(RAESS_CONFIG_CMD_FRAME_ID, d, 0);
    struct raess_config_auth_t a;
    memset(&a, 0, sizeof(a));
    a.data_counter = c;
    a.freshness_low = (uint16_t)++g_fresh;
    uint8_t ad[8];
    (void)raess_config_auth_pack(ad, &a, 8);
    (void)host_send(RAESS_CONFIG_AUTH_FRAME_ID, ad, 0);
    fake_tx_clear();
    settle();
    ack = config_ack();
    CHECK(ack.result == RAESS_CMD_ACK_RESULT_AUTH_FAILED_CHOICE && ack.detail == 2);
    CHECK(app_auth_rejects() == 2 && (app_fault_flags() & APP_FAULT_AUTH));
    struct raess_auth_status_t st;
    auth_status(&st); /* published at once, in the same tick */
    CHECK(st.auth_rejects == 2 && st.key_kind == RAESS_KEY_KIND);
    /* the right key still works: the floor did not move on a failure */
    pack_timeout(d, 300);
    (void)send_authed(RAESS_CONFIG_CMD_FRAME_ID, d);
    fake_tx_clear();
    settle();
    CHECK(config_ack().result == RAESS_CMD_ACK_RESULT_OK_CHOICE);
    CHECK(app_safety()->host.timeout_ms == 300);
}

static void a_replayed_command_is_refused(void)
{
    start();
    uint8_t d[8];
    uint8_t auth[8];
    const uint8_t c = send_recorded(d, auth);
    settle();
    CHECK(config_ack().result == RAESS_CMD_ACK_RESULT_OK_CHOICE);
    /* 14 more genuine commands bring both E2E counters round to the recorded frames' */
    for (int i = 0; i < 14; i++) {
        pack_timeout(d, 250);
        (void)send_authed(RAESS_CONFIG_CMD_FRAME_ID, d);
        settle();
    }
    CHECK(app_safety()->host.timeout_ms == 250);
    pack_timeout(d, 300);
    e2e_protect(d, 8, RAESS_CONFIG_CMD_FRAME_ID, c); /* the recorded data frame, byte for byte */
    send_raw(RAESS_CONFIG_CMD_FRAME_ID, d);
    send_raw(RAESS_CONFIG_AUTH_FRAME_ID, auth);
    fake_tx_clear();
    settle();
    struct raess_cmd_ack_t ack = config_ack();
    CHECK(ack.result == RAESS_CMD_ACK_RESULT_REPLAYED_CHOICE && ack.acked_counter == c);
    CHECK(app_safety()->host.timeout_ms == 250 && app_auth_rejects() == 1);
}

static void freshness_survives_a_reset(void)
{
    fake_nv_erase();
    start();
    CHECK(app_secoc()->floor == 0 && app_secoc()->reserved == SECOC_WINDOW); /* blank device */
    uint8_t d[8];
    uint8_t auth[8];
    (void)send_recorded(d, auth);
    settle();
    CHECK(config_ack().result == RAESS_CMD_ACK_RESULT_OK_CHOICE);
    const uint32_t accepted = g_fresh;
    /* reset (the EEPROM stays): the floor restarts at the persisted bound, above every accepted value */
    start();
    CHECK(app_secoc()->floor >= accepted && app_secoc()->floor == SECOC_WINDOW);
    CHECK(app_secoc()->reserved == 2u * SECOC_WINDOW);
    /* after a reset the E2E receivers start over, so the recorded pair passes E2E: the freshness stops it */
    send_raw(RAESS_CONFIG_CMD_FRAME_ID, d);
    send_raw(RAESS_CONFIG_AUTH_FRAME_ID, auth);
    fake_tx_clear();
    settle();
    CHECK(config_ack().result == RAESS_CMD_ACK_RESULT_REPLAYED_CHOICE);
    CHECK(app_safety()->host.timeout_ms == RAESS_CFG_HOST_TIMEOUT_MS);
    /* a torn write of the newer slot: the older one is still read, never a lower floor than it */
    uint8_t *nv = fake_nv();
    uint32_t v0 = 0;
    (void)secoc_nv_decode(nv, &v0);
    const uint8_t newer = v0 == 2u * SECOC_WINDOW ? 0u : 1u;
    nv[newer * SECOC_NV_SLOT_LEN + 2] ^= 0x40u;
    start();
    CHECK(app_secoc()->floor == SECOC_WINDOW);
}

static void the_reserve_is_persisted_before_it_is_used(void)
{
    fake_nv_erase();
    start();
    uint8_t d[8];
    /* a host far ahead (e.g. it has talked to this device before a reflash): authentic, but beyond
     * the persisted bound; BUSY until the bound is written, then accepted */
    fake_nv_set_busy(3); /* each EEPROM byte takes 3 ticks */
    const unsigned writes = fake_nv_writes();
    g_fresh = 1000;
    pack_timeout(d, 300);
    (void)send_authed(RAESS_CONFIG_CMD_FRAME_ID, d);
    fake_tx_clear();
    settle();
    CHECK(config_ack().result == RAESS_CMD_ACK_RESULT_BUSY_CHOICE);
    CHECK(app_safety()->host.timeout_ms == RAESS_CFG_HOST_TIMEOUT_MS && app_auth_rejects() == 0);
    for (int i = 0; i < 30; i++) {
        loop();
    }
    CHECK(fake_nv_writes() == writes + SECOC_NV_SLOT_LEN && app_secoc()->reserved == 1001u + SECOC_WINDOW);
    pack_timeout(d, 300);
    (void)send_authed(RAESS_CONFIG_CMD_FRAME_ID, d);
    fake_tx_clear();
    settle();
    CHECK(config_ack().result == RAESS_CMD_ACK_RESULT_OK_CHOICE && app_secoc()->floor == 1002u);
    /* while a renewal is being written, accepted values never pass the bound already on the EEPROM */
    for (int i = 0; i < 200; i++) {
        pack_timeout(d, 300);
        (void)send_authed(RAESS_CONFIG_CMD_FRAME_ID, d);
        settle();
        CHECK(app_secoc()->floor <= app_secoc()->reserved);
    }
    uint32_t a = 0;
    uint32_t b = 0;
    const uint8_t *nv = fake_nv();
    CHECK(secoc_nv_decode(nv, &a) || secoc_nv_decode(nv + SECOC_NV_SLOT_LEN, &b));
    (void)secoc_nv_decode(nv, &a);
    (void)secoc_nv_decode(nv + SECOC_NV_SLOT_LEN, &b);
    CHECK((a > b ? a : b) >= app_secoc()->floor);
}

void suite_app(void)
{
    RUN(boots_into_latched_stop);
    RUN(periods);
    RUN(config_ok_applies);
    RUN(config_out_of_range_not_applied);
    RUN(config_unknown_param);
    RUN(config_auth_timeout);
    RUN(config_auth_in_a_later_tick_while_the_clock_runs_on);
    RUN(config_wrong_data_counter);
    RUN(rejects_are_counted);
    RUN(slcan_answers);
    RUN(congested_link_drops_not_blocks);
    RUN(clear_then_force_stop_in_the_same_tick);
    RUN(host_lost_stops);
    RUN(operator_stop_request);
    RUN(config_takes_effect_on_the_cores);
    RUN(profile_and_mode_commands);
    RUN(imu_is_configured_and_filtered);
    RUN(pedal_press_is_reported);
    RUN(wrong_key_and_missing_mac_are_refused_and_counted);
    RUN(a_replayed_command_is_refused);
    RUN(freshness_survives_a_reset);
    RUN(the_reserve_is_persisted_before_it_is_used);
}
