/* Internals shared by the native HAL's files (not part of the HAL API). */
#ifndef RAESS_HAL_NATIVE_H
#define RAESS_HAL_NATIVE_H

#include <stdbool.h>
#include <stdint.h>

/* Each returns 0 on success, or prints why and returns -1. */
int native_pty_open(const char *link_path);
int native_can_open(const char *iface);
int native_simio_open(const char *path, bool lockstep);
/* The non-volatile store (hal_nv_*) in a file of HAL_NV_SIZE bytes, created blank (0xFF) if absent. */
int native_nv_open(const char *path);

void native_clock_start(bool lockstep);
void native_clock_set(uint32_t ms); /* lockstep only */

/* Per-tick housekeeping: flush queued serial output, refresh sim-I/O outputs. */
void native_service(void);

/* Handle received sim-I/O packets. Blocks up to timeout_ms (0: poll) for the first one.
 * Returns the until_ms of a STEP in *step (and true) if one arrived; stops at a STEP. */
bool native_simio_poll(int timeout_ms, uint32_t *step);
bool native_simio_connected(void);
bool native_simio_closed(void); /* the world went away */
void native_simio_step_done(void);

void native_close(void);

#endif /* RAESS_HAL_NATIVE_H */
