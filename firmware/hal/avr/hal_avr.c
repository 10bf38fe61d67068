/* AVR HAL: Arduino UNO (ATmega328P, 16 MHz). Serial link = USART0 at 500000 baud (U2X, 0 % error),
 * interrupt driven with ring buffers; clock = Timer0 at 1 kHz; ADC, GPIO, polled TWI master.
 * The UNO has no CAN controller: the CAN calls are empty. */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <string.h>

#include "app.h"
#include "hal.h"
#include "raess_config.h"

#define UBRR_VALUE ((F_CPU / (8UL * RAESS_CFG_SERIAL_BAUD)) - 1UL)

/* ---- clock ---------------------------------------------------------------------------------- */

static volatile uint32_t g_ms;

ISR(TIMER0_COMPA_vect)
{
    g_ms++;
}

uint32_t hal_millis(void)
{
    uint8_t sreg = SREG;
    cli(); /* a 32-bit read is not atomic on an 8-bit core */
    const uint32_t ms = g_ms;
    SREG = sreg;
    return ms;
}

static void clock_init(void)
{
    TCCR0A = (1 << WGM01);             /* CTC */
    TCCR0B = (1 << CS01) | (1 << CS00); /* /64: 250 kHz */
    OCR0A = (uint8_t)(F_CPU / 64UL / RAESS_CFG_TICK_HZ - 1UL);
    TIMSK0 = (1 << OCIE0A);
}

/* ---- serial --------------------------------------------------------------------------------- */

/* Sizes are powers of two (cheap wrap). TX holds a few frames: one line is at most 27 bytes and the
 * UART drains ~50 bytes per ms. RX absorbs a burst of host frames between two loop() runs. */
#define RX_SIZE 128u
#define TX_SIZE 128u
static volatile uint8_t g_rx[RX_SIZE];
static volatile uint8_t g_rx_head;
static volatile uint8_t g_rx_tail;
static volatile uint8_t g_tx[TX_SIZE];
static volatile uint8_t g_tx_head;
static volatile uint8_t g_tx_tail;
static volatile uint8_t g_rx_overrun;

ISR(USART_RX_vect)
{
    const uint8_t b = UDR0;
    const uint8_t next = (uint8_t)((g_rx_head + 1u) & (RX_SIZE - 1u));
    if (next == g_rx_tail) {
        g_rx_overrun = 1; /* the line in progress is garbled; SLCAN parsing rejects it */
        return;
    }
    g_rx[g_rx_head] = b;
    g_rx_head = next;
}

ISR(USART_UDRE_vect)
{
    if (g_tx_tail == g_tx_head) {
        UCSR0B &= (uint8_t)~(1 << UDRIE0);
        return;
    }
    UDR0 = g_tx[g_tx_tail];
    g_tx_tail = (uint8_t)((g_tx_tail + 1u) & (TX_SIZE - 1u));
}

static void uart_init(void)
{
    UCSR0A = (1 << U2X0); /* U2X before UBRR0L: the baud rate is latched on the UBRR0L write */
    UBRR0H = (uint8_t)(UBRR_VALUE >> 8);
    UBRR0L = (uint8_t)UBRR_VALUE;
    UCSR0C = (1 << UCSZ01) | (1 << UCSZ00); /* 8N1 */
    UCSR0B = (1 << RXEN0) | (1 << TXEN0) | (1 << RXCIE0);
}

uint16_t hal_serial_read(uint8_t *buf, uint16_t max)
{
    uint16_t n = 0;
    while (n < max && g_rx_tail != g_rx_head) {
        buf[n++] = g_rx[g_rx_tail];
        g_rx_tail = (uint8_t)((g_rx_tail + 1u) & (RX_SIZE - 1u));
    }
    return n;
}

