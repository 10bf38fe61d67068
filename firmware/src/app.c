/* The walking skeleton: heartbeat, safety state (always a latched power-on stop for now), run permit
 * held low, and authenticated-by-pair configuration. Real safety logic is a later issue. */
#include "app.h"

#include <string.h>

#include "hal.h"
#include "raess.h"
#include "raess_config.h"

typedef struct {
    uint8_t active;
    uint8_t counter;  /* E2E counter of the data frame: the auth frame names it */
    uint32_t rx_ms;
    struct raess_config_cmd_t cmd;
} pending_cmd_t;

static link_t g_link;
static cfg_t g_cfg;
static pending_cmd_t g_pending;
static uint8_t g_faults;
static uint32_t g_next_safety_ms;
static uint32_t g_next_status_ms;
static uint32_t g_last_heartbeat_ms; /* for the host watchdog (later issue) */

/* Rollover-safe "now has reached t". */
static uint8_t due(uint32_t now, uint32_t t)
{
    return (int32_t)(now - t) >= 0;
}

static void next_deadline(uint32_t *t, uint32_t now, uint32_t period)
{
    *t += period;
    if (due(now, *t)) {
        *t = now + period; /* we fell behind (e.g. a long stall): do not burst to catch up */
    }
}

static void send_ack(uint8_t acked_counter, uint8_t param_id, uint8_t result, uint16_t detail)
{
    struct raess_cmd_ack_t ack;
    uint8_t data[8];
    memset(&ack, 0, sizeof(ack));
    ack.acked_counter = acked_counter;
    ack.acked_id = RAESS_CONFIG_CMD_FRAME_ID;
    ack.result = result;
    ack.param_id = param_id;
    ack.detail = detail;
    (void)raess_cmd_ack_pack(data, &ack, sizeof(data));
    (void)link_send(&g_link, RAESS_CMD_ACK_FRAME_ID, data);
}

static void finish_config(void)
{
    const struct raess_config_cmd_t *cmd = &g_pending.cmd;
    const cfg_result_t r = cfg_apply_cmd(&g_cfg, cmd);
    if (r == CFG_UNKNOWN_PARAM) {
        /* CmdAck.ParamId only names known parameters; the unknown raw id goes into Detail */
        send_ack(g_pending.counter, 0, (uint8_t)r, cmd->param_id);
    } else {
        send_ack(g_pending.counter, cmd->param_id, (uint8_t)r, 0);
    }
    g_pending.active = 0;
}

static void on_config_cmd(const hal_frame_t *f, uint32_t now)
{
    if (g_pending.active) {
        /* a new command replaces one whose auth never came: nack the old one */
        send_ack(g_pending.counter, g_pending.cmd.param_id,
                 RAESS_CMD_ACK_RESULT_AUTH_TIMEOUT_CHOICE, 0);
        g_faults |= APP_FAULT_AUTH;
    }
    memset(&g_pending.cmd, 0, sizeof(g_pending.cmd));
    (void)raess_config_cmd_unpack(&g_pending.cmd, f->data, f->len);
    g_pending.counter = g_pending.cmd.e2_e_counter;
    g_pending.rx_ms = now;
    g_pending.active = 1;
}

static void on_config_auth(const hal_frame_t *f)
{
    struct raess_config_auth_t auth;
    (void)raess_config_auth_unpack(&auth, f->data, f->len);
    if (!g_pending.active) {
        g_faults |= APP_FAULT_AUTH; /* an authenticator for nothing */
        return;
    }
    if (auth.data_counter != g_pending.counter) {
        send_ack(g_pending.counter, g_pending.cmd.param_id,
                 RAESS_CMD_ACK_RESULT_AUTH_FAILED_CHOICE, 0);
        g_faults |= APP_FAULT_AUTH;
        g_pending.active = 0;
        return;
    }
    /* PLACEHOLDER: auth.mac and auth.freshness_low are not verified yet. The frame layout is fixed
     * (DBC ConfigAuth); the truncated SipHash/AES-CMAC over (data ID, data payload, full freshness)
     * and the freshness/replay check come in the security issue. Until then only the pairing
     * (DataCounter within APP_AUTH_TIMEOUT_MS) is enforced. */
    finish_config();
}

static void on_frame(const hal_frame_t *f)
{
    const uint32_t now = hal_millis();
    switch (f->id) {
    case RAESS_HOST_HEARTBEAT_FRAME_ID:
        g_last_heartbeat_ms = now;
        break;
    case RAESS_CONFIG_CMD_FRAME_ID:
        on_config_cmd(f, now);
        break;
    case RAESS_CONFIG_AUTH_FRAME_ID:
        on_config_auth(f);
        break;
    default:
        break; /* stop / profile / mode commands: later issues */
    }
}

