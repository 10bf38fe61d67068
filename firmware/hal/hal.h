/* The hardware abstraction: everything the application may touch of the machine it runs on.
 * One implementation per target (hal/native: a Linux process, hal/avr: ATmega328P). The application
 * (src/) includes only this header, never a target header, so the same code runs on both. */
#ifndef RAESS_HAL_H
#define RAESS_HAL_H

#include <stdbool.h>
#include <stdint.h>

/* A classic CAN frame, transport independent (SLCAN line or SocketCAN). */
typedef struct {
    uint32_t id;     /* 11- or 29-bit identifier */
    uint8_t len;     /* 0..8 */
    uint8_t ext;     /* 1 = 29-bit identifier */
    uint8_t data[8];
} hal_frame_t;

/* Arduino UNO pin numbers: D0..D13 = 0..13, A0..A5 = 14..19. */
enum {
    HAL_PIN_PEDAL_LEFT = 2,
    HAL_PIN_PEDAL_RIGHT = 3,
    HAL_PIN_RUN_PERMIT = 7,
    HAL_PIN_LED = 13
};

enum { HAL_INPUT = 0, HAL_INPUT_PULLUP = 1, HAL_OUTPUT = 2 };

/* Fault bits the HAL reports, same positions as FwStatus.FaultFlags. */
#define HAL_FAULT_SIMIO (1u << 2)
#define HAL_FAULT_NV (1u << 6) /* a non-volatile write failed */


/* Milliseconds since reset; wraps after ~49 days (compare by unsigned subtraction). */
uint32_t hal_millis(void);

/* 10-bit ADC reading of analog channel 0..5 (A0..A5). */
uint16_t hal_adc_read(uint8_t ch);

void hal_pin_mode(uint8_t pin, uint8_t mode);
uint8_t hal_pin_read(uint8_t pin);
void hal_pin_write(uint8_t pin, uint8_t level);

/* I2C register access (7-bit address). Return 0 on success, -1 on NACK/timeout. */
int hal_i2c_read(uint8_t addr, uint8_t reg, uint8_t *buf, uint8_t n);
int hal_i2c_write(uint8_t addr, uint8_t reg, const uint8_t *buf, uint8_t n);

/* Serial link (the SLCAN byte stream). Never blocks.
 * read: up to max bytes received so far, returns the count (0 if none).
 * write: queues all n bytes or none (false: the link is congested, the caller drops the frame), so a
 * slow or absent reader can never stall the loop nor receive half a line. */
uint16_t hal_serial_read(uint8_t *buf, uint16_t max);
bool hal_serial_write(const uint8_t *buf, uint16_t n);

/* CAN controller, where the target has one (the UNO has none: read gives false, write drops).
 * read: true and *f filled if a frame was waiting. write: false if dropped. */
bool hal_can_read(hal_frame_t *f);
bool hal_can_write(const hal_frame_t *f);

/* Non-volatile bytes (AVR: the EEPROM; native: the file given by --nv, else RAM only, with a warning).
 * write starts programming one byte and returns at once (an EEPROM byte takes ~3.4 ms); call it only
 * when hal_nv_ready(), which is false while a byte is programming. The application keeps its
 * authentication freshness bound here (secoc.h), so it survives a reset. */
#define HAL_NV_SIZE 64u
uint8_t hal_nv_read(uint16_t addr);
void hal_nv_write(uint16_t addr, uint8_t value);
bool hal_nv_ready(void);

/* Timing marker for cycle measurements (simavr: a GPIOR0 write the board runner watches; native: a
 * no-op). The application marks what it is doing; HAL_MARK_IDLE when it goes back to waiting. */
enum { HAL_MARK_IDLE = 0, HAL_MARK_TICK = 1, HAL_MARK_FILTER = 2, HAL_MARK_IMU_READ = 3, HAL_MARK_MAC = 4 };
void hal_mark(uint8_t m);

/* HAL_FAULT_* bits seen since reset. */
uint8_t hal_faults(void);

#endif /* RAESS_HAL_H */
