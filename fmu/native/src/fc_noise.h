/*
 * fc_noise: the FOG IMU error model of fogcompass.model.noise (ImuModel), sample by sample.
 *
 * The per-sample constants are those of imu_parameters(); the random deviates come from fc_rng
 * with the layout of ImuModel (streams: white e x y z, RRW steps, accelerometer noise, then the
 * Gauss-Markov components of x, y, z; power-on draws: run-to-run gyro bias, accelerometer bias,
 * e_{-1}, initial Gauss-Markov states); every operation is the one of _compose_kernel, in order.
 */
#ifndef FC_NOISE_H
#define FC_NOISE_H

#include <stdint.h>

#include "fc_rng.h"
#include "fc_tables.h"

typedef struct {
    double dt;
    double sig_e[3], theta[3], rrw_step[3], ramp[3], quant[3], bias[3], turn_on_sigma[3], warm_amp[3], warm_tau[3];
    double gyro_m[3][3];
    int gm_start[3], gm_count[3], gm_total;
    double gm_a[FC_MAX_GM], gm_b[FC_MAX_GM], gm_sigma[FC_MAX_GM];
    double accel_sig[3], accel_bias[3], accel_turn_on_sigma[3];
    double accel_m[3][3];
    int streams;
} fc_imu_params;

typedef struct {
    uint64_t k; /* samples generated since power-on */
    double e_prev[3], rrw[3], quant_residual[3], turn_on[3], accel_turn_on[3];
    double gm_state[FC_MAX_GM];
} fc_imu_state;

/* the error terms of one profile after the FogImu overrides (IEEE Std 952 units) */
typedef struct {
    fc_gyro_terms gyro[3];
    fc_accel_terms accel[3];
    double gyro_mis_mrad[3][3], accel_mis_mrad[3][3];
} fc_imu_terms;

void fc_imu_params_init(fc_imu_params *p, const fc_imu_terms *t, double sample_rate_hz);
void fc_imu_state_init(fc_imu_state *st, const fc_imu_params *p, fc_key key);
/* one sample: true rate [rad/s] and specific force [m/s^2] -> sensed */
void fc_imu_sample(const fc_imu_params *p, fc_imu_state *st, fc_key key, const double true_gyro[3],
                   const double true_accel[3], double gyro[3], double accel[3]);

#endif
