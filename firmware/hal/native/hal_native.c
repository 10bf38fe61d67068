/* Native HAL: the firmware as a Linux process. Serial link = a pty speaking SLCAN, CAN = SocketCAN,
 * sensors and pins = the sim-I/O socket (protocol/sim-io.md), clock = CLOCK_MONOTONIC or lockstep. */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "hal.h"
#include "simio_wire.h"
#include "native.h"
#include "raess_config.h"

/* ---- clock ---------------------------------------------------------------------------------- */

static bool g_lockstep;
static uint32_t g_step_ms;
static struct timespec g_start;

void native_clock_start(bool lockstep)
{
    g_lockstep = lockstep;
    g_step_ms = 0;
    clock_gettime(CLOCK_MONOTONIC, &g_start);
}

void native_clock_set(uint32_t ms)
{
    g_step_ms = ms;
}

uint32_t hal_millis(void)
{
    if (g_lockstep) {
        return g_step_ms;
    }
    struct timespec now;
    clock_gettime(CLOCK_MONOTONIC, &now);
    int64_t ms = (int64_t)(now.tv_sec - g_start.tv_sec) * 1000 +
                 (now.tv_nsec - g_start.tv_nsec) / 1000000;
    return (uint32_t)ms; /* wraps like the AVR's counter */
}

/* ---- serial link: pty ---------------------------------------------------------------------- */

static int g_pty_master = -1;
static int g_pty_slave = -1; /* kept open so the master never sees EIO/HUP when the reader leaves */
static char g_pty_link[4096];
static uint8_t g_tx[4096]; /* whole lines only: a line is queued completely or dropped */
static size_t g_tx_len;
static unsigned long g_tx_dropped;

int native_pty_open(const char *link_path)
{
    int m = posix_openpt(O_RDWR | O_NOCTTY);
    if (m < 0 || grantpt(m) != 0 || unlockpt(m) != 0) {
        fprintf(stderr, "raess-fw: cannot create a pty: %s\n", strerror(errno));
        return -1;
    }
    const char *name = ptsname(m);
    if (!name) {
        fprintf(stderr, "raess-fw: ptsname: %s\n", strerror(errno));
        return -1;
    }
    char slave_name[256];
    snprintf(slave_name, sizeof(slave_name), "%s", name);
    int s = open(slave_name, O_RDWR | O_NOCTTY);
    if (s < 0) {
        fprintf(stderr, "raess-fw: open %s: %s\n", slave_name, strerror(errno));
        return -1;
    }
    struct termios tio;
    if (tcgetattr(s, &tio) == 0) {
        cfmakeraw(&tio); /* no echo, no line editing, no CR/LF translation */
        cfsetispeed(&tio, B500000);
        cfsetospeed(&tio, B500000);
        tcsetattr(s, TCSANOW, &tio);
    }
    fcntl(m, F_SETFL, fcntl(m, F_GETFL) | O_NONBLOCK);
    struct stat st;
    if (lstat(link_path, &st) == 0) {
        if (!S_ISLNK(st.st_mode)) {
            fprintf(stderr, "raess-fw: --pty-link %s exists and is not a symlink; not replacing it\n",
                    link_path);
            return -1;
        }
        unlink(link_path);
    }
    if (symlink(slave_name, link_path) != 0) {
        fprintf(stderr, "raess-fw: symlink %s -> %s: %s\n", link_path, slave_name, strerror(errno));
        return -1;
    }
    snprintf(g_pty_link, sizeof(g_pty_link), "%s", link_path);
    g_pty_master = m;
    g_pty_slave = s;
    printf("slcan pty: %s\n", slave_name);
    fflush(stdout);
    return 0;
}

static void serial_flush(void)
{
    while (g_pty_master >= 0 && g_tx_len > 0) {
        ssize_t n = write(g_pty_master, g_tx, g_tx_len);
        if (n <= 0) {
            return; /* EAGAIN: the reader is slow or absent; try again next tick */
        }
        memmove(g_tx, g_tx + n, g_tx_len - (size_t)n);
        g_tx_len -= (size_t)n;
    }
}

uint16_t hal_serial_read(uint8_t *buf, uint16_t max)
{
    if (g_pty_master < 0) {
        return 0;
    }
    ssize_t n = read(g_pty_master, buf, max);
    return n > 0 ? (uint16_t)n : 0;
}

bool hal_serial_write(const uint8_t *buf, uint16_t n)
{
    if (g_pty_master < 0) {
        return false;
    }
    if (g_tx_len + n > sizeof(g_tx)) {
        serial_flush();
        if (g_tx_len + n > sizeof(g_tx)) {
            g_tx_dropped++;
            return false;
        }
    }
    memcpy(g_tx + g_tx_len, buf, n);
    g_tx_len += n;
    serial_flush();
    return true;
}

