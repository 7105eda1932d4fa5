/*
 * fc_swaying: the IMU increments of fogcompass.model.strapdown (the FogImu's delta angle / delta velocity
 * outputs) and the swaying gyrocompass of fogcompass.model.moving_base (SwayingGyrocompass), in C, with the
 * same arithmetic in the same order.
 */
#ifndef FC_SWAYING_H
#define FC_SWAYING_H

#include <stdint.h>

#include "fc_tables.h"

/* --- increments ------------------------------------------------------------------------------ */
typedef struct {
    double carry[7]; /* [has previous sample, its delta angle (3), its delta velocity (3)] */
    double acc[7];   /* running increment of the step: quaternion (4), velocity (3) */
} fc_inc;

void fc_inc_init(fc_inc *s);
/* start a step: the running increment back to the identity and 0 */
void fc_inc_begin(fc_inc *s);
/* one sample: rate [rad/s] and specific force [m/s^2], interval dt [s] */
void fc_inc_sample(fc_inc *s, const double gyro[3], const double accel[3], double dt);
/* the step's increment so far: out[0..2] delta angle [rad], out[3..5] delta velocity [m/s] */
void fc_inc_result(const fc_inc *s, double out[6]);

/* --- the swaying gyrocompass ----------------------------------------------------------------- */
#define FC_SW_IM 0
#define FC_SW_IPHI 6
#define FC_SW_IV 9
#define FC_SW_IP 12
#define FC_SW_IS 15
#define FC_SW_IB 21
#define FC_SW_ND (FC_SW_IB - FC_SW_IPHI)
#define FC_SW_GMAX (FC_MAX_GM_AXIS + 1)
#define FC_SW_NMAX (FC_SW_IB + 3 * FC_SW_GMAX + 3)

typedef struct {
    double latitude, fs, gravity, requirement;
    int64_t epoch_n;
    int gs, n; /* bias states per axis, filter size */
    double dec[3][FC_SW_GMAX], var[3][FC_SW_GMAX], rwq[3][FC_SW_GMAX], bias_p0[3][FC_SW_GMAX];
    double gw[3], aw[3], accel_bias_var[3], position_var, velocity_var;
} fc_sw_config;

typedef struct {
    double nav[23];
    int64_t ic[3]; /* samples, samples in the epoch, epochs */
    double x[FC_SW_NMAX], P[FC_SW_NMAX][FC_SW_NMAX], nis[2];
    double F[FC_SW_ND][FC_SW_NMAX], T[FC_SW_NMAX][FC_SW_NMAX]; /* scratch */
} fc_sw_stream;

typedef struct {
    double heading, heading_sigma, pitch, roll, nis;
    int valid, decided, aligned;
    int64_t epochs;
} fc_sw_result;

/* gyro and accel terms of the noise prior (per axis), latitude [rad], fs [Hz], requirement [rad], the sway
   position sigma [m], the run-to-run bias 1-sigma [deg/h] (< 0: the terms') */
void fc_sw_config_init(fc_sw_config *c, const fc_gyro_terms gyro[3], const fc_accel_terms accel[3], double latitude,
                       double fs, double requirement, double position_sigma_m, double turn_on_deg_h);
void fc_sw_reset(const fc_sw_config *c, fc_sw_stream *s);
/* one increment of m >= 1 samples */
void fc_sw_push_block(const fc_sw_config *c, fc_sw_stream *s, const double dtheta[3], const double dv[3], int64_t m);
/* 0, or -1 before the first epoch; table_angle [rad] */
int fc_sw_result_get(const fc_sw_config *c, const fc_sw_stream *s, double table_angle, fc_sw_result *r);

#endif
