/* The sensor / pedal / safety node (paper 1, Secs. III.B-C, IV): force guard, host watchdog, run
 * permit, pedal debouncing, adaptive IMU filter and the authenticated commands. See app.h for the
 * shape of a tick. Everything reaches the hardware through hal.h only. */
#include "app.h"

#include <string.h>

#include "hal.h"
#include "hal_rom.h"
#include "raess.h"
#include "raess_config.h"
#include "raess_key.h"
#include "secoc.h"

/* One authenticated command waiting for its auth frame (ID + 1). The data frame is kept raw (8 bytes)
 * rather than unpacked: the unpacked ConfigCmd struct alone is 50 bytes of the AVR's RAM. */
typedef struct {
    uint8_t active;
    uint8_t verifying; /* its auth frame came: the MAC is being computed (secoc_job_t) */
    uint8_t counter;   /* E2E counter of the data frame: the auth frame names it */
    uint8_t newer;     /* the freshness lies above the floor */
    uint16_t id;       /* data frame ID */
    uint32_t rx_ms;
    uint32_t fresh;    /* the full freshness value the auth frame stands for */
    uint32_t mac;      /* the MAC it carries */
    uint8_t data[8];
} pending_cmd_t;

/* Phases of the cyclic frames within their periods (ms): spread so that a tick rarely carries more
 * than one cyclic frame (the AVR's TX ring holds about five SLCAN lines). */
enum {
    PHASE_SAFETY = 0,
    PHASE_FORCE = 2,
    PHASE_IMU_ACCEL = 4,
    PHASE_IMU_GYRO = 6,
    PHASE_PEDALS = 8,
    PHASE_STATUS = 9,
    PHASE_AUTH = 19 /* of AuthStatus's 100 ms: not on a 10 ms frame's tick */
};

enum { AXES = 6 };

/* Background writer of the freshness bound (secoc.h) into two alternating NV slots: one byte per
 * tick once the EEPROM is ready, so programming (~3.4 ms a byte) never stalls the 1 ms tick. */
typedef struct {
    uint8_t busy;
    uint8_t pos;  /* the next byte to write; SECOC_NV_SLOT_LEN: all written, waiting for the last */
    uint8_t slot; /* the slot written next: the one not holding the newest value */
    uint8_t buf[SECOC_NV_SLOT_LEN];
    uint32_t value;
} nv_writer_t;

static const uint8_t g_key[SECOC_KEY_LEN] = RAESS_KEY_BYTES;
static secoc_t g_sec;
static secoc_job_t g_mac_job;
static nv_writer_t g_nvw;
static uint16_t g_auth_rejects; /* commands refused: unauthenticated, wrong key, replayed, timed out */
static uint8_t g_auth_changed;
static uint32_t g_next_auth_ms;

static link_t g_link;
static cfg_t g_cfg;
static pending_cmd_t g_pending;
static safety_t g_safety;
static force_guard_t g_force;
static debounce_t g_pedal[2];
static kalman_t g_kf[AXES];
static kalman_params_t g_kp;
static int16_t g_imu_raw[AXES];
static uint8_t g_imu_phase;   /* 1..4: the ticks after a read, filtering (imu_filter) */
static uint8_t g_imu_fresh;   /* a new sample waits to be filtered */
static uint8_t g_profile;
static uint8_t g_mode;
static uint8_t g_faults;
static uint8_t g_last_safety[3]; /* byte 1 (high nibble), 2, 3 of the last SafetyState sent */
enum { SAFETY_KEY_LEN = 6 };
static uint8_t g_last_safety_key[SAFETY_KEY_LEN]; /* safety_key() of the last SafetyState sent */
static uint8_t g_last_safety_valid;
static uint8_t g_pedals_changed;
static uint32_t g_next_safety_ms;
static uint32_t g_next_status_ms;
static uint32_t g_next_force_ms;
static uint32_t g_next_accel_ms;
static uint32_t g_next_gyro_ms;
static uint32_t g_next_pedals_ms;
static uint32_t g_next_imu_ms;

/* Rollover-safe "now has reached t". */
static uint8_t due(uint32_t now, uint32_t t)
{
    return (int32_t)(now - t) >= 0;
}

/* ms from t to now; 0 if t is later: a frame is stamped when it is read, which may be after the tick's
 * own "now" (the clock runs on during link_poll), and that must not read as 2^32 ms ago. */
static uint32_t elapsed(uint32_t now, uint32_t t)
{
    return (int32_t)(now - t) > 0 ? now - t : 0u;
}

