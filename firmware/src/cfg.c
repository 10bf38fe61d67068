#include "cfg.h"

/* Ranges live in code (a switch), not in a const table: on the AVR a table would be copied to RAM. */
static int cfg_index(uint8_t param_id, int32_t *lo, int32_t *hi, int32_t *def)
{
    switch (param_id) {
#define CFG_X_CASE(id, NAME, sig, d, l, h)                                                     \
    case id:                                                                                   \
        *lo = (int32_t)(l);                                                                    \
        *hi = (int32_t)(h);                                                                    \
        *def = (int32_t)(d);                                                                   \
        return CFG_IDX_##NAME;
        RAESS_CFG_PARAMS(CFG_X_CASE)
#undef CFG_X_CASE
    default:
        return -1;
    }
}

void cfg_init(cfg_t *c)
{
#define CFG_X_DEF(id, NAME, sig, d, l, h) c->value[CFG_IDX_##NAME] = (int32_t)(d);
    RAESS_CFG_PARAMS(CFG_X_DEF)
#undef CFG_X_DEF
}

cfg_result_t cfg_check(uint8_t param_id, int32_t value)
{
    int32_t lo;
    int32_t hi;
    int32_t def;
    if (cfg_index(param_id, &lo, &hi, &def) < 0) {
        return CFG_UNKNOWN_PARAM;
    }
    return (value >= lo && value <= hi) ? CFG_OK : CFG_OUT_OF_RANGE;
}

cfg_result_t cfg_set(cfg_t *c, uint8_t param_id, int32_t value)
{
    int32_t lo;
    int32_t hi;
    int32_t def;
    const int idx = cfg_index(param_id, &lo, &hi, &def);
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
    int32_t def;
    const int idx = cfg_index(param_id, &lo, &hi, &def);
    return idx < 0 ? 0 : c->value[idx];
}

cfg_result_t cfg_apply_cmd(cfg_t *c, const struct raess_config_cmd_t *cmd)
{
    int32_t value;
    switch (cmd->param_id) {
#define CFG_X_CMD(id, NAME, sig, d, l, h)                                                      \
    case id:                                                                                   \
        value = cmd->sig;                                                                      \
        if (!raess_config_cmd_##sig##_is_in_range(value)) {                                    \
            return CFG_OUT_OF_RANGE;                                                           \
        }                                                                                      \
        break;
        RAESS_CFG_PARAMS(CFG_X_CMD)
#undef CFG_X_CMD
    default:
        return CFG_UNKNOWN_PARAM;
    }
    return cfg_set(c, cmd->param_id, value);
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
