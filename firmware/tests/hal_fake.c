#include "hal_fake.h"

#include <string.h>

static uint32_t g_ms;
static uint32_t g_ms_per_read; /* the clock runs on while a read returns data (a slow link_poll) */
static uint8_t g_rx[4096];
static size_t g_rx_len;
static size_t g_rx_pos;
static char g_tx[16384];
static size_t g_tx_len;
static int g_blocked;
static uint16_t g_pins = 0xFFFFu; /* output levels */
static uint16_t g_in = 0xFFFFu;   /* input levels */
static uint16_t g_out_mask;
static uint16_t g_adc[6];
static uint8_t g_imu_data[14];
static uint8_t g_imu_regs[128];
static int g_imu_absent;
static unsigned g_marks[8];
static uint8_t g_nv[HAL_NV_SIZE];
static int g_nv_init;
static unsigned g_nv_busy;   /* hal_nv_ready() false for this many more calls after each write */
static unsigned g_nv_busy_left;
static unsigned g_nv_writes;

void fake_reset(void)
{
    g_ms = 0;
    g_ms_per_read = 0;
    g_rx_len = g_rx_pos = 0;
    g_tx_len = 0;
    g_tx[0] = 0;
    g_blocked = 0;
    g_pins = 0xFFFFu;
    g_in = 0xFFFFu;
    g_out_mask = 0;
    for (int i = 0; i < 6; i++) {
        g_adc[i] = 512;
    }
    memset(g_imu_data, 0, sizeof(g_imu_data));
    memset(g_imu_regs, 0, sizeof(g_imu_regs));
    memset(g_marks, 0, sizeof(g_marks));
    g_imu_absent = 0;
    if (!g_nv_init) {
        fake_nv_erase(); /* the EEPROM keeps its contents across fake_reset, as across a real reset */
    }
    g_nv_busy = g_nv_busy_left = 0;
}

void fake_nv_erase(void)
{
    memset(g_nv, 0xFF, sizeof(g_nv));
    g_nv_init = 1;
    g_nv_writes = 0;
}

uint8_t *fake_nv(void)
{
    return g_nv;
}

void fake_nv_set_busy(unsigned calls)
{
    g_nv_busy = calls;
}

unsigned fake_nv_writes(void)
{
    return g_nv_writes;
}

uint8_t hal_nv_read(uint16_t addr)
{
    return addr < HAL_NV_SIZE ? g_nv[addr] : 0xFFu;
}

void hal_nv_write(uint16_t addr, uint8_t value)
{
    if (addr < HAL_NV_SIZE) {
        g_nv[addr] = value;
    }
    g_nv_writes++;
    g_nv_busy_left = g_nv_busy;
}

bool hal_nv_ready(void)
{
    if (g_nv_busy_left) {
        g_nv_busy_left--;
        return false;
    }
    return true;
}

void fake_set_adc(uint8_t ch, uint16_t counts)
{
    if (ch < 6) {
        g_adc[ch] = counts;
    }
}

void fake_set_input(uint8_t pin, uint8_t level)
{
    if (pin < 16) {
        g_in = level ? (uint16_t)(g_in | (1u << pin)) : (uint16_t)(g_in & ~(1u << pin));
    }
}

void fake_set_imu(const uint8_t regs[14])
{
    memcpy(g_imu_data, regs, sizeof(g_imu_data));
}

void fake_imu_absent(int absent)
{
    g_imu_absent = absent;
}

uint8_t fake_imu_reg(uint8_t reg)
{
    return g_imu_regs[reg & 0x7Fu];
}

unsigned fake_marks(uint8_t m)
{
    return m < 8 ? g_marks[m] : 0;
}

void hal_mark(uint8_t m)
{
    if (m < 8) {
        g_marks[m]++;
    }
}

void fake_set_millis(uint32_t ms)
{
    g_ms = ms;
}

void fake_millis_per_read(uint32_t ms)
{
    g_ms_per_read = ms;
}

void fake_rx(const void *buf, size_t n)
{
    if (g_rx_pos == g_rx_len) {
        g_rx_pos = g_rx_len = 0;
    }
    if (n > sizeof(g_rx) - g_rx_len) {
        n = sizeof(g_rx) - g_rx_len;
    }
    memcpy(g_rx + g_rx_len, buf, n);
    g_rx_len += n;
}

const char *fake_tx(void)
{
    return g_tx;
}

size_t fake_tx_len(void)
{
    return g_tx_len;
}

void fake_tx_clear(void)
{
    g_tx_len = 0;
    g_tx[0] = 0;
}

void fake_tx_block(int blocked)
{
    g_blocked = blocked;
}

uint8_t fake_pin(uint8_t pin)
{
    return (uint8_t)((g_pins >> pin) & 1u);
}

uint32_t hal_millis(void)
{
    return g_ms;
}

uint16_t hal_adc_read(uint8_t ch)
{
    return ch < 6 ? g_adc[ch] : 0;
}

void hal_pin_mode(uint8_t pin, uint8_t mode)
{
    if (pin < 16) {
        g_out_mask = mode == HAL_OUTPUT ? (uint16_t)(g_out_mask | (1u << pin))
                                        : (uint16_t)(g_out_mask & ~(1u << pin));
    }
}

uint8_t hal_pin_read(uint8_t pin)
{
    if (pin >= 16) {
        return 0;
    }
    return (g_out_mask & (1u << pin)) ? fake_pin(pin) : (uint8_t)((g_in >> pin) & 1u);
}

void hal_pin_write(uint8_t pin, uint8_t level)
{
    if (pin < 16) {
        g_pins = level ? (uint16_t)(g_pins | (1u << pin)) : (uint16_t)(g_pins & ~(1u << pin));
    }
}

int hal_i2c_read(uint8_t addr, uint8_t reg, uint8_t *buf, uint8_t n)
{
    if (addr != 0x68u || g_imu_absent) {
        return -1;
    }
    for (uint8_t i = 0; i < n; i++) {
        const unsigned r = ((unsigned)reg + i) & 0x7Fu;
        buf[i] = (r >= 0x3Bu && r <= 0x48u) ? g_imu_data[r - 0x3Bu] : r == 0x75u ? 0x68u : g_imu_regs[r];
    }
    return 0;
}

int hal_i2c_write(uint8_t addr, uint8_t reg, const uint8_t *buf, uint8_t n)
{
    if (addr != 0x68u || g_imu_absent) {
        return -1;
    }
    for (uint8_t i = 0; i < n; i++) {
        g_imu_regs[((unsigned)reg + i) & 0x7Fu] = buf[i];
    }
    return 0;
}

uint16_t hal_serial_read(uint8_t *buf, uint16_t max)
{
    size_t n = g_rx_len - g_rx_pos;
    if (n > max) {
        n = max;
    }
    memcpy(buf, g_rx + g_rx_pos, n);
    g_rx_pos += n;
    if (n) {
        g_ms += g_ms_per_read;
    }
    return (uint16_t)n;
}

bool hal_serial_write(const uint8_t *buf, uint16_t n)
{
    if (g_blocked) {
        return false;
    }
    if (g_tx_len + n + 1 > sizeof(g_tx)) {
        g_tx_len = 0; /* tests look at recent output only; keep memory bounded */
    }
    memcpy(g_tx + g_tx_len, buf, n);
    g_tx_len += n;
    g_tx[g_tx_len] = 0;
    return true;
}

bool hal_can_read(hal_frame_t *f)
{
    (void)f;
    return false;
}

bool hal_can_write(const hal_frame_t *f)
{
    (void)f;
    return false;
}

uint8_t hal_faults(void)
{
    return 0;
}