static void next_deadline(uint32_t *t, uint32_t now, uint32_t period)
{
    *t += period;
    if (due(now, *t)) {
        *t = now + period; /* we fell behind (e.g. a long stall): do not burst to catch up */
    }
}

/* ---- configuration -> cores ----------------------------------------------------------------- */

/* Direct access by index: no lookup switch on every use */
#define PARAM(NAME) (g_cfg.value[CFG_IDX_##NAME])

static void apply_force_config(void)
{
    force_configure(&g_force, PARAM(FORCE_EPS_LOW), PARAM(FORCE_EPS_HIGH),
                    PARAM(FORCE_HYSTERESIS), RAESS_CFG_FORCE_ADC_FULL_SCALE_RAW);
}

static void apply_imu_config(void)
{
    kalman_params(&g_kp, PARAM(IMU_PROCESS_NOISE), PARAM(IMU_MEAS_NOISE_INIT),
                  PARAM(IMU_MEAS_NOISE_MIN), PARAM(IMU_FORGETTING),
                  PARAM(IMU_GATE_SIGMA), PARAM(IMU_GATE_RELEASE));
}

/* A parameter changed: make it take effect on its core. */
static void config_changed(uint8_t id)
{
    switch (id) {
    case RAESS_CFG_FORCE_EPS_LOW_ID:
    case RAESS_CFG_FORCE_EPS_HIGH_ID:
    case RAESS_CFG_FORCE_HYSTERESIS_ID:
        apply_force_config();
        break;
    case RAESS_CFG_HOST_TIMEOUT_MS_ID:
        safety_set_host_timeout(&g_safety, (uint16_t)PARAM(HOST_TIMEOUT_MS));
        break;
    case RAESS_CFG_PEDAL_DEBOUNCE_MS_ID:
        break; /* read on every sample */
    default:
        apply_imu_config();
        if (id == RAESS_CFG_IMU_MEAS_NOISE_INIT_ID || id == RAESS_CFG_IMU_FORGETTING_ID) {
            for (uint8_t a = 0; a < AXES; a++) {
                kalman_restart_adaptation(&g_kf[a], &g_kp);
            }
        }
        break;
    }
}

/* Tissue profile: its thresholds become the active FORCE_EPS_LOW / FORCE_EPS_HIGH (which ConfigCmd
 * may then override until the next ProfileCmd). The table is in program memory (hal_rom.h). */
static const int32_t PROFILE_EPS[RAESS_CFG_TISSUE_COUNT][2] HAL_ROM = {
#define APP_X_TISSUE(i, lo, hi) {(lo), (hi)},
    RAESS_CFG_TISSUES(APP_X_TISSUE)
#undef APP_X_TISSUE
};

static uint8_t select_profile(uint8_t idx)
{
    if (idx >= RAESS_CFG_TISSUE_COUNT) {
        return RAESS_CMD_ACK_RESULT_UNKNOWN_PROFILE_CHOICE;
    }
    const int32_t lo = hal_rom_i32(&PROFILE_EPS[idx][0]);
    const int32_t hi = hal_rom_i32(&PROFILE_EPS[idx][1]);
    if (cfg_check(RAESS_CFG_FORCE_EPS_LOW_ID, lo) != CFG_OK ||
        cfg_check(RAESS_CFG_FORCE_EPS_HIGH_ID, hi) != CFG_OK || lo >= hi) {
        return RAESS_CMD_ACK_RESULT_OUT_OF_RANGE_CHOICE;
    }
    (void)cfg_set(&g_cfg, RAESS_CFG_FORCE_EPS_LOW_ID, lo);
    (void)cfg_set(&g_cfg, RAESS_CFG_FORCE_EPS_HIGH_ID, hi);
    g_profile = idx;
    apply_force_config();
    return RAESS_CMD_ACK_RESULT_OK_CHOICE;
}

/* ---- frames out ----------------------------------------------------------------------------- */

static void send_ack(uint16_t acked_id, uint8_t acked_counter, uint8_t param_id, uint8_t result,
                     uint16_t detail)
{
    struct raess_cmd_ack_t ack;
    uint8_t data[8];
    memset(&ack, 0, sizeof(ack));
    ack.acked_counter = acked_counter;
    ack.acked_id = acked_id;
    ack.result = result;
    ack.param_id = param_id;
    ack.detail = detail;
    (void)raess_cmd_ack_pack(data, &ack, sizeof(data));
    (void)link_send(&g_link, RAESS_CMD_ACK_FRAME_ID, data);
}

