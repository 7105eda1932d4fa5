/*
 * Test-only entry points into the native core (tests/test_native_core.py loads them with ctypes):
 * the deviates of fc_rng and the IMU model of fc_noise for an error model given term by term.
 */
#include <stdint.h>
#include <string.h>

#include "fc_noise.h"
#include "fc_rng.h"

int fc_test_max_gm_axis(void) { return FC_MAX_GM_AXIS; }

void fc_test_normals(uint64_t seed, uint32_t domain, uint64_t k0, int64_t count, int s_lo, int s_hi, double *out)
{
    fc_key key = fc_rng_key(seed);
    int64_t t;
    for (t = 0; t < count; ++t)
        fc_rng_normals(key, domain, k0 + (uint64_t)t, s_lo, s_hi, out + t * (s_hi - s_lo));
}

/* gyro: 3 x 11 terms in the order of fc_gyro_terms; flicker factors and times: 3 x FC_MAX_GM_AXIS; accel: 3 x 4 */
void fc_test_imu(const double *gyro, const int *flicker_count, const double *flicker_factors,
                 const double *flicker_times, const double *accel, const double *gyro_mis, const double *accel_mis,
                 double fs, uint64_t seed, int64_t n, const double *true_gyro, const double *true_accel,
                 double *gyro_out, double *accel_out)
{
    fc_imu_terms t;
    fc_imu_params p;
    fc_imu_state st;
    fc_key key = fc_rng_key(seed);
    int ax, j;
    int64_t k;
    memset(&t, 0, sizeof(t));
    for (ax = 0; ax < 3; ++ax) {
        const double *g = gyro + 11 * ax;
        fc_gyro_terms *x = &t.gyro[ax];
        x->arw_deg_sqrt_h = g[0];
        x->ma1_theta = g[1];
        x->bias_instability_deg_h = g[2];
        x->rrw_deg_h_sqrt_h = g[3];
        x->rate_ramp_deg_h_h = g[4];
        x->quantization_arcsec = g[5];
        x->bias_deg_h = g[6];
        x->turn_on_bias_sigma_deg_h = g[7];
        x->warmup_drift_deg_h = g[8];
        x->warmup_time_constant_s = g[9];
        x->scale_factor_ppm = g[10];
        x->flicker_count = flicker_count[ax];
        for (j = 0; j < FC_MAX_GM_AXIS; ++j) {
            x->flicker_sigma_factors[j] = flicker_factors[ax * FC_MAX_GM_AXIS + j];
            x->flicker_times_s[j] = flicker_times[ax * FC_MAX_GM_AXIS + j];
        }
        t.accel[ax].vrw_m_s_sqrt_h = accel[4 * ax + 0];
        t.accel[ax].bias_m_s2 = accel[4 * ax + 1];
        t.accel[ax].bias_sigma_m_s2 = accel[4 * ax + 2];
        t.accel[ax].scale_factor_ppm = accel[4 * ax + 3];
        for (j = 0; j < 3; ++j) {
            t.gyro_mis_mrad[ax][j] = gyro_mis[3 * ax + j];
            t.accel_mis_mrad[ax][j] = accel_mis[3 * ax + j];
        }
    }
    fc_imu_params_init(&p, &t, fs);
    fc_imu_state_init(&st, &p, key);
    for (k = 0; k < n; ++k)
        fc_imu_sample(&p, &st, key, true_gyro + 3 * k, true_accel + 3 * k, gyro_out + 3 * k, accel_out + 3 * k);
}
