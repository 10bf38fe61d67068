/* raess-avr-board: an emulated Arduino UNO (ATmega328P at 16 MHz, simavr 1.6) running the AVR firmware
 * image, wired like the real node:
 *   UART0  <-> a raw pty (the SLCAN serial link), bridged on the UART IRQs with XON/XOFF flow control
 *              (not simavr's uart_pty part: it deadlocks host->AVR in this version);
 *   A0..A5, D2/D3 inputs, the MPU-6050 at I2C 0x68  <- sim-I/O INPUTS from the world;
 *   D7 (run permit), D13 (LED)                      -> sim-I/O OUTPUTS (on change + every 5 ms);
 * speaking protocol/sim-io.md exactly as the native HAL (firmware/hal/native) does, with HELLO target=1.
 * Clock: emulated cycles paced to CLOCK_MONOTONIC (--realtime, default), unpaced (--fast), or stepped by
 * the world (--lockstep). It times the application by its GPIOR0 markers (hal_mark) and prints a cycle
 * report on exit (and to --report-cycles FILE as JSON).
 * Every avr_* call happens on the one (main) thread. */
#define _GNU_SOURCE
#include <errno.h>
#include <stdarg.h>
#include <fcntl.h>
#include <getopt.h>
#include <inttypes.h>
#include <limits.h>
#include <poll.h>
#include <signal.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <avr_adc.h>
#include <avr_eeprom.h>
#include <avr_ioport.h>
#include <avr_twi.h>
#include <avr_uart.h>
#include <sim_avr.h>
#include <sim_elf.h>
#include <sim_io.h>
#include <sim_irq.h>

#include "simio_wire.h"

DEFINE_FIFO(uint16_t, uart_fifo); /* the inline accessors of avr_uart_t.input */

#define F_CPU 16000000u
#define CYCLES_PER_MS (F_CPU / 1000u)
#define OUTPUT_REFRESH_MS 5u /* sim_io.output_refresh_ms (config/raess.toml) */
#define ADDR_GPIOR0 0x3Eu
#define ADDR_GPIOR1 0x4Au
#define ADDR_GPIOR2 0x4Bu
#define ADDR_UCSR0B 0xC1u
#define ADDR_SPL 0x5Du
#define ADDR_SPH 0x5Eu
#define BIT_RXEN0 4u
#define BIT_UDRIE0 5u
#define IMU_SLA 0xD0u /* 0x68 << 1 */
#define LOCKSTEP_CYCLES_PER_BYTE 40u

enum { MARK_IDLE = 0, MARK_TICK = 1, MARK_FILTER = 2, MARK_IMU_READ = 3, MARK_MAC = 4, MARKS = 5 };

static volatile sig_atomic_t g_stop;
static avr_t *g_avr;
static avr_uart_t *g_uart;
static bool g_lockstep;
static bool g_fast;
static bool g_debug; /* $RAESS_AVR_DEBUG: a line per STEP on stderr */

/* ---- pty bridge ----------------------------------------------------------------------------- */

static int g_pty_m = -1;
static int g_pty_s = -1; /* kept open: the master never sees EIO/HUP when the reader goes away */
static char g_link[4096];
static char g_slave[256];
static uint8_t g_out[1 << 16]; /* AVR -> host, not yet written to the pty */
static size_t g_out_len;
static unsigned long g_out_dropped;
static uint8_t g_in[4096]; /* host -> AVR, not yet given to the UART */
static size_t g_in_pos;
static size_t g_in_len;
static bool g_xoff;
static avr_irq_t *g_uart_in;

static void uart_out_hook(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    if (g_out_len < sizeof(g_out)) {
        g_out[g_out_len++] = (uint8_t)value;
    } else {
        g_out_dropped++; /* the host does not read; like a UART with nobody listening */
    }
}

static void uart_xon_hook(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    if (value) {
        g_xoff = false;
    }
}

static void uart_xoff_hook(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    if (value) {
        g_xoff = true;
    }
}

static void pty_flush(void)
{
    while (g_out_len > 0) {
        ssize_t n = write(g_pty_m, g_out, g_out_len);
        if (n <= 0) {
            return; /* EAGAIN: the reader is slow or absent */
        }
        memmove(g_out, g_out + n, g_out_len - (size_t)n);
        g_out_len -= (size_t)n;
    }
}

static void pty_read(void)
{
    if (g_in_pos > 0 && g_in_pos == g_in_len) {
        g_in_pos = g_in_len = 0;
    }
    if (g_in_len < sizeof(g_in)) {
        ssize_t n = read(g_pty_m, g_in + g_in_len, sizeof(g_in) - g_in_len);
        if (n > 0) {
            g_in_len += (size_t)n;
        }
    }
}

/* Give the UART what the host sent, while its 64-byte receive FIFO has room: XOFF stops us, and we
 * never keep more than a few bytes queued (real hardware has 2), so nothing is ever dropped. */
static void uart_feed(void)
{
    if (!(g_avr->data[ADDR_UCSR0B] & (1u << BIT_RXEN0))) {
        return; /* simavr drops bytes while the receiver is off (before uart_init) */
    }
    while (g_in_pos < g_in_len && !g_xoff && uart_fifo_get_read_size(&g_uart->input) < 8) {
        avr_raise_irq(g_uart_in, g_in[g_in_pos++]);
    }
}

