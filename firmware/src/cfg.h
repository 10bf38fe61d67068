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

/* Apply a ConfigCmd payload (8 bytes, E2E already checked): the value of the ParamId in byte 2, from
 * the multiplexed field at bytes 3..6, checked against the configuration's range (which lies within
 * the DBC signal's). *param_id = the raw ParamId. */
cfg_result_t cfg_apply_payload(cfg_t *c, const uint8_t payload[8], uint8_t *param_id);

/* 1 if every compiled-in default lies in its range (a bad generated header is a config fault). */
uint8_t cfg_defaults_valid(void);

#endif /* RAESS_CFG_H */
