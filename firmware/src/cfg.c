#include "cfg.h"

#include "hal_rom.h"

/* Range and default per parameter, indexed by CFG_IDX_*, in program memory (hal_rom.h): a table
 * reads in a few bytes of code where a switch took ~700 bytes of the AVR's flash. */
typedef struct {
    uint8_t id;
    int32_t def;
    int32_t lo;
    int32_t hi;
} cfg_range_t;

static const cfg_range_t CFG_RANGES[CFG_COUNT] HAL_ROM = {
#define CFG_X_ROW(id, NAME, sig, d, l, h) {(id), (int32_t)(d), (int32_t)(l), (int32_t)(h)},
    RAESS_CFG_PARAMS(CFG_X_ROW)
#undef CFG_X_ROW
};

static int cfg_index(uint8_t param_id, int32_t *lo, int32_t *hi)
{
    for (uint8_t i = 0; i < CFG_COUNT; i++) {
        if (hal_rom_u8(&CFG_RANGES[i].id) == param_id) {
            *lo = hal_rom_i32(&CFG_RANGES[i].lo);
            *hi = hal_rom_i32(&CFG_RANGES[i].hi);
            return i;
        }
    }
    return -1;
}

void cfg_init(cfg_t *c)
{
    for (uint8_t i = 0; i < CFG_COUNT; i++) {
        c->value[i] = hal_rom_i32(&CFG_RANGES[i].def);
    }
}

cfg_result_t cfg_check(uint8_t param_id, int32_t value)
{
    int32_t lo;
    int32_t hi;
    if (cfg_index(param_id, &lo, &hi) < 0) {
        return CFG_UNKNOWN_PARAM;
    }
    return (value >= lo && value <= hi) ? CFG_OK : CFG_OUT_OF_RANGE;
}

cfg_result_t cfg_set(cfg_t *c, uint8_t param_id, int32_t value)
{
    int32_t lo;
    int32_t hi;
    const int idx = cfg_index(param_id, &lo, &hi);
    if (idx < 0) {
        return CFG_UNKNOWN_PARAM;
    }
    if (value < lo || value > hi) {
        return CFG_OUT_OF_RANGE;
    }
    c->value[idx] = value;
    return CFG_OK;
}

int32_t cfg_get(const cfg_t *c, uint8_t param_id)
{
    int32_t lo;
    int32_t hi;
    const int idx = cfg_index(param_id, &lo, &hi);
    return idx < 0 ? 0 : c->value[idx];
}

cfg_result_t cfg_apply_payload(cfg_t *c, const uint8_t payload[8], uint8_t *param_id)
{
    /* every multiplexed value is the same signed 32-bit little-endian field at bit 24 (bytes 3..6);
     * the configuration's ranges lie inside the DBC signal ranges (checked by gen_config_header.py),
     * so one range check covers both */
    const uint32_t raw = (uint32_t)payload[3] | ((uint32_t)payload[4] << 8) |
                         ((uint32_t)payload[5] << 16) | ((uint32_t)payload[6] << 24);
    *param_id = payload[2];
    return cfg_set(c, payload[2], (int32_t)raw);
}

uint8_t cfg_defaults_valid(void)
{
#define CFG_X_VALID(id, NAME, sig, d, l, h)                                                    \
    if ((d) < (l) || (d) > (h)) {                                                              \
        return 0;                                                                              \
    }
    RAESS_CFG_PARAMS(CFG_X_VALID)
#undef CFG_X_VALID
    return 1;
}
