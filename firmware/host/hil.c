/* Hardware in the loop on the host: the firmware's portable core (firmware/core) on the simulated rig
 * (plant.c), behind a pseudo-terminal that `tune deploy --port` opens as if it were the Due's USB port.
 *
 *   hil [--seed N] [--no-noise] [--watchdog-ms MS] [--hw-watchdog-ms MS] [--duration S]
 *       [--log FILE] [--inject KIND@SECONDS ...] [--pitch B0,A1,A0] [--roll B0,A1,A0] [--yaw B0,A0]
 *       [--arm R] [--arm-angle RAD] [--thrust K,TAU] [--torque K,TAU] [--hover PWM]
 *
 * It prints the pty's path on the first line of stdout, then serves in real time, every 10 ms: the
 * plant advances with the outputs held since the last tick, the IMU is read (the sample goes through
 * the MPU-6050 byte format and the core's scaling), and the core ticks; bytes from the PC are handed
 * to the core as they arrive. Faults, KIND@SECONDS after the first ARM:
 *   silence  the link dies both ways (nothing read or sent); the core runs on
 *   corrupt  one byte flipped in every other frame sent, for 0.5 s
 *   imu      every IMU read fails from then on
 *   reboot   the core restarts (a brown-out): outputs 0, DISARMED, fault BOOT, seq from 0
 *   freeze   the core hangs with its outputs held until the hardware watchdog restarts it
 *            (--hw-watchdog-ms 0: no hardware watchdog, frozen for good)
 *   nostatus the periodic STATUS stops (a firmware bug); SENSOR frames and state changes go on
 * The log (CSV, one row per tick) has the rig's state, fault and motor outputs [PWM]. SIGTERM or
 * SIGINT ends it (exit 0). */
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/select.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "../core/qt_rig.h"
#include "hil_rig.h"
#include "plant.h"

#define MAX_INJECT 8
#define CORRUPT_FOR 0.5

typedef struct { char kind[16]; double at; int fired; } inject_t;

static volatile sig_atomic_t stop;
static void on_signal(int sig) { (void)sig; stop = 1; }

typedef struct {
    int fd;
    int silent;
    int corrupt;
    unsigned long frames;
} link_t;

static void link_write(void *ctx, const uint8_t *bytes, size_t n)
{
    link_t *l = ctx;
    uint8_t copy[QT_MAX_FRAME];
    if (l->silent || l->fd < 0) return;
    if (l->corrupt && (l->frames++ % 2u) == 0 && n <= sizeof copy) {
        memcpy(copy, bytes, n);
        copy[n / 2] ^= 0xFFu;
        bytes = copy;
    }
    ssize_t w = write(l->fd, bytes, n); /* nobody reading and the buffer full: lost, as on a line */
    (void)w;
}

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

static void usage(const char *what)
{
    fprintf(stderr, "hil: %s (see the comment at the top of firmware/host/hil.c)\n", what);
    exit(2);
}

static void drain(int fd)
{
    uint8_t buf[512];
    while (read(fd, buf, sizeof buf) > 0) {
    }
}