static int pty_open(const char *link_path)
{
    int m = posix_openpt(O_RDWR | O_NOCTTY);
    if (m < 0 || grantpt(m) != 0 || unlockpt(m) != 0 || !ptsname(m)) {
        fprintf(stderr, "raess-avr-board: cannot create a pty: %s\n", strerror(errno));
        return -1;
    }
    snprintf(g_slave, sizeof(g_slave), "%s", ptsname(m));
    int s = open(g_slave, O_RDWR | O_NOCTTY);
    if (s < 0) {
        fprintf(stderr, "raess-avr-board: open %s: %s\n", g_slave, strerror(errno));
        return -1;
    }
    struct termios tio;
    if (tcgetattr(s, &tio) == 0) {
        cfmakeraw(&tio);
        cfsetispeed(&tio, B500000);
        cfsetospeed(&tio, B500000);
        tcsetattr(s, TCSANOW, &tio);
    }
    fcntl(m, F_SETFL, fcntl(m, F_GETFL) | O_NONBLOCK);
    struct stat st;
    if (lstat(link_path, &st) == 0) {
        if (!S_ISLNK(st.st_mode)) {
            fprintf(stderr, "raess-avr-board: --pty-link %s exists and is not a symlink\n", link_path);
            return -1;
        }
        unlink(link_path);
    }
    if (symlink(g_slave, link_path) != 0) {
        fprintf(stderr, "raess-avr-board: symlink %s -> %s: %s\n", link_path, g_slave, strerror(errno));
        return -1;
    }
    snprintf(g_link, sizeof(g_link), "%s", link_path);
    g_pty_m = m;
    g_pty_s = s;
    printf("slcan pty: %s\n", g_slave);
    fflush(stdout);
    return 0;
}

/* ---- sim-I/O -------------------------------------------------------------------------------- */

static int g_sio = -1;
static bool g_sio_closed;
static unsigned long g_sio_bad;
static uint16_t g_adc[6] = {512, 512, 512, 512, 512, 512};
static uint16_t g_din = 0xFFFFu;
static uint8_t g_imu[14];
static uint8_t g_imu_cfg[128];
static uint16_t g_dout;
static bool g_out_sent_once;
static uint32_t g_out_sent_ms;

/* firmware time: the millis() of the latest loop() (main writes it to GPIOR2:GPIOR1 first) */
static bool g_loop_seen;
static uint32_t g_loop_ms;

static void sio_send(const uint8_t *pkt, size_t n)
{
    if (g_sio >= 0) {
        (void)send(g_sio, pkt, n, MSG_DONTWAIT | MSG_NOSIGNAL); /* a lost OUTPUTS is a fail-safe stop */
    }
}

static void sio_send_outputs(uint8_t type)
{
    uint8_t pkt[SIMIO_SHORT_LEN];
    simio_pack_outputs(pkt, type, g_dout, g_loop_ms);
    sio_send(pkt, sizeof(pkt));
    g_out_sent_ms = g_loop_ms;
    g_out_sent_once = true;
}

static int sio_open(const char *path)
{
    struct sockaddr_un addr;
    memset(&addr, 0, sizeof(addr));
    addr.sun_family = AF_UNIX;
    if (strlen(path) >= sizeof(addr.sun_path)) {
        fprintf(stderr, "raess-avr-board: --sim-io %s: path too long for a Unix socket\n", path);
        return -1;
    }
    strcpy(addr.sun_path, path);
    int s = socket(AF_UNIX, SOCK_SEQPACKET | SOCK_CLOEXEC, 0);
    if (s < 0 || connect(s, (struct sockaddr *)&addr, sizeof(addr)) != 0) {
        fprintf(stderr, "raess-avr-board: --sim-io %s: cannot connect: %s\n", path, strerror(errno));
        if (s >= 0) {
            close(s);
        }
        return -1;
    }
    g_sio = s;
    uint8_t hello[SIMIO_SHORT_LEN];
    simio_pack_hello(hello, 1 /* avr */, g_lockstep, 0);
    sio_send(hello, sizeof(hello));
    return 0;
}

/* millivolts for ADC counts such that simavr's truncating mV*1023/5000 gives the counts back */
static uint32_t counts_to_mv(uint16_t counts)
{
    return ((uint32_t)(counts & 0x3FFu) * 5000u + 1022u) / 1023u;
}

static void apply_inputs(void)
{
    for (int ch = 0; ch < 6; ch++) {
        avr_raise_irq(avr_io_getirq(g_avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + ch), counts_to_mv(g_adc[ch]));
    }
    /* pedals: the external level wins over the internal pull-up (a pressed pedal pulls to GND) */
    const uint8_t mask = (1u << 2) | (1u << 3);
    avr_ioport_external_t ext = {.name = 'D', .mask = mask, .value = (uint8_t)(g_din & mask)};
    avr_ioctl(g_avr, AVR_IOCTL_IOPORT_SET_EXTERNAL('D'), &ext);
    for (int pin = 2; pin <= 3; pin++) {
        avr_raise_irq(avr_io_getirq(g_avr, AVR_IOCTL_IOPORT_GETIRQ('D'), pin), (g_din >> pin) & 1u);
    }
}

