/* Runtime firmware parameters (ConfigCmd ParamId): defaults and ranges from raess_config.h (generated
 * from config/raess.toml), values in DBC raw units. */
#ifndef RAESS_CFG_H
#define RAESS_CFG_H

#include <stdint.h>

#include "raess.h"
#include "raess_config.h"

/* Values equal CmdAck.Result, so a result can be acked as it is. */
typedef enum {
    CFG_OK = RAESS_CMD_ACK_RESULT_OK_CHOICE,
    CFG_UNKNOWN_PARAM = RAESS_CMD_ACK_RESULT_UNKNOWN_PARAM_CHOICE,
    CFG_OUT_OF_RANGE = RAESS_CMD_ACK_RESULT_OUT_OF_RANGE_CHOICE
} cfg_result_t;

#define CFG_X_IDX(id, NAME, sig, def, lo, hi) CFG_IDX_##NAME,
enum { RAESS_CFG_PARAMS(CFG_X_IDX) CFG_COUNT };
#undef CFG_X_IDX

typedef struct {
    int32_t value[CFG_COUNT];
} cfg_t;

void cfg_init(cfg_t *c); /* all defaults */

/* Is value acceptable for param_id? */
cfg_result_t cfg_check(uint8_t param_id, int32_t value);

/* Check and, only if OK, apply. */
cfg_result_t cfg_set(cfg_t *c, uint8_t param_id, int32_t value);

/* Current value; 0 for an unknown id. */
int32_t cfg_get(const cfg_t *c, uint8_t param_id);

/* Apply an unpacked ConfigCmd: the multiplexed signal selected by ParamId, checked against the
 * DBC signal range (cantools *_is_in_range) and the configuration's range. */
cfg_result_t cfg_apply_cmd(cfg_t *c, const struct raess_config_cmd_t *cmd);

/* 1 if every compiled-in default lies in its range (a bad generated header is a config fault). */
uint8_t cfg_defaults_valid(void);

#endif /* RAESS_CFG_H */
