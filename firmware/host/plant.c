/* The rig on the host (see plant.h): plant/simulator.py's dynamics, RK4 at 5 ms sub-steps. */
#include "plant.h"

#include <math.h>
#include <string.h>

void plant_models_paper(plant_models_t *m)
{
    const double pitch[3] = {60.0, 3.3, 13.6}; /* Eq. 15 */
    memcpy(m->pitch, pitch, sizeof pitch);
    memcpy(m->roll, pitch, sizeof pitch);
    m->yaw[0] = 306.0; /* Eq. 20 */
    m->yaw[1] = 1.196;
    m->arm = 0.225;
    m->alpha = 0.785;
    m->kf = 0.03;
    m->tauf = 0.1;
    m->kq = 0.0006;
    m->tauq = 0.1;
    m->g = 9.81;
    m->hover = 90.0;
}

void plant_params(const plant_models_t *m, plant_params_t *p)
{
    /* (4 R' / I) / (s^2 + (b/I) s + k/I) = b0 / (s^2 + a1 s + a0), R' = R cos(alpha) (pitch), sin (roll) */
    memset(p, 0, sizeof *p);
    p->iy = 4.0 * m->arm * cos(m->alpha) / m->pitch[0];
    p->by = m->pitch[1] * p->iy;
    p->ky = m->pitch[2] * p->iy;
    p->ix = 4.0 * m->arm * sin(m->alpha) / m->roll[0];
    p->bx = m->roll[1] * p->ix;
    p->kx = m->roll[2] * p->ix;
    p->iz = 1.0 / m->yaw[0]; /* (1/I_z) / (s + b_z/I_z), Eq. 19 */
    p->bz = m->yaw[1] / m->yaw[0];
    p->arm = m->arm;
    p->alpha = m->alpha;
    p->kf = m->kf;
    p->tauf = m->tauf;
    p->kq = m->kq;
    p->tauq = m->tauq;
    p->g = m->g;
    p->hover = m->hover;
}

void plant_rest(const plant_params_t *p, double x[PLANT_NX])
{
    memset(x, 0, PLANT_NX * sizeof x[0]);
    for (int i = 0; i < 4; ++i) {
        x[6 + i] = p->kf * (0.0 - p->hover);
        x[10 + i] = p->kq / 4.0 * (0.0 - p->hover);
    }
}

static void dynamics(const double *x, const double *u, const plant_params_t *p, double *dx)
{
    double phi = x[0], theta = x[1], pr = x[3], q = x[4], r = x[5];
    const double *f = x + 6, *qm = x + 10;
    double sp = sin(phi), cp = cos(phi), st = sin(theta), ct = cos(theta);
    double l = p->arm * sin(p->alpha) * (f[1] + f[2] - f[0] - f[3]) - p->bx * pr - p->kx * sp * ct + p->disturbance[0];
    double m = p->arm * cos(p->alpha) * (f[0] + f[1] - f[2] - f[3]) - p->by * q - p->ky * st + p->disturbance[1];
    double n = qm[0] - qm[1] + qm[2] - qm[3] - p->bz * r + p->disturbance[2];
    double turn = q * sp + r * cp;
    dx[0] = pr + turn * st / ct;
    dx[1] = q * cp - r * sp;
    dx[2] = turn / ct;
    dx[3] = ((p->iy - p->iz) * q * r + l) / p->ix;
    dx[4] = ((p->iz - p->ix) * pr * r + m) / p->iy;
    dx[5] = ((p->ix - p->iy) * pr * q + n) / p->iz;
    for (int i = 0; i < 4; ++i) {
        double dev = fmin(fmax(u[i], 0.0), 180.0) - p->hover;
        dx[6 + i] = (p->kf * dev - f[i]) / p->tauf;
        dx[10 + i] = (p->kq / 4.0 * dev - qm[i]) / p->tauq;
    }
}

void plant_advance(double x[PLANT_NX], const float u[4], const plant_params_t *p, double dt)
{
    double ud[4], k1[PLANT_NX], k2[PLANT_NX], k3[PLANT_NX], k4[PLANT_NX], t[PLANT_NX];
    int n = (int)ceil(dt / 0.005 - 1e-9);
    double h;
    if (n < 1) n = 1;
    h = dt / n;
    for (int i = 0; i < 4; ++i) ud[i] = u[i] == u[i] ? u[i] : 0.0;
    for (int s = 0; s < n; ++s) {
        dynamics(x, ud, p, k1);
        for (int i = 0; i < PLANT_NX; ++i) t[i] = x[i] + h / 2 * k1[i];
        dynamics(t, ud, p, k2);
        for (int i = 0; i < PLANT_NX; ++i) t[i] = x[i] + h / 2 * k2[i];
        dynamics(t, ud, p, k3);
        for (int i = 0; i < PLANT_NX; ++i) t[i] = x[i] + h * k3[i];
        dynamics(t, ud, p, k4);
        for (int i = 0; i < PLANT_NX; ++i) x[i] += h / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
    }
}

void plant_imu(const double x[PLANT_NX], const plant_params_t *p, double accel[3], double gyro[3])
{
    /* the pivot does not move: specific force is minus gravity in body FRD axes */
    accel[0] = p->g * sin(x[1]);
    accel[1] = -p->g * sin(x[0]) * cos(x[1]);
    accel[2] = -p->g * cos(x[0]) * cos(x[1]);
    for (int i = 0; i < 3; ++i) gyro[i] = x[3 + i];
}

void plant_rng_seed(plant_rng_t *r, uint64_t seed)
{
    r->s = seed * 0x9E3779B97F4A7C15ull + 1u;
    r->has_spare = 0;
}

static double uniform(plant_rng_t *r)
{
    r->s ^= r->s >> 12;
    r->s ^= r->s << 25;
    r->s ^= r->s >> 27;
    return ((double)((r->s * 2685821657736338717ull) >> 11) + 0.5) / 9007199254740992.0; /* (0, 1) */
}

double plant_normal(plant_rng_t *r)
{
    if (r->has_spare) {
        r->has_spare = 0;
        return r->spare;
    }
    double u = uniform(r), v = uniform(r), rad = sqrt(-2.0 * log(u));
    r->spare = rad * sin(2.0 * M_PI * v);
    r->has_spare = 1;
    return rad * cos(2.0 * M_PI * v);
}