static void sio_lost(void)
{
    close(g_sio);
    g_sio = -1;
    g_sio_closed = true;
    for (int i = 0; i < 6; i++) {
        g_adc[i] = 512;
    }
    g_din = 0xFFFFu;
    memset(g_imu, 0, sizeof(g_imu));
    apply_inputs();
}

/* Handle received packets; stops at a STEP (returns true, *until set). */
static bool sio_poll(uint32_t *until)
{
    while (g_sio >= 0) {
        uint8_t pkt[64];
        ssize_t n = recv(g_sio, pkt, sizeof(pkt), MSG_DONTWAIT | MSG_TRUNC);
        if (n < 0) {
            if (errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR) {
                sio_lost();
            }
            return false;
        }
        if (n == 0) {
            sio_lost();
            return false;
        }
        simio_inputs_t in;
        const int kind = simio_parse(pkt, (size_t)n, &in, until);
        if (kind == SIMIO_INPUTS) {
            memcpy(g_adc, in.adc, sizeof(g_adc));
            g_din = in.din;
            memcpy(g_imu, in.imu, sizeof(g_imu));
            apply_inputs();
        } else if (kind == SIMIO_STEP) {
            return true;
        } else {
            g_sio_bad++; /* wrong length, version or type: dropped and counted */
        }
    }
    return false;
}

/* ---- outputs: D7 (PD7), D13 (PB5) ----------------------------------------------------------- */

static void pin_hook(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    const unsigned pin = (unsigned)(uintptr_t)param;
    const uint16_t old = g_dout;
    if (value & 1u) {
        g_dout |= (uint16_t)(1u << pin);
    } else {
        g_dout &= (uint16_t)~(1u << pin);
    }
    if (g_dout != old || !g_out_sent_once) {
        sio_send_outputs(SIMIO_OUTPUTS);
    }
}

/* ---- the MPU-6050 on TWI (a register file; 0x3B..0x48 from INPUTS) --------------------------- */

static avr_irq_t *g_twi_in;
static uint8_t g_tw_sel;
static uint8_t g_tw_ptr;
static uint8_t g_tw_idx;
static unsigned long g_tw_reads;

static uint8_t imu_reg(uint8_t r)
{
    if (r >= 0x3Bu && r <= 0x48u) {
        return g_imu[r - 0x3Bu];
    }
    return r == 0x75u ? 0x68u : g_imu_cfg[r];
}

static void twi_hook(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    avr_twi_msg_irq_t v;
    v.u.v = value;
    if (v.u.twi.msg & TWI_COND_STOP) {
        g_tw_sel = 0;
    }
    if (v.u.twi.msg & TWI_COND_START) {
        g_tw_sel = 0;
        g_tw_idx = 0;
        if ((v.u.twi.addr & 0xFEu) == IMU_SLA) {
            g_tw_sel = v.u.twi.addr;
            avr_raise_irq(g_twi_in, avr_twi_irq_msg(TWI_COND_ACK, g_tw_sel, 1));
        }
    }
    if (!g_tw_sel) {
        return;
    }
    if (v.u.twi.msg & TWI_COND_WRITE) {
        avr_raise_irq(g_twi_in, avr_twi_irq_msg(TWI_COND_ACK, g_tw_sel, 1));
        if (g_tw_idx++ == 0) {
            g_tw_ptr = v.u.twi.data & 0x7Fu; /* the first byte is the register pointer */
        } else {
            g_imu_cfg[g_tw_ptr] = v.u.twi.data; /* accepted; no effect on the data registers */
            g_tw_ptr = (uint8_t)((g_tw_ptr + 1u) & 0x7Fu);
        }
    }
    if (v.u.twi.msg & TWI_COND_READ) {
        const uint8_t d = imu_reg(g_tw_ptr);
        g_tw_ptr = (uint8_t)((g_tw_ptr + 1u) & 0x7Fu);
        g_tw_reads++;
        avr_raise_irq(g_twi_in, avr_twi_irq_msg(TWI_COND_READ, g_tw_sel, d));
    }
}

/* ---- timing: GPIOR0 markers, sleep, stack ---------------------------------------------------- */

typedef struct {
    uint64_t n, wall, active, max_wall, max_active;
} stat_t;

static avr_cycle_count_t g_sleep_cycles;
static uint8_t g_mark;
static avr_cycle_count_t g_mark_cycle, g_mark_sleep;
static stat_t g_seg[MARKS]; /* per marker: the cycles from its write to the next marker */
static bool g_in_loop;
static bool g_loop_done; /* a loop() ended since the flag was cleared */
static avr_cycle_count_t g_loop_cycle, g_loop_sleep;
static stat_t g_loop; /* loop(): from its first TICK to its IDLE */
static avr_cycle_count_t g_first_loop_cycle;
static avr_cycle_count_t g_first_loop_sleep;
static uint16_t g_sp_min = 0xFFFFu;
static uint64_t g_overruns; /* loop() runs that skipped a tick */
static uint64_t g_last_loop_wall;
static uint64_t g_late;

static void stat_add(stat_t *s, uint64_t wall, uint64_t active)
{
    s->n++;
    s->wall += wall;
    s->active += active;
    if (wall > s->max_wall) {
        s->max_wall = wall;
    }
    if (active > s->max_active) {
        s->max_active = active;
    }
}

