/* The rig on the host: the nonlinear 3-DoF simulator of plant/simulator.py ported to C (Eq. 3 with
 * coupling, m g r sin(theta), X-frame motors with the first-order lag of Eq. 21-23), its parameters
 * matched to the identified models (Eq. 15, Eq. 20) as plant.simulator.sim_params does, and the IMU
 * with seeded white noise. Host only (double precision, libm). */
#ifndef QT_PLANT_H
#define QT_PLANT_H

#include <stdint.h>

#define PLANT_NX 14 /* roll, pitch, yaw, p, q, r, F1..F4, Q1..Q4 */

typedef struct {
    double ix, iy, iz;    /* [kg m^2] */
    double bx, by, bz;    /* [N m s] */
    double kx, ky;        /* m g r [N m] */
    double arm, alpha;    /* R [m], arm angle [rad] */
    double kf, tauf;      /* thrust per motor [N/PWM], lag [s] (Eq. 22) */
    double kq, tauq;      /* yaw torque of four motors per PWM [N m/PWM], lag [s] (Eq. 23) */
    double g, hover;      /* [m/s^2], [PWM] */
    double disturbance[3];/* external torques about x, y, z [N m] */
} plant_params_t;

/* The identified models b0/(s^2 + a1 s + a0) (pitch, roll) and b0/(s + a0) (yaw rate). */
typedef struct {
    double pitch[3], roll[3], yaw[2];
    double arm, alpha, kf, tauf, kq, tauq, g, hover;
} plant_models_t;

void plant_models_paper(plant_models_t *m); /* plant/rigs/paper.toml */
void plant_params(const plant_models_t *m, plant_params_t *p);
void plant_rest(const plant_params_t *p, double x[PLANT_NX]);
void plant_advance(double x[PLANT_NX], const float u[4], const plant_params_t *p, double dt);
void plant_imu(const double x[PLANT_NX], const plant_params_t *p, double accel[3], double gyro[3]);

/* A seeded generator (xorshift64*) and standard normal draws (Box-Muller). */
typedef struct { uint64_t s; int has_spare; double spare; } plant_rng_t;
void plant_rng_seed(plant_rng_t *r, uint64_t seed);
double plant_normal(plant_rng_t *r);

#endif