/* ---- CAN: SocketCAN ------------------------------------------------------------------------- */

static int g_can = -1;
static unsigned long g_can_dropped;

int native_can_open(const char *iface)
{
    int s = socket(PF_CAN, SOCK_RAW, CAN_RAW);
    if (s < 0) {
        fprintf(stderr,
                "raess-fw: --can %s: cannot open a SocketCAN socket: %s%s\n", iface, strerror(errno),
                errno == EAFNOSUPPORT ? " (this kernel has no AF_CAN; use --pty-link, or run in a VM "
                                        "with vcan)"
                                      : "");
        return -1;
    }
    struct ifreq ifr;
    memset(&ifr, 0, sizeof(ifr));
    if (strlen(iface) >= sizeof(ifr.ifr_name)) {
        fprintf(stderr, "raess-fw: --can %s: interface name too long\n", iface);
        close(s);
        return -1;
    }
    strcpy(ifr.ifr_name, iface);
    if (ioctl(s, SIOCGIFINDEX, &ifr) < 0) {
        fprintf(stderr, "raess-fw: --can %s: no such interface (%s)\n", iface, strerror(errno));
        close(s);
        return -1;
    }
    struct sockaddr_can addr;
    memset(&addr, 0, sizeof(addr));
    addr.can_family = AF_CAN;
    addr.can_ifindex = ifr.ifr_ifindex;
    if (bind(s, (struct sockaddr *)&addr, sizeof(addr)) < 0) {
        fprintf(stderr, "raess-fw: --can %s: bind: %s\n", iface, strerror(errno));
        close(s);
        return -1;
    }
    fcntl(s, F_SETFL, fcntl(s, F_GETFL) | O_NONBLOCK);
    g_can = s;
    return 0;
}

bool hal_can_read(hal_frame_t *f)
{
    struct can_frame cf;
    while (g_can >= 0) {
        ssize_t n = read(g_can, &cf, sizeof(cf));
        if (n != (ssize_t)sizeof(cf)) {
            return false;
        }
        if (cf.can_id & (CAN_RTR_FLAG | CAN_ERR_FLAG)) {
            continue; /* no remote frames in the catalogue; bus errors are not frames */
        }
        memset(f, 0, sizeof(*f));
        f->ext = (cf.can_id & CAN_EFF_FLAG) ? 1u : 0u;
        f->id = cf.can_id & (f->ext ? CAN_EFF_MASK : CAN_SFF_MASK);
        f->len = cf.can_dlc > 8 ? 8 : cf.can_dlc;
        memcpy(f->data, cf.data, f->len);
        return true;
    }
    return false;
}

bool hal_can_write(const hal_frame_t *f)
{
    if (g_can < 0) {
        return false;
    }
    struct can_frame cf;
    memset(&cf, 0, sizeof(cf));
    cf.can_id = f->ext ? (f->id | CAN_EFF_FLAG) : f->id;
    cf.can_dlc = f->len;
    memcpy(cf.data, f->data, f->len);
    if (write(g_can, &cf, sizeof(cf)) != (ssize_t)sizeof(cf)) {
        g_can_dropped++; /* ENOBUFS / EAGAIN: the bus is congested; never wait */
        return false;
    }
    return true;
}

/* ---- sim-I/O: inputs, outputs, lockstep ---------------------------------------------------- */


static int g_simio = -1;
static bool g_simio_closed;
static uint8_t g_faults;
static unsigned long g_simio_bad;
static uint16_t g_adc[6] = {512, 512, 512, 512, 512, 512}; /* 512 counts = 0 N */
static uint16_t g_din = 0xFFFFu;                         /* pull-ups: pedals released = high */
static uint8_t g_imu[14];
static uint16_t g_dout;
static uint32_t g_out_sent_ms;
static bool g_out_sent_once;

static void simio_send(const uint8_t *pkt, size_t n)
{
    if (g_simio < 0) {
        return;
    }
    /* MSG_DONTWAIT: a stuck world must not stall the loop; a lost OUTPUTS is a fail-safe stop */
    if (send(g_simio, pkt, n, MSG_DONTWAIT | MSG_NOSIGNAL) < 0 && errno != EAGAIN) {
        g_faults |= HAL_FAULT_SIMIO;
    }
}

static void simio_send_outputs(uint8_t type)
{
    uint8_t pkt[SIMIO_SHORT_LEN];
    const uint32_t now = hal_millis();
    simio_pack_outputs(pkt, type, g_dout, now);
    simio_send(pkt, sizeof(pkt));
    g_out_sent_ms = now;
    g_out_sent_once = true;
}