static void pack_safety(uint8_t data[8], uint32_t now)
{
    struct raess_safety_state_t s;
    memset(&s, 0, sizeof(s));
    s.state = safety_state(&g_safety);
    s.reason = g_safety.reason;
    s.latched = g_safety.latched;
    s.run_permit = hal_pin_read(HAL_PIN_RUN_PERMIT);
    s.active_profile = g_profile;
    s.mode = g_mode;
    s.uptime_ms = now;
    (void)raess_safety_state_pack(data, &s, 8);
}

/* The inputs of SafetyState bytes 1..3 (all but the uptime and E2E), one byte each: if they are
 * unchanged since the last SafetyState sent, so are those bytes, and the per-tick change check needs
 * no frame packing. */
static void safety_key(uint8_t key[SAFETY_KEY_LEN])
{
    key[0] = safety_state(&g_safety);
    key[1] = g_safety.reason;
    key[2] = g_safety.latched;
    key[3] = hal_pin_read(HAL_PIN_RUN_PERMIT);
    key[4] = g_profile;
    key[5] = g_mode;
}

static void send_safety_state(uint32_t now)
{
    uint8_t data[8];
    safety_key(g_last_safety_key);
    g_last_safety_valid = 1;
    pack_safety(data, now);
    memcpy(g_last_safety, data + 1, sizeof(g_last_safety));
    g_last_safety[0] &= 0xF0u; /* the E2E counter nibble is not state */
    (void)link_send(&g_link, RAESS_SAFETY_STATE_FRAME_ID, data);
}

/* Has anything of the SafetyState (state, reason, latch, permit, profile, mode) changed? */
static uint8_t safety_changed(uint32_t now)
{
    uint8_t data[8];
    uint8_t key[SAFETY_KEY_LEN];
    safety_key(key);
    if (g_last_safety_valid && memcmp(key, g_last_safety_key, sizeof(key)) == 0) {
        return 0;
    }
    pack_safety(data, now);
    return (uint8_t)((data[1] & 0xF0u) != g_last_safety[0] || data[2] != g_last_safety[1] ||
                     data[3] != g_last_safety[2]);
}