int main(int argc, char **argv)
{
    plant_models_t models;
    plant_params_t params;
    inject_t inject[MAX_INJECT];
    int injections = 0, noise = 1;
    unsigned long seed = 0;
    double duration = 0.0, hw_watchdog = 0.25;
    const char *log_path = NULL;
    qt_config_t cfg;

    plant_models_paper(&models);
    qt_config_default(&cfg);
    memcpy(cfg.name, "quadtune-hil", 12);
    for (int i = 1; i < argc; ++i) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--no-noise")) { noise = 0; continue; }
        if (!v) usage("an option without its value");
        ++i;
        if (!strcmp(a, "--seed")) seed = strtoul(v, NULL, 10);
        else if (!strcmp(a, "--duration")) duration = atof(v);
        else if (!strcmp(a, "--log")) log_path = v;
        else if (!strcmp(a, "--watchdog-ms")) cfg.watchdog_us = (uint32_t)(atof(v) * 1000.0);
        else if (!strcmp(a, "--hw-watchdog-ms")) hw_watchdog = atof(v) / 1000.0;
        else if (hil_model_option(&models, a, v)) {}
        else if (!strcmp(a, "--inject") && injections < MAX_INJECT) {
            const char *at = strchr(v, '@');
            if (!at || at - v >= 16) usage("--inject expects KIND@SECONDS");
            memset(&inject[injections], 0, sizeof inject[0]);
            memcpy(inject[injections].kind, v, (size_t)(at - v));
            inject[injections++].at = atof(at + 1);
        } else usage(a);
    }
    plant_params(&models, &params);

    int master = posix_openpt(O_RDWR | O_NOCTTY);
    if (master < 0 || grantpt(master) || unlockpt(master)) { perror("hil: pty"); return 1; }
    const char *path = ptsname(master);
    int slave = open(path, O_RDWR | O_NOCTTY); /* held open: the master never sees a hang-up */
    struct termios tio;
    if (slave < 0 || tcgetattr(slave, &tio)) { perror("hil: pty slave"); return 1; }
    cfmakeraw(&tio); /* a byte pipe like a USB CDC port: no echo, no line discipline */
    tcsetattr(slave, TCSANOW, &tio);
    fcntl(master, F_SETFL, fcntl(master, F_GETFL) | O_NONBLOCK);
    printf("%s\n", path);
    fflush(stdout);
    signal(SIGTERM, on_signal);
    signal(SIGINT, on_signal);

    FILE *log = log_path ? fopen(log_path, "w") : NULL;
    if (log_path && !log) { perror(log_path); return 1; }
    if (log) fprintf(log, "t,state,fault,m1,m2,m3,m4,roll,pitch,yaw_rate,rx_crc_errors,event\n");

    qt_imu_cal_t cal;
    hil_imu_cal(&params, &cal);
    link_t link = {master, 0, 0, 0};
    qt_rig_t rig;
    plant_rng_t rng;
    double x[PLANT_NX];
    float applied[4] = {0, 0, 0, 0};
    plant_rng_seed(&rng, seed);
    plant_rest(&params, x);

    const double period = (double)cfg.sample_period_us * 1e-6;
    const uint32_t clock0 = 1000000u; /* the rig's micros() at the HIL's start */
    double start = now_s(), armed_at = NAN, frozen_until = -1.0;
    long tick = 0, served = -1;
    int imu_dead = 0, no_status = 0;
    qt_rig_init(&rig, &cfg, link_write, &link, clock0);

    while (!stop) {
        double deadline = start + (double)tick * period, t;
        /* until the deadline: hand the PC's bytes to the core as they arrive */
        while (!stop && (t = now_s()) < deadline) {
            fd_set fds;
            FD_ZERO(&fds);
            FD_SET(master, &fds);
            double wait = deadline - t;
            struct timeval tv = {(time_t)wait, (suseconds_t)((wait - floor(wait)) * 1e6)};
            if (select(master + 1, &fds, NULL, NULL, &tv) > 0 && !link.silent && now_s() >= frozen_until) {
                uint8_t buf[512];
                ssize_t n;
                while ((n = read(master, buf, sizeof buf)) > 0) /* received before the tick it precedes */
                    qt_rig_receive(&rig, buf, (size_t)n, clock0 + (uint32_t)((fmin(now_s(), deadline) - start) * 1e6));
            } else if (link.silent || now_s() < frozen_until) {
                struct timespec nap = {0, 1000000}; /* the bytes stay unread: nobody serves the port */
                nanosleep(&nap, NULL);
            }
        }
        if (stop) break;
        t = now_s() - start;
        if (duration > 0.0 && t >= duration) break;
        uint32_t now_us = clock0 + (uint32_t)((double)tick * period * 1e6);
        /* the motors ran with the outputs held since the last tick, for every period since */
        if (served >= 0) plant_advance(x, applied, &params, (double)(tick - served) * period);
        served = tick;
        if (isnan(armed_at) && rig.state == QT_ARMED) armed_at = t;
        const char *event = "";
        link.corrupt = 0;
        for (int k = 0; k < injections; ++k) {
            inject_t *in = &inject[k];
            double since = t - armed_at;
            if (isnan(armed_at) || since < in->at) continue;
            if (!strcmp(in->kind, "corrupt")) link.corrupt = since < in->at + CORRUPT_FOR;
            if (in->fired) continue;
            in->fired = 1;
            event = in->kind;
            if (!strcmp(in->kind, "silence")) link.silent = 1;
            else if (!strcmp(in->kind, "imu")) imu_dead = 1;
            else if (!strcmp(in->kind, "reboot")) { drain(master); qt_rig_init(&rig, &cfg, link_write, &link, now_us); }
            else if (!strcmp(in->kind, "freeze")) frozen_until = hw_watchdog > 0.0 ? now_s() + hw_watchdog : INFINITY;
            else if (!strcmp(in->kind, "nostatus")) no_status = 1;
        }
        if (frozen_until > 0.0 && now_s() >= frozen_until) { /* the SAM3X watchdog resets the board */
            frozen_until = -1.0;
            drain(master);
            qt_rig_init(&rig, &cfg, link_write, &link, now_us);
            event = "hardware-watchdog-reset";
        }
        if (frozen_until < 0.0) {
            qt_sample_t sample;
            hil_imu_sample(x, &params, &rng, noise, &cal, now_us, &sample);
            if (no_status) rig.last_status_us = now_us; /* never due: only state changes are reported */
            qt_rig_tick(&rig, imu_dead ? NULL : &sample, now_us);
        }
        memcpy(applied, rig.output, sizeof applied);
        if (log) {
            fprintf(log, "%.4f,%u,%u,%.3f,%.3f,%.3f,%.3f,%.5f,%.5f,%.5f,%u,%s\n", t, rig.state, rig.fault,
                    (double)rig.output[0], (double)rig.output[1], (double)rig.output[2], (double)rig.output[3],
                    x[0], x[1], x[5], rig.rx.crc_errors, event);
            fflush(log);
        }
        long next = (long)floor((now_s() - start) / period) + 1;
        tick = next > tick + 1 ? next : tick + 1;
    }
    if (log) fclose(log);
    close(slave);
    close(master);
    return 0;
}