int native_simio_open(const char *path, bool lockstep)
{
    struct sockaddr_un addr;
    memset(&addr, 0, sizeof(addr));
    addr.sun_family = AF_UNIX;
    if (strlen(path) >= sizeof(addr.sun_path)) {
        fprintf(stderr, "raess-fw: --sim-io %s: path too long for a Unix socket\n", path);
        return -1;
    }
    strcpy(addr.sun_path, path);
    int s = socket(AF_UNIX, SOCK_SEQPACKET | SOCK_CLOEXEC, 0);
    if (s < 0 || connect(s, (struct sockaddr *)&addr, sizeof(addr)) != 0) {
        fprintf(stderr, "raess-fw: --sim-io %s: cannot connect: %s\n", path, strerror(errno));
        if (s >= 0) {
            close(s);
        }
        return -1;
    }
    g_simio = s;
    uint8_t hello[SIMIO_SHORT_LEN];
    simio_pack_hello(hello, 0 /* native */, lockstep, hal_millis());
    simio_send(hello, sizeof(hello));
    return 0;
}

bool native_simio_connected(void)
{
    return g_simio >= 0;
}

bool native_simio_closed(void)
{
    return g_simio_closed;
}

static void simio_lost(void)
{
    close(g_simio);
    g_simio = -1;
    g_simio_closed = true;
    g_faults |= HAL_FAULT_SIMIO;
    /* back to idle inputs: no force, pedals released */
    for (int i = 0; i < 6; i++) {
        g_adc[i] = 512;
    }
    g_din = 0xFFFFu;
    memset(g_imu, 0, sizeof(g_imu));
}

bool native_simio_poll(int timeout_ms, uint32_t *step)
{
    if (g_simio < 0) {
        return false;
    }
    struct pollfd pfd = {g_simio, POLLIN, 0};
    if (poll(&pfd, 1, timeout_ms) <= 0) {
        return false;
    }
    for (;;) {
        uint8_t pkt[64];
        ssize_t n = recv(g_simio, pkt, sizeof(pkt), MSG_DONTWAIT | MSG_TRUNC);
        if (n < 0) {
            if (errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR) {
                simio_lost();
            }
            return false;
        }
        if (n == 0) {
            simio_lost(); /* the world closed the socket */
            return false;
        }
        simio_inputs_t in;
        const int kind = simio_parse(pkt, (size_t)n, &in, step);
        if (kind == SIMIO_INPUTS) {
            memcpy(g_adc, in.adc, sizeof(g_adc));
            g_din = in.din;
            memcpy(g_imu, in.imu, sizeof(g_imu));
        } else if (kind == SIMIO_STEP) {
            return true;
        } else {
            g_simio_bad++; /* wrong length, version or type: dropped and counted */
            g_faults |= HAL_FAULT_SIMIO;
        }
    }
}

void native_simio_step_done(void)
{
    simio_send_outputs(SIMIO_STEP_DONE);
}

/* ---- pins, ADC, I2C ------------------------------------------------------------------------- */

static uint16_t g_out_mask; /* pins configured as outputs */

void hal_pin_mode(uint8_t pin, uint8_t mode)
{
    if (pin < 16) {
        if (mode == HAL_OUTPUT) {
            g_out_mask |= (uint16_t)(1u << pin);
        } else {
            g_out_mask &= (uint16_t)~(1u << pin);
        }
    }
}

uint8_t hal_pin_read(uint8_t pin)
{
    if (pin >= 16) {
        return 0;
    }
    const uint16_t img = (g_out_mask & (1u << pin)) ? g_dout : g_din;
    return (uint8_t)((img >> pin) & 1u);
}

void hal_pin_write(uint8_t pin, uint8_t level)
{
    if (pin >= 16) {
        return;
    }
    const uint16_t old = g_dout;
    if (level) {
        g_dout |= (uint16_t)(1u << pin);
    } else {
        g_dout &= (uint16_t)~(1u << pin);
    }
    if (g_dout != old || !g_out_sent_once) {
        simio_send_outputs(SIMIO_OUTPUTS); /* on every change, at once */
    }
}

uint16_t hal_adc_read(uint8_t ch)
{
    return ch < 6 ? (uint16_t)(g_adc[ch] & 0x3FFu) : 0;
}

#define IMU_ADDR 0x68u
#define IMU_REG_WHO_AM_I 0x75u

/* The IMU's other registers (configuration: PWR_MGMT_1, ACCEL_CONFIG, GYRO_CONFIG, ...) read back what
 * was written; the data registers 0x3B..0x48 come from sim-I/O INPUTS. */
static uint8_t g_imu_cfg[128];