static void board_sleep(avr_t *avr, avr_cycle_count_t how_long)
{
    (void)avr;
    g_sleep_cycles += 1 + how_long; /* no wall-clock wait: pacing is ours */
}

static void mark_hook(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    const avr_cycle_count_t now = g_avr->cycle;
    const uint8_t m = (uint8_t)value;
    if (g_mark < MARKS && g_mark != MARK_IDLE) {
        const uint64_t wall = now - g_mark_cycle;
        stat_add(&g_seg[g_mark], wall, wall - (g_sleep_cycles - g_mark_sleep));
    }
    if (m == MARK_TICK && !g_in_loop) {
        const uint32_t lo = g_avr->data[ADDR_GPIOR1] | ((uint32_t)g_avr->data[ADDR_GPIOR2] << 8);
        uint32_t ms = (g_loop_ms & 0xFFFF0000u) | lo;
        if (g_loop_seen && ms < g_loop_ms) {
            ms += 0x10000u;
        }
        if (g_loop_seen && ms != g_loop_ms + 1u) {
            g_overruns++;
        }
        if (!g_loop_seen) {
            g_first_loop_cycle = now;
            g_first_loop_sleep = g_sleep_cycles;
        }
        g_loop_ms = ms;
        g_loop_seen = true;
        g_in_loop = true;
        g_loop_cycle = now;
        g_loop_sleep = g_sleep_cycles;
    } else if (m == MARK_IDLE && g_in_loop) {
        const uint64_t wall = now - g_loop_cycle;
        stat_add(&g_loop, wall, wall - (g_sleep_cycles - g_loop_sleep));
        g_last_loop_wall = wall;
        if (now > g_first_loop_cycle + ((avr_cycle_count_t)g_loop_ms + 1u) * CYCLES_PER_MS) {
            g_late++; /* loop(ms) ended after tick ms+1 was due */
        }
        g_in_loop = false;
        g_loop_done = true;
    }
    g_mark = m;
    g_mark_cycle = now;
    g_mark_sleep = g_sleep_cycles;
}

/* After each loop(): the periodic OUTPUTS, so that their absence means something. */
static void after_loop(void)
{
    if (g_sio >= 0 && (uint32_t)(g_loop_ms - g_out_sent_ms) >= OUTPUT_REFRESH_MS) {
        sio_send_outputs(SIMIO_OUTPUTS);
    }
}

/* $RAESS_AVR_PROFILE=FILE: cycles per program address (awake only), "pc_byte_address cycles" lines,
 * and the same restricted to marker segments as "mark:pc cycles"; symbolised by the bench script */
static uint64_t *g_prof; /* [MARKS][16K words] */

static inline void run_one(void)
{
    if (g_prof) {
        const avr_flashaddr_t pc = g_avr->pc;
        const avr_cycle_count_t c = g_avr->cycle;
        const int sleeping = g_avr->state == cpu_Sleeping;
        avr_run(g_avr);
        if (!sleeping && pc < 0x8000u) {
            g_prof[(g_mark < MARKS ? g_mark : 0) * 0x4000u + pc / 2u] += g_avr->cycle - c;
        }
    } else {
        avr_run(g_avr);
    }
    const uint16_t sp = (uint16_t)(g_avr->data[ADDR_SPL] | (g_avr->data[ADDR_SPH] << 8));
    if (sp < g_sp_min && sp >= 0x100u) {
        g_sp_min = sp;
    }
    if (g_loop_done) {
        g_loop_done = false;
        after_loop();
    }
}

static bool avr_alive(void)
{
    return g_avr->state != cpu_Done && g_avr->state != cpu_Crashed;
}

/* ---- report --------------------------------------------------------------------------------- */

