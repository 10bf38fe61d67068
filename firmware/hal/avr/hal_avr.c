/* AVR HAL: Arduino UNO (ATmega328P, 16 MHz).
 * - clock: Timer0 CTC at 1 kHz (millis, rollover-safe by unsigned subtraction in the app);
 * - serial link: USART0 at 500000 baud (U2X, 0 % error), interrupt driven RX/TX rings, never blocks;
 * - ADC A0..A5: AVCC reference, prescaler 32 (500 kHz ADC clock, 26 us per conversion); the force
 *   channels A0..A2 are converted interrupt driven just before each tick (see ADC below);
 * - GPIO: D2/D3 pedals with pull-ups, D7 run permit (low from the first instruction), D13 LED;
 * - TWI master at 400 kHz, interrupt driven (the CPU sleeps while a transfer runs), bounded waits;
 * - hal_mark() writes GPIOR0; main() writes the millis() of each loop() to GPIOR2:GPIOR1 first
 *   (the simavr board runner, sim/avr_board, times the application and steps it by these).
 * The UNO has no CAN controller: the CAN calls are empty. */
#include <avr/eeprom.h>
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <string.h>

#include "app.h"
#include "hal.h"
#include "raess_config.h"

#define UBRR_VALUE ((F_CPU / (8UL * RAESS_CFG_SERIAL_BAUD)) - 1UL)
#define TIMER0_TOP (F_CPU / 64UL / RAESS_CFG_TICK_HZ - 1UL) /* 249: 250 counts of 4 us */
#define ADC_LEAD_COUNTS 30u /* the force ADC round starts 120 us before each tick (see ADC below) */

/* Run permit low before anything else, even before the C runtime sets up the stack: the pin must
 * never float or be driven high during boot (brown-out and watchdog resets included). */
__attribute__((naked, used, section(".init1"))) static void permit_low_at_reset(void)
{
    PORTD &= (uint8_t)~(1 << PD7);
    DDRD |= (1 << PD7);
}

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
    TCCR0A = (1 << WGM01);              /* CTC */
    TCCR0B = (1 << CS01) | (1 << CS00); /* /64: 250 kHz */
    OCR0A = (uint8_t)TIMER0_TOP;
    OCR0B = (uint8_t)(TIMER0_TOP - ADC_LEAD_COUNTS); /* the ADC round before each tick */
    TIMSK0 = (1 << OCIE0A) | (1 << OCIE0B);
}