int hal_i2c_read(uint8_t addr, uint8_t reg, uint8_t *buf, uint8_t n)
{
    if (addr != IMU_ADDR) {
        return -1; /* nobody answers that address */
    }
    for (uint8_t i = 0; i < n; i++) {
        const unsigned r = ((unsigned)reg + i) & 0x7Fu;
        if (r >= 0x3Bu && r <= 0x48u) {
            buf[i] = g_imu[r - 0x3Bu];
        } else if (r == IMU_REG_WHO_AM_I) {
            buf[i] = 0x68;
        } else {
            buf[i] = g_imu_cfg[r];
        }
    }
    return 0;
}

int hal_i2c_write(uint8_t addr, uint8_t reg, const uint8_t *buf, uint8_t n)
{
    if (addr != IMU_ADDR) {
        return -1;
    }
    for (uint8_t i = 0; i < n; i++) {
        g_imu_cfg[((unsigned)reg + i) & 0x7Fu] = buf[i]; /* accepted; no effect on the data */
    }
    return 0;
}

void hal_mark(uint8_t m)
{
    (void)m; /* natively the benchmark times the cores directly (firmware/tests/py/bench_filter.py) */
}

uint8_t hal_faults(void)
{
    return g_faults;
}

/* ---- non-volatile store: a file (EEPROM stand-in) ------------------------------------------- */

static uint8_t g_nv[HAL_NV_SIZE];
static int g_nv_fd = -1;
static bool g_nv_loaded;

int native_nv_open(const char *path)
{
    memset(g_nv, 0xFF, sizeof(g_nv)); /* a blank EEPROM reads 0xFF */
    g_nv_fd = open(path, O_RDWR | O_CREAT | O_CLOEXEC, 0600);
    if (g_nv_fd < 0) {
        fprintf(stderr, "raess-fw: --nv %s: %s\n", path, strerror(errno));
        return -1;
    }
    const ssize_t n = pread(g_nv_fd, g_nv, sizeof(g_nv), 0);
    if (n < 0) {
        fprintf(stderr, "raess-fw: --nv %s: cannot read: %s\n", path, strerror(errno));
        return -1;
    }
    if ((size_t)n < sizeof(g_nv) && pwrite(g_nv_fd, g_nv + n, sizeof(g_nv) - (size_t)n, n) < 0) {
        fprintf(stderr, "raess-fw: --nv %s: cannot write: %s\n", path, strerror(errno));
        return -1;
    }
    g_nv_loaded = true;
    return 0;
}

uint8_t hal_nv_read(uint16_t addr)
{
    if (!g_nv_loaded) {
        /* without --nv the freshness bound lives only as long as the process: say so once */
        memset(g_nv, 0xFF, sizeof(g_nv));
        g_nv_loaded = true;
        fprintf(stderr, "raess-fw: no --nv file: authentication freshness does not survive a restart\n");
    }
    return addr < HAL_NV_SIZE ? g_nv[addr] : 0xFFu;
}

void hal_nv_write(uint16_t addr, uint8_t value)
{
    if (addr >= HAL_NV_SIZE) {
        return;
    }
    g_nv[addr] = value;
    /* written through at once: a killed process keeps what it wrote (the kernel has it) */
    if (g_nv_fd >= 0 && pwrite(g_nv_fd, &value, 1, addr) != 1) {
        g_faults |= HAL_FAULT_NV;
    }
}

bool hal_nv_ready(void)
{
    return true;
}

/* ---- housekeeping --------------------------------------------------------------------------- */

void native_service(void)
{
    serial_flush();
    if (g_simio >= 0 && (uint32_t)(hal_millis() - g_out_sent_ms) >= RAESS_CFG_SIM_IO_OUTPUT_REFRESH_MS) {
        simio_send_outputs(SIMIO_OUTPUTS); /* so that its absence means something */
    }
}

void native_close(void)
{
    if (g_pty_link[0]) {
        char target[256];
        ssize_t n = readlink(g_pty_link, target, sizeof(target) - 1);
        if (n > 0) {
            target[n] = 0;
            const char *mine = ptsname(g_pty_master);
            if (mine && strcmp(mine, target) == 0) {
                unlink(g_pty_link); /* only our own link: another instance may have replaced it */
            }
        }
    }
    if (g_tx_dropped || g_can_dropped || g_simio_bad) {
        fprintf(stderr, "raess-fw: dropped %lu serial / %lu CAN frames, %lu bad sim-io packets\n",
                g_tx_dropped, g_can_dropped, g_simio_bad);
    }
    if (g_nv_fd >= 0) {
        close(g_nv_fd);
    }
    if (g_pty_master >= 0) {
        close(g_pty_master);
    }
    if (g_pty_slave >= 0) {
        close(g_pty_slave);
    }
    if (g_can >= 0) {
        close(g_can);
    }
    if (g_simio >= 0) {
        close(g_simio);
    }
}
