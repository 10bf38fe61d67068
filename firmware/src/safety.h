/* The safety state machine of the firmware (paper 1, Sec. IV and Fig. 6, safety monitoring layer).
 * Pure: the application feeds it force zones, host heartbeats, operator requests and the clock; it
 * answers the state, the latched stop reason and the run permit. No I/O.
 *
 * - A reset starts STOP, latched, reason POWER_ON, permit low.
 * - Latching causes: force zone STOP (FORCE_HIGH), host watchdog (HOST_LOST), StopRequest
 *   (OPERATOR_STOP), or any caller-supplied reason. While latched the first reason is kept.
 * - Only safety_clear() unlatches, and only if ClearReason equals the latched reason, the force zone
 *   is NORMAL and the host heartbeat is fresh. Nothing clears a stop by itself.
 * - Run permit = no stop latched. The SLOW zone keeps the permit (the host slows to V_S).
 *
 * Host watchdog and freshness (protocol/README.md "freshness", in integer ms of the firmware clock):
 * a heartbeat counts only if its E2E receiver state is VALID and its HostUptimeMs advanced. For each
 * one the firmware keeps offset = min(rx_ms - HostUptimeMs) over a sliding window (two buckets of
 * SAFETY_OFFSET_BUCKET_MS, so the window is 1..2 buckets long and follows a host clock that runs
 * slow); the host's clock now is estimated as now - offset, and the age of the newest heartbeat is
 * (now - offset) - HostUptimeMs. Age >= host_timeout_ms is HOST_LOST. A backlog of heartbeats
 * delivered late by a buffering link therefore counts as old, not as fresh. An uptime that jumps back
 * by more than SAFETY_HOST_RESTART_MS is a restarted host: the clock model starts again. */
#ifndef RAESS_SAFETY_H
#define RAESS_SAFETY_H

#include <stdint.h>

#include "force.h"

/* SafetyState.State */
enum { SAFETY_NORMAL = 0, SAFETY_SLOW = 1, SAFETY_STOP = 2 };

/* SafetyState.Reason (DBC value table) */
enum {
    SAFETY_REASON_NONE = 0,
    SAFETY_REASON_POWER_ON = 1,
    SAFETY_REASON_FORCE_HIGH = 2,
    SAFETY_REASON_HOST_LOST = 3,
    SAFETY_REASON_OPERATOR_STOP = 4,
    SAFETY_REASON_SENSOR_FAULT = 5,
    SAFETY_REASON_CONFIG_FAULT = 6,
    SAFETY_REASON_INTERNAL = 7
};

/* Results of safety_clear(): CmdAck.Result values */
enum {
    SAFETY_CLEAR_OK = 0,
    SAFETY_CLEAR_REFUSED_UNSAFE = 6,
    SAFETY_CLEAR_WRONG_REASON = 7,
    SAFETY_CLEAR_NOT_LATCHED = 8
};

/* Why a clear was refused as unsafe (CmdAck.Detail). */
enum { SAFETY_UNSAFE_FORCE = 1, SAFETY_UNSAFE_HOST = 2 };

#define SAFETY_OFFSET_BUCKET_MS 1000u
#define SAFETY_HOST_RESTART_MS 1000

typedef struct {
    uint32_t last_uptime;  /* HostUptimeMs of the newest counted heartbeat */
    uint32_t off_cur;      /* min(rx - uptime) in the current bucket */
    uint32_t off_prev;     /* ... in the previous bucket */
    uint32_t bucket_start; /* firmware ms the current bucket began */
    uint16_t timeout_ms;
    uint8_t seen;          /* a heartbeat has been counted since reset / restart */
} safety_host_t;

typedef struct {
    safety_host_t host;
    uint8_t latched;
    uint8_t reason;
    uint8_t zone;    /* last force zone */
    uint8_t unsafe;  /* SAFETY_UNSAFE_* of the last refused clear (diagnostics) */
} safety_t;

void safety_init(safety_t *s, uint16_t host_timeout_ms);
void safety_set_host_timeout(safety_t *s, uint16_t ms);

/* Latch a stop (keeps an already latched reason). */
void safety_latch(safety_t *s, uint8_t reason);

/* A force sample's zone: STOP latches FORCE_HIGH at once. */
void safety_force(safety_t *s, force_zone_t zone);

/* A HostHeartbeat that passed E2E with status OK; e2e_valid = its receiver state is VALID.
 * Returns 1 if it was counted (valid, advancing, and fresh by the clock model). */
uint8_t safety_heartbeat(safety_t *s, uint32_t now, uint32_t host_uptime_ms, uint8_t e2e_valid);

/* Age (ms, saturated) of the newest counted heartbeat in the host's clock; 0xFFFFFFFF if none. */
uint32_t safety_host_age(const safety_t *s, uint32_t now);
uint8_t safety_host_fresh(const safety_t *s, uint32_t now);

/* The watchdog: call every tick. Latches HOST_LOST when the heartbeat is stale. */
void safety_tick(safety_t *s, uint32_t now);

/* StopClearReq + StopClearAuth verified: returns SAFETY_CLEAR_*. */
uint8_t safety_clear(safety_t *s, uint8_t clear_reason, uint32_t now);

uint8_t safety_state(const safety_t *s);
uint8_t safety_permit(const safety_t *s);

#endif /* RAESS_SAFETY_H */