static void report(FILE *f, bool json)
{
    const avr_cycle_count_t total = g_avr->cycle - g_first_loop_cycle;
    const avr_cycle_count_t slept = g_sleep_cycles - g_first_loop_sleep;
    const double busy = total ? 100.0 * (double)(total - slept) / (double)total : 0.0;
    const double loop_wall = total ? 100.0 * (double)g_loop.wall / (double)total : 0.0;
    const double loop_active = total ? 100.0 * (double)g_loop.active / (double)total : 0.0;
    static const char *names[MARKS] = {"idle", "tick", "filter", "imu_read", "mac"};
    const unsigned ramend = 0x8FFu;
    const unsigned stack = g_sp_min <= ramend ? ramend - g_sp_min : 0;
    if (json) {
        fprintf(f, "{\n  \"f_cpu\": %u,\n  \"cycles\": %" PRIu64 ",\n  \"sleep_cycles\": %" PRIu64 ",\n",
                F_CPU, (uint64_t)total, (uint64_t)slept);
        fprintf(f, "  \"cpu_busy_pct\": %.3f,\n  \"loop_wall_pct\": %.3f,\n  \"loop_active_pct\": %.3f,\n",
                busy, loop_wall, loop_active);
        fprintf(f, "  \"sp_min\": %u,\n  \"stack_bytes\": %u,\n  \"loop_overruns\": %" PRIu64
                   ",\n  \"loop_late\": %" PRIu64 ",\n", g_sp_min, stack, g_overruns, g_late);
        fprintf(f, "  \"imu_bytes_read\": %lu,\n  \"serial_dropped\": %lu,\n  \"simio_bad\": %lu,\n", g_tw_reads,
                g_out_dropped, g_sio_bad);
        fprintf(f, "  \"loop\": {\"n\": %" PRIu64 ", \"wall\": %" PRIu64 ", \"active\": %" PRIu64
                   ", \"max_wall\": %" PRIu64 ", \"max_active\": %" PRIu64 "}",
                g_loop.n, g_loop.wall, g_loop.active, g_loop.max_wall, g_loop.max_active);
        for (int m = 1; m < MARKS; m++) {
            const stat_t *s = &g_seg[m];
            fprintf(f, ",\n  \"%s\": {\"n\": %" PRIu64 ", \"wall\": %" PRIu64 ", \"active\": %" PRIu64
                       ", \"max_wall\": %" PRIu64 ", \"max_active\": %" PRIu64 "}",
                    names[m], s->n, s->wall, s->active, s->max_wall, s->max_active);
        }
        fprintf(f, "\n}\n");
        return;
    }
    fprintf(f, "raess-avr-board: %.3f s emulated since the first loop(), CPU busy %.2f %% of 16 MHz\n",
            (double)total / F_CPU, busy);
    fprintf(f, "  loop(): %" PRIu64 " runs, mean %.0f cycles (%.0f active), max %" PRIu64 " (%" PRIu64
               " active); %.2f %% of the CPU (%.2f %% active); %" PRIu64 " ended late, %" PRIu64
               " skipped ticks\n",
            g_loop.n, g_loop.n ? (double)g_loop.wall / g_loop.n : 0.0,
            g_loop.n ? (double)g_loop.active / g_loop.n : 0.0, g_loop.max_wall, g_loop.max_active, loop_wall,
            loop_active, g_late, g_overruns);
    for (int m = 1; m < MARKS; m++) {
        const stat_t *s = &g_seg[m];
        fprintf(f, "  segment %-8s %8" PRIu64 " x, mean %.0f cycles (%.0f active), max %" PRIu64 "\n", names[m],
                s->n, s->n ? (double)s->wall / s->n : 0.0, s->n ? (double)s->active / s->n : 0.0, s->max_wall);
    }
    fprintf(f, "  stack: SP min 0x%03X = %u bytes below RAMEND\n", g_sp_min, stack);
}

/* ---- run modes ------------------------------------------------------------------------------ */

static void on_signal(int sig)
{
    (void)sig;
    g_stop = 1;
}

static uint64_t mono_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}

/* In lockstep the link is ideal, as the native process's is: bytes move ~6x faster than 500 kbaud, so
 * what the host wrote before a STEP reaches the firmware before that STEP's tick, and a tick's frames
 * are on the pty before STEP_DONE. simavr recomputes the byte time on UBRR0L writes: keep it set. */
static void lockstep_uart_speed(void)
{
    if (g_lockstep && g_uart->cycles_per_byte != LOCKSTEP_CYCLES_PER_BYTE) {
        g_uart->cycles_per_byte = LOCKSTEP_CYCLES_PER_BYTE;
    }
}

/* ---- EEPROM (--nv FILE): a UNO keeps its EEPROM across resets and power cycles, and so does this board:
 * the file is loaded into simavr's EEPROM at start and written back whenever the firmware changed it
 * (checked every NV_CHECK_NS of wall time, and at exit). A SIGKILL loses at most that much: the firmware
 * stores its freshness bound a reserve ahead of use (firmware/src/secoc.h), so nothing it has used is lost. */
#define NV_SIZE 1024u /* ATmega328P */
#define NV_CHECK_NS 20000000ull
static int g_nv_fd = -1;
static uint8_t g_nv_saved[NV_SIZE];
static uint64_t g_nv_next_ns;

static uint64_t mono_ns(void);

static int nv_open(const char *path)
{
    g_nv_fd = open(path, O_RDWR | O_CREAT | O_CLOEXEC, 0600);
    if (g_nv_fd < 0) {
        fprintf(stderr, "raess-avr-board: --nv %s: %s\n", path, strerror(errno));
        return -1;
    }
    memset(g_nv_saved, 0xFF, sizeof(g_nv_saved)); /* a blank EEPROM reads 0xFF */
    if (pread(g_nv_fd, g_nv_saved, sizeof(g_nv_saved), 0) < 0) {
        fprintf(stderr, "raess-avr-board: --nv %s: cannot read: %s\n", path, strerror(errno));
        return -1;
    }
    /* simavr's EEPROM ioctls return -1 even when they did their job (the value means "not mine" to
     * avr_ioctl, which then asks the other peripherals too): judge by reading the image back */
    avr_eeprom_desc_t d = {.ee = g_nv_saved, .offset = 0, .size = NV_SIZE};
    (void)avr_ioctl(g_avr, AVR_IOCTL_EEPROM_SET, &d);
    uint8_t back[NV_SIZE];
    memset(back, 0, sizeof(back));
    avr_eeprom_desc_t r = {.ee = back, .offset = 0, .size = NV_SIZE};
    (void)avr_ioctl(g_avr, AVR_IOCTL_EEPROM_GET, &r);
    if (r.ee == NULL || memcmp(r.ee, g_nv_saved, NV_SIZE) != 0) {
        fprintf(stderr, "raess-avr-board: simavr did not take the EEPROM image of %s\n", path);
        return -1;
    }
    return 0;
}

