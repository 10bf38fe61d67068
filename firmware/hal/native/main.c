/* raess-fw: the firmware as a Linux process. Parses the command line, opens the transports, then
 * runs setup() and loop() on a 1 kHz tick (free-running) or on the world's STEPs (lockstep). */
#define _GNU_SOURCE
#include <errno.h>
#include <getopt.h>
#include <signal.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "app.h"
#include "hal.h"
#include "native.h"

static volatile sig_atomic_t g_stop;

static void on_signal(int sig)
{
    (void)sig;
    g_stop = 1;
}

static void usage(FILE *out)
{
    fprintf(out,
            "usage: raess-fw [--pty-link PATH] [--can IFACE] [--sim-io PATH [--lockstep]] [--nv FILE]\n"
            "  --pty-link PATH  speak SLCAN on a new pty; PATH becomes a symlink to its slave\n"
            "  --can IFACE      speak raw SocketCAN on IFACE (e.g. vcan0)\n"
            "  --sim-io PATH    connect to the world's sim-I/O socket (protocol/sim-io.md);\n"
            "                   without it inputs are idle (ADC 512, pedals released, IMU zero)\n"
            "  --lockstep       the clock advances only on STEP from sim-io\n"
            "  --nv FILE        the EEPROM stand-in (created if absent): the authentication\n"
            "                   freshness bound survives a restart only with it\n"
            "At least one of --pty-link / --can is required.\n"
            "Exit codes: 0 clean stop (SIGTERM/SIGINT), 1 usage, 2 a transport cannot be opened.\n");
}

static void run_free(void)
{
    struct timespec next;
    clock_gettime(CLOCK_MONOTONIC, &next);
    while (!g_stop) {
        uint32_t step;
        (void)native_simio_poll(0, &step); /* STEP means nothing when free-running */
        loop();
        native_service();
        next.tv_nsec += 1000000L;
        if (next.tv_nsec >= 1000000000L) {
            next.tv_nsec -= 1000000000L;
            next.tv_sec++;
        }
        struct timespec now;
        clock_gettime(CLOCK_MONOTONIC, &now);
        if (now.tv_sec > next.tv_sec + 1) {
            next = now; /* suspended or stalled for long: restart the schedule, do not race */
        }
        /* absolute deadline: no drift, and the core sleeps between ticks */
        while (!g_stop && clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, NULL) == EINTR) {
        }
    }
}

static int run_lockstep(void)
{
    uint32_t ms = 0;
    while (!g_stop) {
        uint32_t until;
        if (!native_simio_poll(100, &until)) {
            if (native_simio_closed()) {
                fprintf(stderr, "raess-fw: sim-io closed by the world; lockstep cannot go on\n");
                return 0;
            }
            continue;
        }
        /* a STEP backwards is answered at once rather than run for 49 days */
        while ((int32_t)(until - ms) > 0 && !g_stop) {
            ms++;
            native_clock_set(ms);
            loop();
            native_service();
        }
        native_simio_step_done();
    }
    return 0;
}

int main(int argc, char **argv)
{
    static const struct option opts[] = {
        {"pty-link", required_argument, NULL, 'p'}, {"can", required_argument, NULL, 'c'},
        {"sim-io", required_argument, NULL, 's'},   {"lockstep", no_argument, NULL, 'l'},
        {"nv", required_argument, NULL, 'n'},
        {"help", no_argument, NULL, 'h'},           {NULL, 0, NULL, 0}};
    const char *pty = NULL;
    const char *can = NULL;
    const char *simio = NULL;
    const char *nv = NULL;
    bool lockstep = false;
    int c;
    while ((c = getopt_long(argc, argv, "", opts, NULL)) != -1) {
        switch (c) {
        case 'p': pty = optarg; break;
        case 'c': can = optarg; break;
        case 's': simio = optarg; break;
        case 'l': lockstep = true; break;
        case 'n': nv = optarg; break;
        case 'h': usage(stdout); return 0;
        default: usage(stderr); return 1;
        }
    }
    if (optind < argc || (!pty && !can)) {
        fprintf(stderr, "raess-fw: %s\n",
                optind < argc ? "unexpected argument" : "need --pty-link and/or --can");
        usage(stderr);
        return 1;
    }
    if (lockstep && !simio) {
        fprintf(stderr, "raess-fw: --lockstep needs --sim-io (the world drives the clock)\n");
        return 1;
    }

    struct sigaction sa;
    memset(&sa, 0, sizeof(sa));
    sa.sa_handler = on_signal; /* no SA_RESTART: the tick sleep returns at once */
    sigaction(SIGTERM, &sa, NULL);
    sigaction(SIGINT, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);

    native_clock_start(lockstep);
    int rc = 0;
    if ((nv && native_nv_open(nv) != 0) || (can && native_can_open(can) != 0) || (simio && native_simio_open(simio, lockstep) != 0) ||
        (pty && native_pty_open(pty) != 0)) {
        rc = 2;
    } else {
        setup();
        loop(); /* Arduino runs loop() right after setup(), at t = 0 */
        native_service();
        rc = lockstep ? run_lockstep() : (run_free(), 0);
    }
    native_close();
    return rc;
}
