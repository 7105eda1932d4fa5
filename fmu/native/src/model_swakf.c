/* Native Swakf FMU: fogcompass.fmu.swakf_fmu on fc_kalman (OKF/SWAKF on three gyro channels). */
#include <math.h>
#include <string.h>

#include "fc_fmi.h"
#include "fc_kalman.h"
#include "fc_tables.h"
#include "fc_vars.h"

static const int gyro_in[3] = {VR_gyro_x_deg_h, VR_gyro_y_deg_h, VR_gyro_z_deg_h};

typedef struct {
    fc_kf_config cfg;
    fc_kf_state st;
} swakf_model;

static int configure(fc_inst *in, swakf_model *m)
{
    double fs = in->r[VR_sample_rate_hz], window = in->r[VR_window_s];
    double bytes;
    if (!(window * fs >= 1.5)) {
        fc_log(in, fmi2Error, "window_s = %g s is less than 2 samples at sample_rate_hz = %g", window, fs);
        return -1;
    }
    if (fc_kf_config_from_noise(&m->cfg, in->r[VR_arw_deg_sqrt_h] * FC_DEG_PER_SQRT_H, fs, in->r[VR_ma1_theta],
                                strcmp(in->s[VR_method], "swakf") == 0, in->r[VR_start_s], window,
                                strcmp(in->s[VR_q_scaling], "per_sample") == 0,
                                strcmp(in->s[VR_residual], "prior") == 0) != 0) {
        fc_log(in, fmi2Error, "window_s = %g s is less than 2 samples at sample_rate_hz = %g", window, fs);
        return -1;
    }
    bytes = 8.0 * (double)m->cfg.n_window * FC_KF_CHANNELS;
    if (bytes > FC_MEMORY_BUDGET_BYTES) {
        fc_log(in, fmi2Error,
               "window_s = %g s at %g Hz needs %.0f MiB for the Sage window, more than the %.0f MiB budget", window,
               fs, bytes / 1048576.0, FC_MEMORY_BUDGET_BYTES / 1048576.0);
        return -1;
    }
    m->st.buf = (double *)fc_alloc(in, sizeof(double) * (size_t)m->cfg.n_window * FC_KF_CHANNELS);
    if (!m->st.buf) {
        fc_log(in, fmi2Error, "out of memory for the Sage window of %lld samples", (long long)m->cfg.n_window);
        return -1;
    }
    fc_kf_reset(&m->st, &m->cfg);
    return 0;
}

fmi2Status fc_model_exit_init(fc_inst *in)
{
    swakf_model *m;
    m = (swakf_model *)fc_model_new(in, sizeof(swakf_model));
    if (!m)
        return fmi2Error;
    return configure(in, m) == 0 ? fmi2OK : fmi2Error;
}

void fc_model_init_outputs(fc_inst *in) { (void)in; } /* nothing before the first step */

fmi2Status fc_model_do_step(fc_inst *in, double t, double h)
{
    swakf_model *m = (swakf_model *)in->model;
    double z[3], fsum[3] = {0.0, 0.0, 0.0}, rsum[3] = {0.0, 0.0, 0.0};
    char buf[64];
    int i, mm;
    int64_t k;
    (void)h;
    for (i = 0; i < 3; ++i) {
        if (!isfinite(in->r[gyro_in[i]])) {
            in->iv[VR_filter_ok] = 0;
            fc_log(in, fmi2Error, "input %s = %s at t = %g s is not finite", fc_vars[gyro_in[i]].name,
                   fc_fmt_value(in, gyro_in[i], buf, sizeof(buf)), t);
            return fmi2Error;
        }
        z[i] = in->r[gyro_in[i]] * FC_DEG_PER_H;
    }
    mm = in->iv[VR_samples_in_step];
    if (mm <= 0)
        return fmi2OK;
    {
        double tt = t + h;
        int64_t due = FC_SAMPLES_DUE(tt, in->t0, in->r[VR_sample_rate_hz]);
        if (m->st.step + mm > due + FC_SAMPLE_CLOCK_SLACK) {
            in->iv[VR_filter_ok] = 0;
            fc_log(in, fmi2Error,
                   "samples_in_step inputs add up to %lld samples by t = %g s, more than sample_rate_hz = %g allows "
                   "(%lld): set sample_rate_hz to the IMU's sample rate",
                   (long long)(m->st.step + mm), tt, in->r[VR_sample_rate_hz], (long long)due);
            return fmi2Error;
        }
    }
    for (k = 0; k < mm; ++k) {
        double f[3], rh[3];
        fc_kf_step(&m->cfg, &m->st, z, f, rh, NULL);
        for (i = 0; i < 3; ++i) {
            fsum[i] += f[i];
            rsum[i] += rh[i];
        }
    }
    in->r[VR_filtered_x_deg_h] = fsum[0] / (double)mm / FC_DEG_PER_H;
    in->r[VR_filtered_y_deg_h] = fsum[1] / (double)mm / FC_DEG_PER_H;
    in->r[VR_filtered_z_deg_h] = fsum[2] / (double)mm / FC_DEG_PER_H;
    in->r[VR_r_hat_x_deg_h] = rsum[0] / (double)mm / FC_DEG_PER_H;
    in->r[VR_r_hat_y_deg_h] = rsum[1] / (double)mm / FC_DEG_PER_H;
    in->r[VR_r_hat_z_deg_h] = rsum[2] / (double)mm / FC_DEG_PER_H;
    in->iv[VR_samples_out] = mm;
    in->iv[VR_filter_ok] = 1;
    return fmi2OK;
}

void fc_model_free(fc_inst *in)
{
    swakf_model *m = (swakf_model *)in->model;
    if (!m)
        return;
    fc_free(in, m->st.buf);
    fc_free(in, m);
    in->model = NULL;
}

void fc_model_write_state(fc_inst *in, fc_writer *w)
{
    swakf_model *m = (swakf_model *)in->model;
    fc_w_i64(w, m->st.step);
    fc_w_f64s(w, &m->st.x[0][0], FC_KF_CHANNELS * FC_KF_N);
    fc_w_f64s(w, &m->st.P[0][0][0], FC_KF_CHANNELS * FC_KF_N * FC_KF_N);
    fc_w_f64s(w, &m->st.sums[0][0], FC_KF_CHANNELS * 2);
    fc_w_i64(w, m->cfg.n_window);
    fc_w_f64s(w, m->st.buf, (size_t)m->cfg.n_window * FC_KF_CHANNELS);
}

int fc_model_read_state(fc_inst *in, fc_reader *r)
{
    swakf_model *m = (swakf_model *)fc_model_new(in, sizeof(swakf_model));
    if (!m) {
        fc_r_fail(r, "out of memory");
        return -1;
    }
    if (configure(in, m) != 0) {
        fc_r_fail(r, "the state's parameters do not make a filter");
        return -1;
    }
    m->st.step = fc_r_i64_range(r, 0, INT64_MAX, "filter step");
    fc_r_f64s(r, &m->st.x[0][0], FC_KF_CHANNELS * FC_KF_N);
    fc_r_f64s(r, &m->st.P[0][0][0], FC_KF_CHANNELS * FC_KF_N * FC_KF_N);
    fc_r_f64s(r, &m->st.sums[0][0], FC_KF_CHANNELS * 2);
    fc_r_i64_range(r, m->cfg.n_window, m->cfg.n_window, "Sage window length");
    fc_r_f64s(r, m->st.buf, (size_t)m->cfg.n_window * FC_KF_CHANNELS);
    return r->failed ? -1 : 0;
}