static void nv_service(bool now)
{
    if (g_nv_fd < 0) {
        return;
    }
    const uint64_t t = mono_ns();
    if (!now && t < g_nv_next_ns) {
        return;
    }
    g_nv_next_ns = t + NV_CHECK_NS;
    uint8_t cur[NV_SIZE];
    avr_eeprom_desc_t d = {.ee = cur, .offset = 0, .size = NV_SIZE};
    (void)avr_ioctl(g_avr, AVR_IOCTL_EEPROM_GET, &d); /* -1 even on success: see nv_open */
    if (d.ee == NULL) {
        return;
    }
    if (memcmp(d.ee, g_nv_saved, NV_SIZE) != 0) { /* d.ee: simavr may point at its own copy instead */
        if (pwrite(g_nv_fd, d.ee, NV_SIZE, 0) == (ssize_t)NV_SIZE) {
            memcpy(g_nv_saved, d.ee, NV_SIZE);
        } else {
            fprintf(stderr, "raess-avr-board: cannot write the EEPROM file: %s\n", strerror(errno));
        }
    }
}

static void service_io(void)
{
    pty_read();
    uart_feed();
    pty_flush();
    nv_service(false);
}

static void run_free(void)
{
    const uint64_t t0 = mono_ns();
    const avr_cycle_count_t c0 = g_avr->cycle;
    avr_cycle_count_t next_check = c0;
    uint64_t max_behind_ns = 0;
    while (!g_stop && avr_alive()) {
        for (int i = 0; i < 256 && g_avr->cycle < next_check + 4000u; i++) {
            run_one();
        }
        next_check = g_avr->cycle;
        uint32_t until;
        (void)sio_poll(&until); /* STEP means nothing when free-running */
        service_io();
        if (g_fast) {
            continue;
        }
        const uint64_t emu_ns = (uint64_t)(g_avr->cycle - c0) * 1000u / (F_CPU / 1000000u);
        const uint64_t wall_ns = mono_ns() - t0;
        if (emu_ns > wall_ns + 200000u) { /* ahead by more than 0.2 ms: wait (or for host bytes) */
            struct pollfd pfd[2] = {{g_pty_m, POLLIN, 0}, {g_sio, POLLIN, 0}};
            const int ms = (int)((emu_ns - wall_ns) / 1000000u);
            if (ms > 0) {
                (void)poll(pfd, g_sio >= 0 ? 2 : 1, ms);
            } else {
                struct timespec ts = {0, (long)(emu_ns - wall_ns)};
                nanosleep(&ts, NULL);
            }
        } else if (wall_ns > emu_ns + max_behind_ns) {
            max_behind_ns = wall_ns - emu_ns;
        }
    }
    if (max_behind_ns > 5000000u) {
        fprintf(stderr, "raess-avr-board: fell behind real time by up to %.1f ms\n", max_behind_ns / 1e6);
    }
}

/* The HAL converts the force channels in a round that starts 30 Timer0 counts (1920 cycles) before
 * each tick while the application is idle (firmware/hal/avr/hal_avr.c, ADC_LEAD_COUNTS): a STEP that
 * stops with frames still draining stops before that point, so the next tick's inputs are applied before
 * they are sampled. */
#define STEP_STOP_LEAD_CYCLES (30u * 64u + 400u)

/* Is loop(until) done, and its frames out of the UART? loop(0) starts right after main() zeroes the
 * clock, so tick k fires at ~first_loop + k ms. If the frames are still draining when tick until+1 is
 * near (or loop(until) overran into it), stop anyway at the end of loop(until): the rest follows in the
 * next STEP, and loop(until+1) never sees the old inputs. */
static bool step_done(uint32_t until)
{
    if (!g_loop_seen || (int32_t)(g_loop_ms - until) < 0 || g_in_loop) {
        return false;
    }
    if (!(g_avr->data[ADDR_UCSR0B] & (1u << BIT_UDRIE0))) {
        return true;
    }
    const avr_cycle_count_t next_tick = g_first_loop_cycle + ((avr_cycle_count_t)g_loop_ms + 1u) * CYCLES_PER_MS;
    return g_avr->cycle + STEP_STOP_LEAD_CYCLES >= next_tick;
}

static int run_lockstep(void)
{
    /* as natively: setup() and loop(0) run at once, on the idle inputs, before the first STEP */
    lockstep_uart_speed();
    while (!g_stop && avr_alive() && !step_done(0)) {
        run_one();
        lockstep_uart_speed();
    }
    pty_flush();
    while (!g_stop && avr_alive()) {
        struct pollfd pfd[2] = {{g_sio, POLLIN, 0}, {g_pty_m, POLLIN, 0}};
        if (poll(pfd, 2, 100) < 0 && errno != EINTR) {
            return 1;
        }
        pty_read();
        uint32_t until;
        const bool step = sio_poll(&until);
        if (g_sio < 0) {
            fprintf(stderr, "raess-avr-board: sim-io closed by the world; lockstep cannot go on\n");
            return 0;
        }
        if (!step) {
            continue;
        }
        /* run to the end of loop(until): first what was queued for the link, then the tick itself */
        unsigned n = 0;
        while (!g_stop && avr_alive() && !step_done(until)) {
            run_one();
            if (++n >= 64) {
                n = 0;
                lockstep_uart_speed();
                uart_feed();
            }
        }
        pty_flush();
        if (g_debug) {
            fprintf(stderr, "step %u: loop_ms %u (%" PRIu64 " cycles), cycle %+.0f into the tick, udrie %d, rx left %zu\n", until,
                    g_loop_ms, g_last_loop_wall,
                    (double)(g_avr->cycle - g_first_loop_cycle) - (double)g_loop_ms * CYCLES_PER_MS,
                    !!(g_avr->data[ADDR_UCSR0B] & (1u << BIT_UDRIE0)), g_in_len - g_in_pos);
        }
        sio_send_outputs(SIMIO_STEP_DONE);
        nv_service(false);
    }
    return 0;
}

