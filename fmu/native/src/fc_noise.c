/* fc_noise: ImuModel of fogcompass.model.noise (see fc_noise.h). */
#include "fc_noise.h"

#include <math.h>
#include <string.h>

#define STREAM_WHITE 0
#define STREAM_RRW 3
#define STREAM_ACCEL 6
#define STREAM_GM 9

static void sensor_matrix(double m[3][3], const double mis_mrad[3][3], const double sf_ppm[3])
{
    int i, j;
    for (i = 0; i < 3; ++i)
        for (j = 0; j < 3; ++j)
            m[i][j] = (i == j) ? 1.0 + sf_ppm[i] * FC_PPM : mis_mrad[i][j] * FC_MRAD;
}

void fc_imu_params_init(fc_imu_params *p, const fc_imu_terms *t, double fs)
{
    int ax, j, noisy = 0;
    double sf[3];
    memset(p, 0, sizeof(*p));
    p->dt = 1.0 / fs;
    for (ax = 0; ax < 3; ++ax) {
        const fc_gyro_terms *x = &t->gyro[ax];
        p->sig_e[ax] = x->arw_deg_sqrt_h * FC_DEG_PER_SQRT_H * sqrt(fs) / (1.0 + x->ma1_theta);
        p->theta[ax] = x->ma1_theta;
        p->rrw_step[ax] = x->rrw_deg_h_sqrt_h * FC_DEG_PER_H_PER_SQRT_H * sqrt(p->dt);
        p->ramp[ax] = x->rate_ramp_deg_h_h * FC_DEG_PER_H_PER_H;
        p->quant[ax] = x->quantization_arcsec * FC_ARCSEC * sqrt(12.0);
        p->bias[ax] = x->bias_deg_h * FC_DEG_PER_H;
        p->turn_on_sigma[ax] = x->turn_on_bias_sigma_deg_h * FC_DEG_PER_H;
        p->warm_amp[ax] = x->warmup_drift_deg_h * FC_DEG_PER_H;
        p->warm_tau[ax] = x->warmup_time_constant_s;
        sf[ax] = x->scale_factor_ppm;
        p->gm_start[ax] = p->gm_total;
        if (x->bias_instability_deg_h > 0) {
            for (j = 0; j < x->flicker_count && p->gm_total < FC_MAX_GM; ++j) {
                double s = x->bias_instability_deg_h * FC_DEG_PER_H * x->flicker_sigma_factors[j];
                double a = exp(-p->dt / x->flicker_times_s[j]);
                p->gm_a[p->gm_total] = a;
                p->gm_b[p->gm_total] = s * sqrt(1.0 - a * a);
                p->gm_sigma[p->gm_total] = s;
                p->gm_total++;
            }
        }
        p->gm_count[ax] = p->gm_total - p->gm_start[ax];
        if (p->sig_e[ax] != 0 || p->rrw_step[ax] != 0 || p->turn_on_sigma[ax] != 0)
            noisy = 1;
    }
    sensor_matrix(p->gyro_m, t->gyro_mis_mrad, sf);
    for (ax = 0; ax < 3; ++ax) {
        const fc_accel_terms *a = &t->accel[ax];
        p->accel_sig[ax] = a->vrw_m_s_sqrt_h * FC_M_S_PER_SQRT_H * sqrt(fs);
        p->accel_bias[ax] = a->bias_m_s2;
        p->accel_turn_on_sigma[ax] = a->bias_sigma_m_s2;
        sf[ax] = a->scale_factor_ppm;
        if (p->accel_sig[ax] != 0 || p->accel_turn_on_sigma[ax] != 0)
            noisy = 1;
    }
    sensor_matrix(p->accel_m, t->accel_mis_mrad, sf);
    if (p->gm_total > 0)
        noisy = 1;
    p->streams = noisy ? STREAM_GM + p->gm_total : 0;
}

void fc_imu_state_init(fc_imu_state *st, const fc_imu_params *p, fc_key key)
{
    double z[STREAM_GM + FC_MAX_GM];
    int i;
    memset(st, 0, sizeof(*st));
    if (p->streams == 0)
        return;
    fc_rng_normals(key, FC_RNG_POWER_ON, 0, 0, p->streams, z);
    for (i = 0; i < 3; ++i) {
        st->turn_on[i] = p->turn_on_sigma[i] * z[0 + i];
        st->accel_turn_on[i] = p->accel_turn_on_sigma[i] * z[3 + i];
        st->e_prev[i] = z[6 + i];
    }
    for (i = 0; i < p->gm_total; ++i)
        st->gm_state[i] = p->gm_sigma[i] * z[STREAM_GM + i];
}

void fc_imu_sample(const fc_imu_params *p, fc_imu_state *st, fc_key key, const double wg[3], const double fa[3],
                   double gyro[3], double accel[3])
{
    double w[STREAM_GM + FC_MAX_GM];
    double err[3];
    double t = (double)st->k * p->dt;
    int ax, r, j;
    int have = p->streams > 0;
    if (have)
        fc_rng_normals(key, FC_RNG_SAMPLE, st->k, 0, p->streams, w);
    for (ax = 0; ax < 3; ++ax) {
        double y = 0.0;
        if (have) {
            double e = w[STREAM_WHITE + ax];
            y = p->sig_e[ax] * (e + p->theta[ax] * st->e_prev[ax]);
            st->e_prev[ax] = e;
            st->rrw[ax] = st->rrw[ax] + p->rrw_step[ax] * w[STREAM_RRW + ax];
            y = y + st->rrw[ax];
            for (j = p->gm_start[ax]; j < p->gm_start[ax] + p->gm_count[ax]; ++j) {
                st->gm_state[j] = p->gm_a[j] * st->gm_state[j] + p->gm_b[j] * w[STREAM_GM + j];
                y = y + st->gm_state[j];
            }
        }
        y = y + ((p->bias[ax] + st->turn_on[ax]) + p->ramp[ax] * t);
        if (p->warm_amp[ax] != 0.0)
            y = y + p->warm_amp[ax] * exp(-t / p->warm_tau[ax]);
        err[ax] = y;
    }
    for (r = 0; r < 3; ++r) {
        double rate = (p->gyro_m[r][0] * wg[0] + p->gyro_m[r][1] * wg[1]) + p->gyro_m[r][2] * wg[2];
        double f;
        rate = rate + err[r];
        if (p->quant[r] != 0.0) {
            double q = p->quant[r];
            double angle = st->quant_residual[r] + rate * p->dt;
            double c = nearbyint(angle / q);
            rate = c * q / p->dt;
            st->quant_residual[r] = angle - c * q;
        }
        gyro[r] = rate;
        f = (p->accel_m[r][0] * fa[0] + p->accel_m[r][1] * fa[1]) + p->accel_m[r][2] * fa[2];
        f = (f + p->accel_bias[r]) + st->accel_turn_on[r];
        if (have)
            f = f + p->accel_sig[r] * w[STREAM_ACCEL + r];
        accel[r] = f;
    }
    st->k += 1;
}