/* millis() = 0 from here, with a full tick to the next increment (called with interrupts on). */
static void clock_zero(void)
{
    cli();
    GTCCR = (1 << PSRSYNC); /* restart the prescaler too: the next tick is exactly 1 ms away */
    TCNT0 = 0;
    TIFR0 = (1 << OCF0A);
    g_ms = 0;
    sei();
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

ISR(USART_RX_vect)
{
    const uint8_t b = UDR0;
    const uint8_t next = (uint8_t)((g_rx_head + 1u) & (RX_SIZE - 1u));
    if (next == g_rx_tail) {
        return; /* full: the line in progress is garbled; SLCAN parsing rejects it */
    }
    g_rx[g_rx_head] = b;
    g_rx_head = next;
}

ISR(USART_UDRE_vect)
{
    const uint8_t t = g_tx_tail;
    if (t == g_tx_head) {
        UCSR0B &= (uint8_t)~(1 << UDRIE0);
        return;
    }
    UDR0 = g_tx[t];
    g_tx_tail = (uint8_t)((t + 1u) & (TX_SIZE - 1u));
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
    uint8_t t = g_rx_tail;
    while (n < max && t != g_rx_head) {
        buf[n++] = g_rx[t];
        t = (uint8_t)((t + 1u) & (RX_SIZE - 1u));
    }
    g_rx_tail = t; /* one 8-bit store: the RX ISR sees a consistent tail */
    return n;
}

bool hal_serial_write(const uint8_t *buf, uint16_t n)
{
    /* the UDRE ISR only moves the tail forward, so the free space seen here can only grow */
    const uint8_t used = (uint8_t)((g_tx_head - g_tx_tail) & (TX_SIZE - 1u));
    if (n > (uint16_t)(TX_SIZE - 1u - used)) {
        return false; /* whole line or nothing */
    }
    uint8_t h = g_tx_head;
    for (uint16_t i = 0; i < n; i++) {
        g_tx[h] = buf[i];
        h = (uint8_t)((h + 1u) & (TX_SIZE - 1u));
    }
    g_tx_head = h;
    UCSR0B |= (1 << UDRIE0); /* the UDRE ISR may clear it meanwhile: setting it again is right */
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

/* Port registers of a pin: PINx, DDRx, PORTx are consecutive I/O addresses on the ATmega328P. */
static volatile uint8_t *pin_reg(uint8_t pin, uint8_t *bit)
{
    if (pin < 8) {
        *bit = (uint8_t)(1u << pin);
        return &PIND;
    }
    if (pin < 14) {
        *bit = (uint8_t)(1u << (pin - 8));
        return &PINB;
    }
    if (pin < 20) {
        *bit = (uint8_t)(1u << (pin - 14));
        return &PINC;
    }
    return 0;
}

static void reg_set(volatile uint8_t *r, uint8_t bit, uint8_t on)
{
    const uint8_t sreg = SREG;
    cli(); /* PORTx is also written by nobody else today, but keep the RMW atomic anyway */
    if (on) {
        *r |= bit;
    } else {
        *r &= (uint8_t)~bit;
    }
    SREG = sreg;
}

void hal_pin_mode(uint8_t pin, uint8_t mode)
{
    uint8_t bit;
    volatile uint8_t *in = pin_reg(pin, &bit);
    if (!in) {
        return;
    }
    if (mode == HAL_OUTPUT) {
        reg_set(in + 1, bit, 1);
    } else {
        reg_set(in + 1, bit, 0);
        reg_set(in + 2, bit, mode == HAL_INPUT_PULLUP);
    }
}

uint8_t hal_pin_read(uint8_t pin)
{
    /* the application's pins first: single-instruction port reads (read twice or more per tick) */
    switch (pin) {
    case HAL_PIN_PEDAL_LEFT:
        return (PIND & (1 << HAL_PIN_PEDAL_LEFT)) ? 1u : 0u;
    case HAL_PIN_PEDAL_RIGHT:
        return (PIND & (1 << HAL_PIN_PEDAL_RIGHT)) ? 1u : 0u;
    case HAL_PIN_RUN_PERMIT:
        return (PIND & (1 << HAL_PIN_RUN_PERMIT)) ? 1u : 0u;
    default:
        break;
    }
    uint8_t bit;
    volatile uint8_t *in = pin_reg(pin, &bit);
    return (in && (*in & bit)) ? 1u : 0u;
}

void hal_pin_write(uint8_t pin, uint8_t level)
{
    /* the run permit and the LED (four writes per tick): SBI / CBI, atomic by themselves */
    if (pin == HAL_PIN_RUN_PERMIT) {
        if (level) {
            PORTD |= (1 << HAL_PIN_RUN_PERMIT);
        } else {
            PORTD &= (uint8_t)~(1 << HAL_PIN_RUN_PERMIT);
        }
        return;
    }
    if (pin == HAL_PIN_LED) {
        if (level) {
            PORTB |= (1 << (HAL_PIN_LED - 8));
        } else {
            PORTB &= (uint8_t)~(1 << (HAL_PIN_LED - 8));
        }
        return;
    }
    uint8_t bit;
    volatile uint8_t *in = pin_reg(pin, &bit);
    if (in) {
        reg_set(in + 2, bit, level);
    }
}

/* ---- ADC ------------------------------------------------------------------------------------ */

/* The force channels A0..A2 are converted in a round that Timer0's compare B starts ADC_LEAD_COUNTS
 * (120 us) before each tick, chained by the ADC interrupt (3 x 26 us) and latched there, so loop()
 * finds them ready instead of waiting 3 x 416 cycles for them. A round only starts while the
 * application is idle (between two loop() runs); a loop() that finds no fresh round (it began late, or
 * the first one) converts the channels itself, blocking, as before. Either way loop() sees samples
 * taken after the previous loop() ended: the lockstep board runner applies a tick's inputs before this
 * point (sim/avr_board/raess_avr_board.c, ADC_LEAD_CYCLES). */
#define ADC_ROUND_CHANNELS 3u
#define ADC_MUX(ch) ((uint8_t)((1 << REFS0) | (ch))) /* AVCC reference */

static volatile uint8_t g_app_busy = 1; /* setup() or loop() is running: no round starts */
static volatile uint8_t g_adc_busy;     /* a round is converting */
static volatile uint8_t g_adc_fresh;    /* a complete round waits for the next loop() */
static volatile uint8_t g_adc_ch;
static volatile uint16_t g_adc_val[ADC_ROUND_CHANNELS];
static uint8_t g_adc_latched; /* this loop() reads the round's values */

ISR(TIMER0_COMPB_vect)
{
    if (g_app_busy || g_adc_busy) {
        return;
    }
    g_adc_busy = 1;
    g_adc_fresh = 0;
    g_adc_ch = 0;
    ADMUX = ADC_MUX(0);
    ADCSRA |= (1 << ADSC) | (1 << ADIE);
}

ISR(ADC_vect)
{
    const uint8_t ch = g_adc_ch;
    g_adc_val[ch] = ADC;
    if (ch + 1u < ADC_ROUND_CHANNELS) {
        g_adc_ch = (uint8_t)(ch + 1u);
        ADMUX = ADC_MUX(ch + 1u);
        ADCSRA |= (1 << ADSC);
    } else {
        ADCSRA &= (uint8_t)~(1 << ADIE);
        g_adc_busy = 0;
        g_adc_fresh = 1;
    }
}

/* loop() is about to run: no new round from here; take the fresh one (waiting for one in progress) */
static void adc_claim(void)
{
    g_app_busy = 1; /* one byte: atomic against the compare B interrupt */
    for (uint16_t spin = 0; g_adc_busy; spin++) {
        if (spin > 2000u) { /* a round takes < 100 us, this is ~1 ms: the ADC interrupt did not come */
            ADCSRA &= (uint8_t)~(1 << ADIE);
            g_adc_busy = 0;
            g_adc_fresh = 0;
        }
    }
    g_adc_latched = g_adc_fresh;
    g_adc_fresh = 0;
}

uint16_t hal_adc_read(uint8_t ch)
{
    if (ch > 5) {
        return 0;
    }
    if (ch < ADC_ROUND_CHANNELS && g_adc_latched) {
        return g_adc_val[ch];
    }
    ADMUX = ADC_MUX(ch);
    ADCSRA |= (1 << ADSC);
    while (ADCSRA & (1 << ADSC)) {
        /* 13 ADC clocks at 500 kHz: 26 us (416 CPU cycles) */
    }
    return ADC; /* reads ADCL then ADCH */
}

/* ---- TWI master: interrupt driven, 400 kHz --------------------------------------------------- */

/* One transfer at a time: write [reg] then either write n bytes or (repeated START) read n bytes. The
 * ISR walks the status codes; the caller sleeps until it is done or the timeout expires. */
#define TW_EN ((1 << TWINT) | (1 << TWEN) | (1 << TWIE))
#define TW_TIMEOUT_TICKS 500u /* 2 ms in Timer0 counts of 4 us: a 14-byte read takes ~0.45 ms */

static volatile uint8_t g_tw_busy;
static volatile uint8_t g_tw_err;
static uint8_t g_tw_sla;  /* 8-bit address, write */
static uint8_t g_tw_reg;
static uint8_t g_tw_read; /* 1: read after the register pointer */
static uint8_t *g_tw_buf;
static uint8_t g_tw_n;
static uint8_t g_tw_i;  /* bytes of buf done */
static uint8_t g_tw_tx; /* bytes sent after SLA+W: the register pointer, then buf when writing */

static void tw_finish(uint8_t err)
{
    TWCR = (1 << TWINT) | (1 << TWEN) | (1 << TWSTO); /* STOP, interrupt off */
    g_tw_err = err;
    g_tw_busy = 0;
}

ISR(TWI_vect)
{
    switch (TWSR & 0xF8u) {
    case 0x08: /* START */
        g_tw_tx = 0;
        TWDR = g_tw_sla;
        TWCR = TW_EN;
        break;
    case 0x10: /* repeated START: now the read */
        TWDR = (uint8_t)(g_tw_sla | 1u);
        TWCR = TW_EN;
        break;
    case 0x18: /* SLA+W acked */
    case 0x28: /* data byte acked (SLA+W and data alike, as Wire does: simavr reports 0x28 for both) */
        if (g_tw_tx == 0) {
            g_tw_tx = 1;
            TWDR = g_tw_reg;
            TWCR = TW_EN;
        } else if (g_tw_read) {
            TWCR = TW_EN | (1 << TWSTA);
        } else if (g_tw_i < g_tw_n) {
            TWDR = g_tw_buf[g_tw_i++];
            TWCR = TW_EN;
        } else {
            tw_finish(0);
        }
        break;
    case 0x40: /* SLA+R acked: ACK all bytes but the last */
        TWCR = (uint8_t)(TW_EN | (g_tw_n > 1u ? (1 << TWEA) : 0));
        break;
    case 0x50: /* byte received, ACK returned */
        g_tw_buf[g_tw_i++] = TWDR;
        TWCR = (uint8_t)(TW_EN | ((uint8_t)(g_tw_i + 1u) < g_tw_n ? (1 << TWEA) : 0));
        break;
    case 0x58: /* last byte received, NACK returned */
        g_tw_buf[g_tw_i++] = TWDR;
        tw_finish(0);
        break;
    default: /* NACK, arbitration lost, bus error */
        tw_finish(1);
        break;
    }
}

/* Elapsed Timer0 counts (4 us each) since *last, across its 250-count wrap. The caller looks at least
 * once per wrap: the 1 ms tick interrupt wakes it. */
static uint8_t tcnt_elapsed(uint8_t *last)
{
    const uint8_t now = TCNT0;
    const uint8_t d = (uint8_t)(now >= *last ? (uint8_t)(now - *last)
                                             : (uint8_t)(now + (uint8_t)(TIMER0_TOP + 1u) - *last));
    *last = now;
    return d;
}

static int tw_run(uint8_t addr, uint8_t reg, uint8_t *buf, uint8_t n, uint8_t read)
{
    uint8_t last = TCNT0;
    uint16_t waited = 0;
    while (TWCR & (1 << TWSTO)) { /* the previous STOP is still on the bus */
        waited += tcnt_elapsed(&last);
        if (waited > TW_TIMEOUT_TICKS) {
            return -1;
        }
    }
    const uint8_t mark = GPIOR0;
    g_tw_sla = (uint8_t)(addr << 1);
    g_tw_reg = reg;
    g_tw_read = read;
    g_tw_buf = buf;
    g_tw_n = n;
    g_tw_i = 0;
    g_tw_err = 1;
    g_tw_busy = 1;
    TWCR = TW_EN | (1 << TWSTA);
    set_sleep_mode(SLEEP_MODE_IDLE);
    for (;;) {
        cli();
        if (!g_tw_busy) {
            sei();
            break;
        }
        sleep_enable();
        sei();
        sleep_cpu(); /* sei takes effect after the next instruction: no lost wake-up */
        sleep_disable();
        waited += tcnt_elapsed(&last);
        if (waited > TW_TIMEOUT_TICKS) {
            cli();
            tw_finish(1);
            sei();
            break;
        }
    }
    if (mark == HAL_MARK_IMU_READ) {
        hal_mark(HAL_MARK_TICK); /* the bus transfer is over: the rest of the tick is tick work */
    }
    return g_tw_err ? -1 : 0;
}

int hal_i2c_read(uint8_t addr, uint8_t reg, uint8_t *buf, uint8_t n)
{
    if (n == 0) {
        return 0;
    }
    return tw_run(addr, reg, buf, n, 1);
}

int hal_i2c_write(uint8_t addr, uint8_t reg, const uint8_t *buf, uint8_t n)
{
    return tw_run(addr, reg, (uint8_t *)buf, n, 0); /* the ISR only reads buf when writing */
}

/* ---- EEPROM: non-volatile store --------------------------------------------------------------- */

uint8_t hal_nv_read(uint16_t addr)
{
    return eeprom_read_byte((const uint8_t *)(uintptr_t)addr);
}

void hal_nv_write(uint16_t addr, uint8_t value)
{
    /* the caller waited for hal_nv_ready(): avr-libc starts the byte and returns without waiting */
    eeprom_write_byte((uint8_t *)(uintptr_t)addr, value);
}

bool hal_nv_ready(void)
{
    return eeprom_is_ready();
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
    /* run permit low (again: .init1 already did it) */
    PORTD &= (uint8_t)~(1 << PD7);
    DDRD |= (1 << PD7);
    clock_init();
    uart_init();
    ADCSRA = (1 << ADEN) | (1 << ADPS2) | (1 << ADPS0); /* /32: 500 kHz */
    TWSR = 0;                                          /* TWI prescaler 1 */
    TWBR = (uint8_t)((F_CPU / 400000UL - 16UL) / 2UL); /* 12: 400 kHz */
    sei();
    clock_zero();
    setup();
    /* millis() counts from the first loop(), as the native target's clock does: loop(0) runs now */
    clock_zero();
    uint32_t last = hal_millis() - 1u;
    set_sleep_mode(SLEEP_MODE_IDLE);
    for (;;) {
        const uint32_t now = hal_millis();
        if (now != last) {
            last = now;
            GPIOR1 = (uint8_t)now; /* for the board runner: which tick this loop() is */
            GPIOR2 = (uint8_t)(now >> 8);
            adc_claim();
            loop(); /* once per 1 ms tick, as natively */
            g_app_busy = 0;
        }
        cli();
        if (hal_millis() == last) {
            sleep_enable();
            sei();
            sleep_cpu(); /* until the next interrupt (timer tick, UART, TWI) */
            sleep_disable();
        }
        sei();
    }
}