/* ---- main ----------------------------------------------------------------------------------- */

static void usage(FILE *out)
{
    fprintf(out,
            "usage: raess-avr-board [--elf FILE] --pty-link PATH [--sim-io PATH [--lockstep]]\n"
            "                       [--realtime | --fast] [--report-cycles FILE] [--nv FILE]\n"
            "  --elf FILE       the AVR image (default: firmware/build/avr/raess-fw.elf of this checkout,\n"
            "                   or $RAESS_AVR_ELF)\n"
            "  --pty-link PATH  the UNO's serial link on a new pty; PATH becomes a symlink to its slave\n"
            "  --sim-io PATH    connect to the world's sim-I/O socket (protocol/sim-io.md)\n"
            "  --lockstep       the clock advances only on STEP from sim-io\n"
            "  --realtime       pace emulated cycles to the wall clock (default)\n"
            "  --fast           run as fast as the host allows\n"
            "  --report-cycles FILE  write the cycle report (JSON) there on exit\n"
            "  --nv FILE        the EEPROM's contents: loaded at start, written back as the firmware changes them\n"
            "Exit codes: 0 clean stop (SIGTERM/SIGINT), 1 usage, 2 cannot load/open, 3 the AVR crashed.\n");
}

/* simavr's messages go to stderr (stdout carries only the "slcan pty:" line), warnings and errors only */
static void board_logger(avr_t *avr, const int level, const char *format, va_list ap)
{
    (void)avr;
    if (level <= LOG_WARNING) {
        vfprintf(stderr, format, ap);
    }
}

static const char *default_elf(void)
{
    static char path[PATH_MAX];
    const char *env = getenv("RAESS_AVR_ELF");
    if (env && *env) {
        return env;
    }
    char exe[PATH_MAX - 64];
    ssize_t n = readlink("/proc/self/exe", exe, sizeof(exe) - 1);
    if (n <= 0) {
        return NULL;
    }
    exe[n] = 0;
    char *slash = strrchr(exe, '/');
    if (slash) {
        *slash = 0;
    }
    /* <checkout>/sim/avr_board/build/raess-avr-board */
    snprintf(path, sizeof(path), "%s/../../../firmware/build/avr/raess-fw.elf", exe);
    return path;
}

static avr_uart_t *find_uart0(avr_t *avr)
{
    for (avr_io_t *io = avr->io_port; io; io = io->next) {
        if (io->kind && strcmp(io->kind, "uart") == 0 && ((avr_uart_t *)io)->name == '0') {
            return (avr_uart_t *)io;
        }
    }
    return NULL;
}