uint8_t app_fault_flags(void)
{
    return (uint8_t)(g_faults | hal_faults() | (g_link.e2e_error ? APP_FAULT_E2E : 0u));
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

static void send_auth_status(void)
{
    struct raess_auth_status_t s;
    uint8_t data[8];
    s.e2_e_crc = 0;
    s.e2_e_counter = 0;
    s.key_kind = RAESS_KEY_KIND;
    s.freshness_floor = g_sec.floor;
    s.auth_rejects = g_auth_rejects;
    (void)raess_auth_status_pack(data, &s, sizeof(data));
    (void)link_send(&g_link, RAESS_AUTH_STATUS_FRAME_ID, data);
}

/* ---- freshness bound in NV ------------------------------------------------------------------ */

static void nv_step(void)
{
    if (!g_nvw.busy) {
        const uint32_t want = secoc_reserve_wanted(&g_sec);
        if (want) {
            secoc_nv_encode(want, g_nvw.buf);
            g_nvw.value = want;
            g_nvw.pos = 0;
            g_nvw.busy = 1;
        }
        return;
    }
    if (!hal_nv_ready()) {
        return;
    }
    if (g_nvw.pos < SECOC_NV_SLOT_LEN) {
        hal_nv_write((uint16_t)(g_nvw.slot * SECOC_NV_SLOT_LEN + g_nvw.pos), g_nvw.buf[g_nvw.pos]);
        g_nvw.pos++;
        return;
    }
    /* the last byte is programmed: only now may freshness values up to it be accepted */
    secoc_persisted(&g_sec, g_nvw.value);
    g_nvw.slot ^= 1u;
    g_nvw.busy = 0;
}

/* The newest valid slot (a torn write leaves the other one intact); a blank device starts at 0. */
static void nv_load(void)
{
    uint32_t best = 0;
    uint8_t best_slot = 1;
    for (uint8_t slot = 0; slot < 2; slot++) {
        uint8_t b[SECOC_NV_SLOT_LEN];
        uint32_t v;
        for (uint8_t i = 0; i < SECOC_NV_SLOT_LEN; i++) {
            b[i] = hal_nv_read((uint16_t)(slot * SECOC_NV_SLOT_LEN + i));
        }
        if (secoc_nv_decode(b, &v) && v >= best) {
            best = v;
            best_slot = slot;
        }
    }
    secoc_init(&g_sec, best);
    memset(&g_nvw, 0, sizeof(g_nvw));
    g_nvw.slot = best_slot ^ 1u;
    /* reserve a window before the first command: the permit is low during boot anyway */
    do {
        nv_step();
    } while (g_nvw.busy);
}

static void send_force(void)
{
    struct raess_force_t s;
    uint8_t data[8];
    int16_t f[3];
    uint16_t mag;
    force_frame_values(&g_force, RAESS_CFG_FORCE_ADC_FULL_SCALE_RAW, f, &mag);
    memset(&s, 0, sizeof(s));
    s.zone = g_force.zone;
    s.fx = f[0];
    s.fy = f[1];
    s.fz = f[2];
    s.magnitude = mag;
    (void)raess_force_pack(data, &s, sizeof(data));
    (void)link_send(&g_link, RAESS_FORCE_FRAME_ID, data);
}

static void send_pedals(uint32_t now)
{
    struct raess_pedals_t s;
    uint8_t data[8];
    memset(&s, 0, sizeof(s));
    s.left_pressed = g_pedal[0].level;
    s.right_pressed = g_pedal[1].level;
    s.left_press_count = g_pedal[0].presses;
    s.left_release_count = g_pedal[0].releases;
    s.right_press_count = g_pedal[1].presses;
    s.right_release_count = g_pedal[1].releases;
    const uint32_t d = deb_duration(&g_pedal[0], now);
    s.left_state_ms = d > 0xFFFFu ? 0xFFFFu : (uint16_t)d;
    (void)raess_pedals_pack(data, &s, sizeof(data));
    (void)link_send(&g_link, RAESS_PEDALS_FRAME_ID, data);
}

static void send_imu(uint8_t gyro)
{
    uint8_t data[8];
    const kalman_t *k = &g_kf[gyro ? 3 : 0];
    if (gyro) {
        struct raess_imu_gyro_t s;
        s.e2_e_crc = 0;
        s.e2_e_counter = 0;
        s.gx = kalman_milli(&k[0]);
        s.gy = kalman_milli(&k[1]);
        s.gz = kalman_milli(&k[2]);
        (void)raess_imu_gyro_pack(data, &s, sizeof(data));
        (void)link_send(&g_link, RAESS_IMU_GYRO_FRAME_ID, data);
    } else {
        struct raess_imu_accel_t s;
        s.e2_e_crc = 0;
        s.e2_e_counter = 0;
        s.ax = kalman_milli(&k[0]);
        s.ay = kalman_milli(&k[1]);
        s.az = kalman_milli(&k[2]);
        (void)raess_imu_accel_pack(data, &s, sizeof(data));
        (void)link_send(&g_link, RAESS_IMU_ACCEL_FRAME_ID, data);
    }
}

/* ---- frames in ------------------------------------------------------------------------------ */

static uint8_t finish_config(const pending_cmd_t *pc, uint8_t *param_id, uint16_t *detail)
{
    *detail = 0;
    const int32_t old_lo = PARAM(FORCE_EPS_LOW);
    const int32_t old_hi = PARAM(FORCE_EPS_HIGH);
    cfg_result_t r = cfg_apply_payload(&g_cfg, pc->data, param_id);
    if (r == CFG_UNKNOWN_PARAM) {
        /* CmdAck.ParamId only names known parameters; the unknown raw id goes into Detail */
        *detail = *param_id;
        *param_id = 0;
        return (uint8_t)r;
    }
    if (r == CFG_OK && PARAM(FORCE_EPS_LOW) >= PARAM(FORCE_EPS_HIGH)) {
        /* eps_L must stay below eps_H: undo, and say so */
        (void)cfg_set(&g_cfg, RAESS_CFG_FORCE_EPS_LOW_ID, old_lo);
        (void)cfg_set(&g_cfg, RAESS_CFG_FORCE_EPS_HIGH_ID, old_hi);
        r = CFG_OUT_OF_RANGE;
    }
    if (r == CFG_OK) {
        config_changed(*param_id);
    }
    return (uint8_t)r;
}

/* The auth frame arrived and matched: act on the data frame. */
static void finish_command(uint32_t now)
{
    const pending_cmd_t *pc = &g_pending;
    uint8_t param_id = 0;
    uint16_t detail = 0;
    uint8_t result;
    switch (pc->id) {
    case RAESS_STOP_CLEAR_REQ_FRAME_ID: {
        struct raess_stop_clear_req_t c;
        (void)raess_stop_clear_req_unpack(&c, pc->data, 8);
        result = safety_clear(&g_safety, c.clear_reason, now);
        if (result == SAFETY_CLEAR_WRONG_REASON) {
            detail = g_safety.reason;
        } else if (result == SAFETY_CLEAR_REFUSED_UNSAFE) {
            detail = g_safety.unsafe;
        }
        break;
    }
    case RAESS_PROFILE_CMD_FRAME_ID: {
        struct raess_profile_cmd_t c;
        (void)raess_profile_cmd_unpack(&c, pc->data, 8);
        result = select_profile(c.profile_id);
        detail = c.profile_id;
        break;
    }
    case RAESS_MODE_CMD_FRAME_ID: {
        struct raess_mode_cmd_t c;
        (void)raess_mode_cmd_unpack(&c, pc->data, 8);
        if (raess_mode_cmd_mode_is_in_range(c.mode)) {
            g_mode = c.mode;
            result = RAESS_CMD_ACK_RESULT_OK_CHOICE;
        } else {
            result = RAESS_CMD_ACK_RESULT_BAD_MODE_CHOICE;
            detail = c.mode;
        }
        break;
    }
    default:
        result = finish_config(pc, &param_id, &detail);
        break;
    }
    send_ack(pc->id, pc->counter, param_id, result, detail);
    g_pending.active = 0;
}

static uint8_t pending_param(void)
{
    return g_pending.id == RAESS_CONFIG_CMD_FRAME_ID ? g_pending.data[2] : 0u; /* ParamId: byte 2 */
}

/* Nack the pending command, count it, and drop it. */
static void auth_reject(uint8_t result)
{
    if (result != RAESS_CMD_ACK_RESULT_BUSY_CHOICE) {
        g_auth_rejects++;
        g_faults |= APP_FAULT_AUTH;
    }
    send_ack(g_pending.id, g_pending.counter, pending_param(), result, g_auth_rejects);
    g_pending.active = 0;
    g_pending.verifying = 0;
    g_auth_changed = 1;
}

static void on_command(const hal_frame_t *f, uint32_t now)
{
    if (g_pending.verifying) {
        /* one command at a time: the one being verified keeps its place, the newcomer waits */
        send_ack((uint16_t)f->id, f->data[1] & 0x0Fu, 0, RAESS_CMD_ACK_RESULT_BUSY_CHOICE, 0);
        return;
    }
    if (g_pending.active) {
        /* a new command replaces one whose auth never came: nack the old one */
        auth_reject(RAESS_CMD_ACK_RESULT_AUTH_TIMEOUT_CHOICE);
    }
    memcpy(g_pending.data, f->data, 8);
    g_pending.id = (uint16_t)f->id;
    g_pending.counter = f->data[1] & 0x0Fu;
    g_pending.rx_ms = now;
    g_pending.active = 1;
}

static void on_auth(const hal_frame_t *f)
{
    /* every *Auth frame has the ConfigAuth layout (protocol/README.md, "layout fixed") */
    struct raess_config_auth_t auth;
    (void)raess_config_auth_unpack(&auth, f->data, f->len);
    if (!g_pending.active || g_pending.verifying || f->id != (uint32_t)g_pending.id + 1u) {
        g_auth_rejects++; /* an authenticator for nothing */
        g_faults |= APP_FAULT_AUTH;
        g_auth_changed = 1;
        return;
    }
    if (auth.data_counter != g_pending.counter) {
        auth_reject(RAESS_CMD_ACK_RESULT_AUTH_FAILED_CHOICE);
        return;
    }
    /* the MAC is computed over the next ticks (mac_tick), a few SipRounds each */
    g_pending.fresh = secoc_freshness(&g_sec, auth.freshness_low, &g_pending.newer);
    g_pending.mac = auth.mac;
    g_pending.verifying = 2;
    g_pending.rx_ms = hal_millis(); /* the verdict is due APP_MAC_VERDICT_MS after the auth frame */
    secoc_job_start(&g_mac_job, g_key, g_pending.id, g_pending.data, g_pending.fresh);
}

/* Half a SipRound of the pending command's MAC in each tick that filters at most one IMU axis (see
 * imu_filter: phases 1 and 3 carry two) and did not receive the auth frame; the verdict at
 * APP_MAC_VERDICT_MS after the auth frame, once all are done: a fixed time on every target, however
 * its ticks ran. */
static void mac_tick(uint32_t now)
{
    if (g_pending.verifying == 2u) {
        g_pending.verifying = 1; /* this tick parsed the frames: start in the next */
        return;
    }
    if (!g_pending.verifying) {
        return;
    }
    uint8_t done = g_mac_job.round >= SECOC_JOB_STEPS;
    if (!done && !((g_imu_phase == 1u || g_imu_phase == 3u) && !due(now, g_next_imu_ms))) {
        hal_mark(HAL_MARK_MAC);
        done = secoc_job_run(&g_mac_job, 1);
        hal_mark(HAL_MARK_TICK);
    }
    if (!done || elapsed(now, g_pending.rx_ms) < APP_MAC_VERDICT_MS) {
        return;
    }
    g_pending.verifying = 0;
    switch (secoc_decide(&g_sec, g_pending.fresh, g_pending.newer, secoc_job_mac(&g_mac_job) == g_pending.mac)) {
    case SECOC_OK:
        g_auth_changed = 1;
        finish_command(now);
        return;
    case SECOC_REPLAYED:
        auth_reject(RAESS_CMD_ACK_RESULT_REPLAYED_CHOICE);
        return;
    case SECOC_AHEAD:
        auth_reject(RAESS_CMD_ACK_RESULT_BUSY_CHOICE); /* authentic: retry once the bound is stored */
        return;
    default:
        auth_reject(RAESS_CMD_ACK_RESULT_AUTH_FAILED_CHOICE);
        return;
    }
}

static void on_frame(const hal_frame_t *f)
{
    const uint32_t now = hal_millis();
    switch (f->id) {
    case RAESS_HOST_HEARTBEAT_FRAME_ID: {
        struct raess_host_heartbeat_t hb;
        (void)raess_host_heartbeat_unpack(&hb, f->data, f->len);
        const uint8_t valid = link_rx_state(&g_link, RAESS_HOST_HEARTBEAT_FRAME_ID) == E2E_SM_VALID;
        (void)safety_heartbeat(&g_safety, now, hb.host_uptime_ms, valid);
        break;
    }
    case RAESS_STOP_REQUEST_FRAME_ID:
        /* not authenticated on purpose: a stop must always be possible */
        safety_latch(&g_safety, SAFETY_REASON_OPERATOR_STOP);
        break;
    case RAESS_STOP_CLEAR_REQ_FRAME_ID:
    case RAESS_PROFILE_CMD_FRAME_ID:
    case RAESS_MODE_CMD_FRAME_ID:
    case RAESS_CONFIG_CMD_FRAME_ID:
        on_command(f, now);
        break;
    case RAESS_STOP_CLEAR_AUTH_FRAME_ID:
    case RAESS_PROFILE_AUTH_FRAME_ID:
    case RAESS_MODE_AUTH_FRAME_ID:
    case RAESS_CONFIG_AUTH_FRAME_ID:
        on_auth(f);
        break;
    default:
        break;
    }
}

/* ---- sensors -------------------------------------------------------------------------------- */

/* round(v / 64), halves away from zero, for |v| < 2^30: unsigned shifts rather than a signed division
 * (a libgcc call on the AVR) */
static int32_t shr6_round(int32_t v)
{
    return v >= 0 ? (int32_t)(((uint32_t)v + 32u) >> 6) : -(int32_t)(((uint32_t)-v + 32u) >> 6);
}

int32_t app_accel_q8(int16_t counts)
{
    /* 9.80665 m/s^2 / 8192 LSB = 1.197101 mm/s^2 per count = 306.458 / 256: 19613 / 64 */
    const int32_t v = (int32_t)counts * 19613;
    return shr6_round(v);
}

int32_t app_gyro_q8(int16_t counts)
{
    /* pi / 180 rad/deg / 65.5 LSB = 0.266462 mrad/s per count = 68.214 / 256: 4366 / 64 */
    const int32_t v = (int32_t)counts * 4366;
    return shr6_round(v);
}

static void imu_setup(void)
{
    uint8_t v = 0;
    const uint8_t accel = APP_IMU_ACCEL_FS;
    const uint8_t gyro = APP_IMU_GYRO_FS;
    const uint8_t wake = 0;
    if (hal_i2c_read(APP_IMU_ADDR, APP_IMU_REG_WHO_AM_I, &v, 1) != 0 || v != APP_IMU_WHO_AM_I ||
        hal_i2c_write(APP_IMU_ADDR, APP_IMU_REG_PWR_MGMT_1, &wake, 1) != 0 ||
        hal_i2c_write(APP_IMU_ADDR, APP_IMU_REG_ACCEL_CONFIG, &accel, 1) != 0 ||
        hal_i2c_write(APP_IMU_ADDR, APP_IMU_REG_GYRO_CONFIG, &gyro, 1) != 0) {
        g_faults |= APP_FAULT_IMU;
    }
}

static void imu_read(void)
{
    uint8_t b[14];
    hal_mark(HAL_MARK_IMU_READ);
    if (hal_i2c_read(APP_IMU_ADDR, APP_IMU_REG_DATA, b, sizeof(b)) != 0) {
        g_faults |= APP_FAULT_IMU;
        g_imu_fresh = 0;
        return;
    }
    /* accel x, y, z at 0..5, temperature at 6..7, gyro x, y, z at 8..13, big-endian */
    for (uint8_t a = 0; a < 3; a++) {
        g_imu_raw[a] = (int16_t)(((uint16_t)b[2 * a] << 8) | b[2 * a + 1]);
        g_imu_raw[3 + a] = (int16_t)(((uint16_t)b[8 + 2 * a] << 8) | b[9 + 2 * a]);
    }
    g_imu_fresh = 1;
}

/* The six axes of a sample over the four ticks after its read: 2, 1, 2, 1 (accel x, y | accel z |
 * gyro x, y | gyro z), so no tick carries more than two ~3000-cycle filter steps on the AVR and the
 * read tick (which also takes the host heartbeat) none. The accel axes are done before the ImuAccel
 * tick (phase 4), the gyro axes after the ImuGyro tick (phase 1): each frame carries whole samples. */
_Static_assert(APP_IMU_PERIOD_MS >= 5u, "imu_filter spreads a sample over the 4 ticks after its read");

static void imu_filter(uint8_t phase)
{
    const uint8_t k = (uint8_t)(phase - 1u);
    const uint8_t first = (uint8_t)((k >> 1) * 3u + (k & 1u) * 2u);
    const uint8_t end = (uint8_t)(first + ((k & 1u) ? 1u : 2u));
    for (uint8_t a = first; a < end; a++) {
        hal_mark(HAL_MARK_FILTER); /* one marker segment per axis step */
        const int32_t z = a < 3 ? app_accel_q8(g_imu_raw[a]) : app_gyro_q8(g_imu_raw[a]);
        (void)kalman_step(&g_kf[a], &g_kp, z, NULL);
        hal_mark(HAL_MARK_TICK);
    }
}

static void imu_tick(uint32_t now)
{
    if (due(now, g_next_imu_ms)) {
        next_deadline(&g_next_imu_ms, now, APP_IMU_PERIOD_MS);
        imu_read();
        g_imu_phase = 1;
        return;
    }
    if (g_imu_phase >= 1 && g_imu_phase <= 4) {
        if (g_imu_fresh) {
            imu_filter(g_imu_phase);
        }
        g_imu_phase++;
    }
}

static void pedals_tick(uint32_t now)
{
    const uint16_t interval = (uint16_t)PARAM(PEDAL_DEBOUNCE_MS);
    /* pull-ups: a pressed pedal pulls its pin low */
    const uint8_t l = !hal_pin_read(HAL_PIN_PEDAL_LEFT);
    const uint8_t r = !hal_pin_read(HAL_PIN_PEDAL_RIGHT);
    if (deb_update(&g_pedal[0], l, now, interval) != DEB_EV_NONE) {
        g_pedals_changed = 1;
    }
    if (deb_update(&g_pedal[1], r, now, interval) != DEB_EV_NONE) {
        g_pedals_changed = 1;
    }
}

static void write_permit(void)
{
    const uint8_t p = safety_permit(&g_safety);
    hal_pin_write(HAL_PIN_RUN_PERMIT, p);
    hal_pin_write(HAL_PIN_LED, p);
}

/* ---- setup / loop --------------------------------------------------------------------------- */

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
    g_auth_rejects = 0;
    g_auth_changed = 0;
    nv_load();
    link_init(&g_link, RAESS_CFG_E2E_MAX_DELTA_COUNTER, &sm_cfg, on_frame);
    const uint32_t now = hal_millis();

    safety_init(&g_safety, (uint16_t)PARAM(HOST_TIMEOUT_MS));
    g_profile = RAESS_CFG_DEFAULT_PROFILE;
    g_mode = RAESS_SAFETY_STATE_MODE_STANDBY_CHOICE;
    force_init(&g_force);
    apply_force_config();
    deb_init(&g_pedal[0], now);
    deb_init(&g_pedal[1], now);
    g_pedals_changed = 0;
    apply_imu_config();
    for (uint8_t a = 0; a < AXES; a++) {
        kalman_init(&g_kf[a], &g_kp);
        g_imu_raw[a] = 0;
    }
    g_imu_fresh = 0;
    g_imu_phase = 0;
    imu_setup();

    g_next_safety_ms = now + PHASE_SAFETY;
    g_next_force_ms = now + PHASE_FORCE;
    g_next_accel_ms = now + PHASE_IMU_ACCEL;
    g_next_gyro_ms = now + PHASE_IMU_GYRO;
    g_next_pedals_ms = now + PHASE_PEDALS;
    g_next_status_ms = now + PHASE_STATUS;
    g_next_auth_ms = now + PHASE_AUTH;
    g_next_imu_ms = now;
    memset(g_last_safety, 0xFF, sizeof(g_last_safety)); /* the first tick reports the state */
    g_last_safety_valid = 0;
}