bool hal_serial_write(const uint8_t *buf, uint16_t n)
{
    const uint8_t used = (uint8_t)((g_tx_head - g_tx_tail) & (TX_SIZE - 1u));
    if (n > (uint16_t)(TX_SIZE - 1u - used)) {
        return false; /* whole line or nothing */
    }
    for (uint16_t i = 0; i < n; i++) {
        g_tx[g_tx_head] = buf[i];
        g_tx_head = (uint8_t)((g_tx_head + 1u) & (TX_SIZE - 1u));
    }
    UCSR0B |= (1 << UDRIE0);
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

/* ---- GPIO (UNO numbering: D0-7 PORTD, D8-13 PORTB, A0-5 = 14-19 PORTC) ---------------------- */

static volatile uint8_t *port_of(uint8_t pin, uint8_t *bit, volatile uint8_t **ddr, volatile uint8_t **in)
{
    if (pin < 8) {
        *bit = (uint8_t)(1u << pin);
        *ddr = &DDRD;
        *in = &PIND;
        return &PORTD;
    }
    if (pin < 14) {
        *bit = (uint8_t)(1u << (pin - 8));
        *ddr = &DDRB;
        *in = &PINB;
        return &PORTB;
    }
    if (pin < 20) {
        *bit = (uint8_t)(1u << (pin - 14));
        *ddr = &DDRC;
        *in = &PINC;
        return &PORTC;
    }
    return 0;
}

void hal_pin_mode(uint8_t pin, uint8_t mode)
{
    uint8_t bit;
    volatile uint8_t *ddr;
    volatile uint8_t *in;
    volatile uint8_t *port = port_of(pin, &bit, &ddr, &in);
    if (!port) {
        return;
    }
    if (mode == HAL_OUTPUT) {
        *ddr |= bit;
    } else {
        *ddr &= (uint8_t)~bit;
        if (mode == HAL_INPUT_PULLUP) {
            *port |= bit;
        } else {
            *port &= (uint8_t)~bit;
        }
    }
}

uint8_t hal_pin_read(uint8_t pin)
{
    uint8_t bit;
    volatile uint8_t *ddr;
    volatile uint8_t *in;
    volatile uint8_t *port = port_of(pin, &bit, &ddr, &in);
    return (port && (*in & bit)) ? 1u : 0u;
}

void hal_pin_write(uint8_t pin, uint8_t level)
{
    uint8_t bit;
    volatile uint8_t *ddr;
    volatile uint8_t *in;
    volatile uint8_t *port = port_of(pin, &bit, &ddr, &in);
    if (!port) {
        return;
    }
    if (level) {
        *port |= bit;
    } else {
        *port &= (uint8_t)~bit;
    }
}

/* ---- ADC ------------------------------------------------------------------------------------ */

uint16_t hal_adc_read(uint8_t ch)
{
    if (ch > 5) {
        return 0;
    }
    ADMUX = (uint8_t)((1 << REFS0) | ch); /* AVCC reference */
    ADCSRA |= (1 << ADSC);
    while (ADCSRA & (1 << ADSC)) {
        /* ~104 us at 125 kHz ADC clock */
    }
    return ADC; /* reads ADCL then ADCH */
}

/* ---- TWI master (polled, 100 kHz; every wait is bounded so a dead bus cannot hang the loop) ---- */

#define TWI_SPIN 2000u

static int twi_wait(void)
{
    for (uint16_t i = 0; i < TWI_SPIN; i++) {
        if (TWCR & (1 << TWINT)) {
            return 0;
        }
    }
    return -1;
}

static int twi_cmd(uint8_t cr)
{
    TWCR = (uint8_t)(cr | (1 << TWINT) | (1 << TWEN));
    return twi_wait();
}

static void twi_stop(void)
{
    TWCR = (1 << TWINT) | (1 << TWEN) | (1 << TWSTO);
}

static int twi_start_addr(uint8_t sla)
{
    if (twi_cmd(1 << TWSTA) != 0) {
        return -1;
    }
    TWDR = sla;
    if (twi_cmd(0) != 0) {
        return -1;
    }
    const uint8_t st = TWSR & 0xF8u;
    return (st == 0x18u || st == 0x40u) ? 0 : -1; /* SLA+W / SLA+R acked */
}

int hal_i2c_read(uint8_t addr, uint8_t reg, uint8_t *buf, uint8_t n)
{
    int rc = -1;
    if (twi_start_addr((uint8_t)(addr << 1)) == 0) {
        TWDR = reg;
        if (twi_cmd(0) == 0 && twi_start_addr((uint8_t)((addr << 1) | 1u)) == 0) {
            rc = 0;
            for (uint8_t i = 0; i < n && rc == 0; i++) {
                rc = twi_cmd(i + 1u < n ? (uint8_t)(1 << TWEA) : 0u); /* NACK the last byte */
                buf[i] = TWDR;
            }
        }
    }
    twi_stop();
    return rc;
}

int hal_i2c_write(uint8_t addr, uint8_t reg, const uint8_t *buf, uint8_t n)
{
    int rc = -1;
    if (twi_start_addr((uint8_t)(addr << 1)) == 0) {
        TWDR = reg;
        rc = twi_cmd(0);
        for (uint8_t i = 0; i < n && rc == 0; i++) {
            TWDR = buf[i];
            rc = twi_cmd(0);
        }
    }
    twi_stop();
    return rc;
}

void hal_mark(uint8_t m)
{
    GPIOR0 = m; /* the simavr board runner times the application by these writes */
}

uint8_t hal_faults(void)
{
    return 0;
}

/* ---- main ----------------------------------------------------------------------------------- */

int main(void)
{
    /* run permit low before anything else: the pin must never float high during boot */
    DDRD |= (1 << PD7);
    PORTD &= (uint8_t) ~(1 << PD7);
    clock_init();
    uart_init();
    ADCSRA = (1 << ADEN) | (1 << ADPS2) | (1 << ADPS1) | (1 << ADPS0); /* /128: 125 kHz */
    TWSR = 0;
    TWBR = (uint8_t)((F_CPU / 100000UL - 16UL) / 2UL);
    sei();
    setup();
    uint32_t last = hal_millis() - 1u;
    for (;;) {
        const uint32_t now = hal_millis();
        if (now != last) {
            last = now;
            loop(); /* once per 1 ms tick, as natively */
        }
        set_sleep_mode(SLEEP_MODE_IDLE);
        sleep_mode(); /* until the next interrupt (timer tick or UART) */
    }
}