int main(int argc, char **argv)
{
    static const struct option opts[] = {{"elf", required_argument, NULL, 'e'},
                                         {"pty-link", required_argument, NULL, 'p'},
                                         {"sim-io", required_argument, NULL, 's'},
                                         {"lockstep", no_argument, NULL, 'l'},
                                         {"realtime", no_argument, NULL, 'r'},
                                         {"fast", no_argument, NULL, 'f'},
                                         {"report-cycles", required_argument, NULL, 'c'},
                                         {"nv", required_argument, NULL, 'n'},
                                         {"help", no_argument, NULL, 'h'},
                                         {NULL, 0, NULL, 0}};
    const char *elf = NULL, *pty = NULL, *simio = NULL, *report_path = NULL, *nv_path = NULL;
    int c;
    while ((c = getopt_long(argc, argv, "", opts, NULL)) != -1) {
        switch (c) {
        case 'e': elf = optarg; break;
        case 'p': pty = optarg; break;
        case 's': simio = optarg; break;
        case 'l': g_lockstep = true; break;
        case 'r': g_fast = false; break;
        case 'f': g_fast = true; break;
        case 'c': report_path = optarg; break;
        case 'n': nv_path = optarg; break;
        case 'h': usage(stdout); return 0;
        default: usage(stderr); return 1;
        }
    }
    if (optind < argc || !pty) {
        fprintf(stderr, "raess-avr-board: %s\n", optind < argc ? "unexpected argument" : "need --pty-link");
        usage(stderr);
        return 1;
    }
    if (g_lockstep && !simio) {
        fprintf(stderr, "raess-avr-board: --lockstep needs --sim-io (the world drives the clock)\n");
        return 1;
    }
    g_debug = getenv("RAESS_AVR_DEBUG") != NULL;
    if (getenv("RAESS_AVR_PROFILE")) {
        g_prof = calloc((size_t)MARKS * 0x4000u, sizeof(uint64_t));
    }
    if (!elf) {
        elf = default_elf();
    }

    struct sigaction sa;
    memset(&sa, 0, sizeof(sa));
    sa.sa_handler = on_signal;
    sigaction(SIGTERM, &sa, NULL);
    sigaction(SIGINT, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);

    avr_global_logger_set(board_logger);
    elf_firmware_t fw;
    memset(&fw, 0, sizeof(fw));
    if (!elf || access(elf, R_OK) != 0 || elf_read_firmware(elf, &fw) != 0) {
        fprintf(stderr, "raess-avr-board: cannot read the AVR image %s (make -C firmware avr)\n",
                elf ? elf : "(none)");
        return 2;
    }
    g_avr = avr_make_mcu_by_name("atmega328p");
    if (!g_avr || avr_init(g_avr) != 0) {
        fprintf(stderr, "raess-avr-board: simavr has no atmega328p\n");
        return 2;
    }
    g_avr->log = LOG_ERROR;
    avr_load_firmware(g_avr, &fw);
    g_avr->frequency = F_CPU;
    g_avr->vcc = g_avr->avcc = g_avr->aref = 5000;
    g_avr->sleep = board_sleep;
    if (nv_path && nv_open(nv_path) != 0) {
        return 2;
    }

    /* UART0: our own bridge; no usleep on UCSR0A reads, no console echo */
    uint32_t flags = 0;
    avr_ioctl(g_avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(uint32_t)(AVR_UART_FLAG_POLL_SLEEP | AVR_UART_FLAG_STDIO);
    avr_ioctl(g_avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    g_uart = find_uart0(g_avr);
    if (!g_uart) {
        fprintf(stderr, "raess-avr-board: no UART0 in simavr's atmega328p\n");
        return 2;
    }
    g_uart_in = avr_io_getirq(g_avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(g_avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), uart_out_hook,
                            NULL);
    avr_irq_register_notify(avr_io_getirq(g_avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), uart_xon_hook,
                            NULL);
    avr_irq_register_notify(avr_io_getirq(g_avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
                            uart_xoff_hook, NULL);
    /* outputs, I2C slave, markers */
    avr_irq_register_notify(avr_io_getirq(g_avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 7), pin_hook, (void *)(uintptr_t)7);
    avr_irq_register_notify(avr_io_getirq(g_avr, AVR_IOCTL_IOPORT_GETIRQ('B'), 5), pin_hook,
                            (void *)(uintptr_t)13);
    g_twi_in = avr_io_getirq(g_avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(g_avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT), twi_hook, NULL);
    avr_irq_register_notify(avr_iomem_getirq(g_avr, ADDR_GPIOR0, "gpior0", AVR_IOMEM_IRQ_ALL), mark_hook, NULL);

    int rc = 0;
    if ((simio && sio_open(simio) != 0) || pty_open(pty) != 0) {
        rc = 2;
    } else {
        apply_inputs(); /* idle inputs until the world says otherwise */
        if (g_lockstep) {
            rc = run_lockstep();
        } else {
            run_free();
        }
        if (g_avr->state == cpu_Crashed || g_avr->state == cpu_Done) {
            fprintf(stderr, "raess-avr-board: the AVR stopped (state %d) at pc 0x%04x\n", g_avr->state,
                    (unsigned)g_avr->pc);
            rc = 3;
        }
        pty_flush();
    }

    if (g_link[0]) {
        char target[256];
        ssize_t n = readlink(g_link, target, sizeof(target) - 1);
        if (n > 0) {
            target[n] = 0;
            if (strcmp(target, g_slave) == 0) {
                unlink(g_link); /* only our own link */
            }
        }
    }
    nv_service(true); /* what the firmware last wrote stays in the file */
    if (g_nv_fd >= 0) {
        close(g_nv_fd);
    }
    const char *prof_path = getenv("RAESS_AVR_PROFILE");
    if (g_prof && prof_path) {
        FILE *f = fopen(prof_path, "w");
        if (f) {
            for (unsigned m = 0; m < MARKS; m++) {
                for (unsigned w = 0; w < 0x4000u; w++) {
                    if (g_prof[m * 0x4000u + w]) {
                        fprintf(f, "%u 0x%04x %" PRIu64 "\n", m, w * 2u, g_prof[m * 0x4000u + w]);
                    }
                }
            }
            fclose(f);
        }
    }
    if (g_loop_seen) {
        report(stderr, false);
        if (report_path) {
            FILE *f = fopen(report_path, "w");
            if (f) {
                report(f, true);
                fclose(f);
            } else {
                fprintf(stderr, "raess-avr-board: --report-cycles %s: %s\n", report_path, strerror(errno));
            }
        }
    }
    if (g_out_dropped || g_sio_bad) {
        fprintf(stderr, "raess-avr-board: dropped %lu serial bytes, %lu bad sim-io packets\n", g_out_dropped,
                g_sio_bad);
    }
    if (g_pty_m >= 0) {
        close(g_pty_m);
    }
    if (g_pty_s >= 0) {
        close(g_pty_s);
    }
    if (g_sio >= 0) {
        close(g_sio);
    }
    return rc;
}