void loop(void)
{
    hal_mark(HAL_MARK_TICK);
    uint32_t now = hal_millis();

    /* 1. the force guard first: a crossing of eps_H drops the permit before anything else runs */
    safety_force(&g_safety, force_update(&g_force, hal_adc_read(0), hal_adc_read(1), hal_adc_read(2)));
    write_permit();

    /* 2. what the host sent: heartbeats, stop requests, commands */
    link_poll(&g_link);
    if (g_pending.active && !g_pending.verifying && elapsed(now, g_pending.rx_ms) > APP_AUTH_TIMEOUT_MS) {
        auth_reject(RAESS_CMD_ACK_RESULT_AUTH_TIMEOUT_CHOICE);
    }
    mac_tick(now);
    nv_step();

    /* 3. host watchdog, then the permit as it now stands, and the state on change in this tick */
    safety_tick(&g_safety, now);
    write_permit();
    if (safety_changed(now)) {
        send_safety_state(now);
        g_next_safety_ms = now + RAESS_CYCLE_MS_SAFETY_STATE;
    } else if (due(now, g_next_safety_ms)) {
        send_safety_state(now);
        next_deadline(&g_next_safety_ms, now, RAESS_CYCLE_MS_SAFETY_STATE);
    }

    /* 4. pedals, IMU */
    pedals_tick(now);
    imu_tick(now);

    /* 5. telemetry */
    if (g_pedals_changed || due(now, g_next_pedals_ms)) {
        send_pedals(now);
        g_pedals_changed = 0;
        next_deadline(&g_next_pedals_ms, now, RAESS_CYCLE_MS_PEDALS);
    }
    if (due(now, g_next_force_ms)) {
        send_force();
        next_deadline(&g_next_force_ms, now, RAESS_CYCLE_MS_FORCE);
    }
    if (due(now, g_next_accel_ms)) {
        send_imu(0);
        next_deadline(&g_next_accel_ms, now, RAESS_CYCLE_MS_IMU_ACCEL);
    }
    if (due(now, g_next_gyro_ms)) {
        send_imu(1);
        next_deadline(&g_next_gyro_ms, now, RAESS_CYCLE_MS_IMU_GYRO);
    }
    if (due(now, g_next_status_ms)) {
        send_fw_status(now);
        next_deadline(&g_next_status_ms, now, RAESS_CYCLE_MS_FW_STATUS);
    }
    if (g_auth_changed == 1u) {
        g_auth_changed = 2u; /* the tick of a verdict carries its CmdAck: AuthStatus follows in the next */
    } else if (g_auth_changed || due(now, g_next_auth_ms)) {
        send_auth_status();
        g_auth_changed = 0;
        next_deadline(&g_next_auth_ms, now, RAESS_CYCLE_MS_AUTH_STATUS);
    }
    hal_mark(HAL_MARK_IDLE);
}

const secoc_t *app_secoc(void)
{
    return &g_sec;
}

uint16_t app_auth_rejects(void)
{
    return g_auth_rejects;
}

const link_t *app_link(void)
{
    return &g_link;
}

const cfg_t *app_cfg(void)
{
    return &g_cfg;
}

const safety_t *app_safety(void)
{
    return &g_safety;
}

const force_guard_t *app_force(void)
{
    return &g_force;
}

const debounce_t *app_pedal(uint8_t right)
{
    return &g_pedal[right ? 1 : 0];
}

const kalman_t *app_kalman(uint8_t axis)
{
    return &g_kf[axis < AXES ? axis : 0];
}

const kalman_params_t *app_kalman_params(void)
{
    return &g_kp;
}

uint8_t app_profile(void)
{
    return g_profile;
}

uint8_t app_mode(void)
{
    return g_mode;
}
