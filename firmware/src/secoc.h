/* Authenticated commands, AUTOSAR SecOC style (protocol/README.md "Authenticated commands").
 *
 * MAC: SipHash-2-4 (Aumasson & Bernstein 2012) with a 128-bit per-device key, truncated to its low 32
 * bits, over DataID (2 bytes LE) || the data frame's 8 payload bytes || the full 32-bit freshness
 * value (LE): 14 bytes. Why SipHash and not AES-CMAC: it is a PRF made for short messages, needs no
 * S-box (no 256-byte table in the UNO's flash, no data-dependent table lookups), and runs in a few
 * hundred bytes of code here (measured in `make bench`, avr).
 *
 * Freshness: a 32-bit counter; the auth frame carries its low 16 bits, the receiver rebuilds the full
 * value next to the last one it accepted (the "floor"). A value is accepted only above the floor and
 * at most up to the "reserved" bound, which is persisted in non-volatile memory before it is used:
 * after a reset the floor restarts at the persisted bound, so no command accepted before the reset can
 * be replayed after it. Pure: no I/O, no clock; the application does the NV writes. */
#ifndef RAESS_SECOC_H
#define RAESS_SECOC_H

#include <stdint.h>

#define SECOC_KEY_LEN 16u
#define SECOC_WINDOW 64u         /* freshness values reserved in NV ahead of use */
#define SECOC_NV_SLOT_LEN 5u     /* u32 LE + CRC-8 */
#define SECOC_MSG_LEN 14u        /* DataID(2) + payload(8) + freshness(4) */

typedef enum {
    SECOC_OK = 0,
    SECOC_AUTH_FAILED, /* wrong MAC: forged, wrong key, corrupted */
    SECOC_REPLAYED,    /* a valid MAC at or below the floor: seen before */
    SECOC_AHEAD        /* a valid MAC beyond the reserved bound: retry once the bound is persisted */
} secoc_result_t;

typedef struct {
    uint32_t floor;    /* the last accepted freshness value */
    uint32_t reserved; /* persisted: no accepted value exceeds it */
    uint32_t want;     /* a bound the NV store should hold (0: none asked for) */
} secoc_t;

/* SipHash-2-4 of msg (len < 256) under key; out = the 64-bit result, little endian. */
void siphash24(const uint8_t key[SECOC_KEY_LEN], const uint8_t *msg, uint8_t len, uint8_t out[8]);

/* The truncated MAC of one command (low 32 bits of SipHash-2-4, read little endian). */
uint32_t secoc_mac(const uint8_t key[SECOC_KEY_LEN], uint16_t data_id, const uint8_t payload[8],
                   uint32_t freshness);

/* The MAC of one command computed a half SipRound at a time, so that no 1 ms tick carries all eight
 * (on the AVR the whole MAC takes longer than a tick; the force guard must run in every tick). */
typedef struct {
    uint8_t v[4][8];            /* SipHash state, little-endian words */
    uint8_t m[SECOC_MSG_LEN];   /* DataID || payload || freshness */
    uint8_t round;              /* 0..SECOC_JOB_STEPS: half SipRounds done */
} secoc_job_t;

#define SECOC_JOB_STEPS 16u /* 8 SipRounds (2 per block, 4 to finalise), in halves */

void secoc_job_start(secoc_job_t *j, const uint8_t key[SECOC_KEY_LEN], uint16_t data_id,
                     const uint8_t payload[8], uint32_t freshness);
/* Run up to n more half SipRounds; returns 1 once all are done. */
uint8_t secoc_job_run(secoc_job_t *j, uint8_t n);
uint32_t secoc_job_mac(const secoc_job_t *j);

/* Start from the value the NV store held (0 for a blank device). */
void secoc_init(secoc_t *s, uint32_t persisted);

/* The full freshness value a received low half stands for (nearest the floor); *newer = 1 if it lies
 * above the floor. */
uint32_t secoc_freshness(const secoc_t *s, uint16_t freshness_low, uint8_t *newer);

/* The verdict once the MAC over that value has been compared; on SECOC_OK the floor moves to it. */
secoc_result_t secoc_decide(secoc_t *s, uint32_t freshness, uint8_t newer, uint8_t mac_ok);

/* Both in one call (tests, host-side tools): verify one command. */
secoc_result_t secoc_verify(secoc_t *s, const uint8_t key[SECOC_KEY_LEN], uint16_t data_id,
                            const uint8_t payload[8], uint16_t freshness_low, uint32_t mac);

/* The bound the NV store should be given now, 0 if it holds enough. After the value is durably
 * written, call secoc_persisted(s, value). */
uint32_t secoc_reserve_wanted(const secoc_t *s);
void secoc_persisted(secoc_t *s, uint32_t value);

/* One NV slot: the value LE and a CRC-8 over it (a torn write reads as invalid). decode: 1 if valid. */
void secoc_nv_encode(uint32_t value, uint8_t out[SECOC_NV_SLOT_LEN]);
uint8_t secoc_nv_decode(const uint8_t in[SECOC_NV_SLOT_LEN], uint32_t *value);

#endif /* RAESS_SECOC_H */