uint8_t app_fault_flags(void)
{
    return (uint8_t)(g_faults | hal_faults() | (g_link.e2e_error ? APP_FAULT_E2E : 0u));
}

static void send_safety_state(uint32_t now)
{
    struct raess_safety_state_t s;
    uint8_t data[8];
    memset(&s, 0, sizeof(s));
    /* a reset starts in a latched stop; clearing it needs the (later) authenticated StopClearReq */
    s.state = RAESS_SAFETY_STATE_STATE_STOP_CHOICE;
    s.reason = RAESS_SAFETY_STATE_REASON_POWER_ON_CHOICE;
    s.latched = 1;
    s.run_permit = hal_pin_read(HAL_PIN_RUN_PERMIT);
    s.active_profile = RAESS_CFG_DEFAULT_PROFILE;
    s.mode = RAESS_SAFETY_STATE_MODE_STANDBY_CHOICE;
    s.uptime_ms = now;
    (void)raess_safety_state_pack(data, &s, sizeof(data));
    (void)link_send(&g_link, RAESS_SAFETY_STATE_FRAME_ID, data);
}

static void send_fw_status(uint32_t now)
{
    struct raess_fw_status_t s;
    uint8_t data[8];
    memset(&s, 0, sizeof(s));
    s.fw_state = RAESS_FW_STATUS_FW_STATE_RUN_CHOICE;
    s.uptime_ms = now;
    s.fault_flags = app_fault_flags();
    s.rejected_frames = g_link.rejected;
    (void)raess_fw_status_pack(data, &s, sizeof(data));
    (void)link_send(&g_link, RAESS_FW_STATUS_FRAME_ID, data);
}

void setup(void)
{
    static const e2e_sm_cfg_t sm_cfg = {
        RAESS_CFG_E2E_WINDOW_SIZE, RAESS_CFG_E2E_MIN_OK_INIT, RAESS_CFG_E2E_MIN_OK_INVALID,
        RAESS_CFG_E2E_MAX_ERROR_VALID};
    hal_pin_mode(HAL_PIN_RUN_PERMIT, HAL_OUTPUT);
    hal_pin_mode(HAL_PIN_LED, HAL_OUTPUT);
    /* permit low first: nothing may move before the safety layer has decided */
    hal_pin_write(HAL_PIN_RUN_PERMIT, 0);
    hal_pin_write(HAL_PIN_LED, 0);
    hal_pin_mode(HAL_PIN_PEDAL_LEFT, HAL_INPUT_PULLUP);
    hal_pin_mode(HAL_PIN_PEDAL_RIGHT, HAL_INPUT_PULLUP);

    cfg_init(&g_cfg);
    g_faults = cfg_defaults_valid() ? 0u : APP_FAULT_CONFIG;
    memset(&g_pending, 0, sizeof(g_pending));
    link_init(&g_link, RAESS_CFG_E2E_MAX_DELTA_COUNTER, &sm_cfg, on_frame);
    const uint32_t now = hal_millis();
    g_next_safety_ms = now;
    g_next_status_ms = now;
    g_last_heartbeat_ms = now;
}

void loop(void)
{
    link_poll(&g_link);
    const uint32_t now = hal_millis();
    if (g_pending.active && (uint32_t)(now - g_pending.rx_ms) > APP_AUTH_TIMEOUT_MS) {
        send_ack(g_pending.counter, g_pending.cmd.param_id,
                 RAESS_CMD_ACK_RESULT_AUTH_TIMEOUT_CHOICE, 0);
        g_faults |= APP_FAULT_AUTH;
        g_pending.active = 0;
    }
    /* the skeleton holds the permit low on every tick, so no path can leave it high */
    hal_pin_write(HAL_PIN_RUN_PERMIT, 0);
    hal_pin_write(HAL_PIN_LED, 0);
    if (due(now, g_next_safety_ms)) {
        send_safety_state(now);
        next_deadline(&g_next_safety_ms, now, RAESS_CYCLE_MS_SAFETY_STATE);
    }
    if (due(now, g_next_status_ms)) {
        send_fw_status(now);
        next_deadline(&g_next_status_ms, now, RAESS_CYCLE_MS_FW_STATUS);
    }
}

const link_t *app_link(void)
{
    return &g_link;
}

const cfg_t *app_cfg(void)
{
    return &g_cfg;
}
