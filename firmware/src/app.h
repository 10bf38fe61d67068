/* The application, Arduino style: the target's main calls setup() once, then loop() forever
 * (natively once per 1 ms tick; on the AVR whenever an interrupt wakes it). */
#ifndef RAESS_APP_H
#define RAESS_APP_H

#include <stdint.h>

#include "cfg.h"
#include "link.h"

/* A ConfigCmd acts only if its ConfigAuth arrives within this time. */
#define APP_AUTH_TIMEOUT_MS 50u

/* FwStatus.FaultFlags bits (DBC comment). */
#define APP_FAULT_CONFIG (1u << 3)
#define APP_FAULT_E2E (1u << 4)
#define APP_FAULT_AUTH (1u << 5)

void setup(void);
void loop(void);

/* Read-only views for tests. */
const link_t *app_link(void);
const cfg_t *app_cfg(void);
uint8_t app_fault_flags(void);

#endif /* RAESS_APP_H */
