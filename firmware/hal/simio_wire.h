/* The sim-I/O wire format (protocol/sim-io.md), shared by both firmware ends of the channel: the native
 * HAL (hal/native) and the simavr board runner (sim/avr_board). The world's end is raess_sim/simio.py. */
#ifndef RAESS_SIMIO_WIRE_H
#define RAESS_SIMIO_WIRE_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

enum {
    SIMIO_VERSION = 1,
    SIMIO_HELLO = 0x01,
    SIMIO_INPUTS = 0x10,
    SIMIO_STEP = 0x11,
    SIMIO_OUTPUTS = 0x20,
    SIMIO_STEP_DONE = 0x21
};

enum { SIMIO_SHORT_LEN = 8, SIMIO_INPUTS_LEN = 38, SIMIO_IMU_REGS = 14, SIMIO_ADC_CHANNELS = 6 };

/* One INPUTS image: ADC counts A0..A5, digital pin levels (bit n = Dn), MPU-6050 registers 0x3B..0x48. */
typedef struct {
    uint16_t adc[SIMIO_ADC_CHANNELS];
    uint16_t din;
    uint8_t imu[SIMIO_IMU_REGS];
} simio_inputs_t;

static inline void simio_put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}

static inline void simio_put_u32(uint8_t *p, uint32_t v)
{
    for (int i = 0; i < 4; i++) {
        p[i] = (uint8_t)(v >> (8 * i));
    }
}

static inline uint16_t simio_get_u16(const uint8_t *p)
{
    return (uint16_t)(p[0] | (p[1] << 8));
}

static inline uint32_t simio_get_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

/* OUTPUTS or STEP_DONE: u16 digital_out, u32 fw_tick_ms. */
static inline void simio_pack_outputs(uint8_t pkt[SIMIO_SHORT_LEN], uint8_t type, uint16_t dout, uint32_t ms)
{
    pkt[0] = type;
    pkt[1] = SIMIO_VERSION;
    simio_put_u16(pkt + 2, dout);
    simio_put_u32(pkt + 4, ms);
}

/* HELLO: u8 target (0 native, 1 avr), u8 flags (bit0 lockstep), u32 fw_tick_ms. */
static inline void simio_pack_hello(uint8_t pkt[SIMIO_SHORT_LEN], uint8_t target, bool lockstep, uint32_t ms)
{
    pkt[0] = SIMIO_HELLO;
    pkt[1] = SIMIO_VERSION;
    pkt[2] = target;
    pkt[3] = lockstep ? 1u : 0u;
    simio_put_u32(pkt + 4, ms);
}

/* A packet from the world: SIMIO_INPUTS (fills *in), SIMIO_STEP (fills *until_ms), or 0 when its length,
 * version or type is wrong (the caller drops and counts it). */
static inline int simio_parse(const uint8_t *pkt, size_t n, simio_inputs_t *in, uint32_t *until_ms)
{
    if (n < 2 || pkt[1] != SIMIO_VERSION) {
        return 0;
    }
    if (pkt[0] == SIMIO_INPUTS && n == SIMIO_INPUTS_LEN) {
        for (int i = 0; i < SIMIO_ADC_CHANNELS; i++) {
            in->adc[i] = simio_get_u16(pkt + 8 + 2 * i);
        }
        in->din = simio_get_u16(pkt + 20);
        memcpy(in->imu, pkt + 22, SIMIO_IMU_REGS);
        return SIMIO_INPUTS;
    }
    if (pkt[0] == SIMIO_STEP && n == SIMIO_SHORT_LEN) {
        *until_ms = simio_get_u32(pkt + 4);
        return SIMIO_STEP;
    }
    return 0;
}

#endif /* RAESS_SIMIO_WIRE_H */
