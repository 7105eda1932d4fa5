/* Native FogImu FMU: fogcompass.fmu.fog_imu_fmu (simulated source) on fc_noise and fc_earth.  The table
 * encoder input table_encoder_deg comes out as table_angle_deg with the step's samples (pass_encoder). */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "fc_earth.h"
#include "fc_fmi.h"
#include "fc_noise.h"
#include "fc_swaying.h"
#include "fc_vars.h"

#define FC_DEG_TO_RAD (3.14159265358979323846 / 180.0)

/* the platform inputs (fogcompass.model.signals.PLATFORM_NAMES): attitude [deg], body rate [deg/s], the IMU's
   acceleration relative to the Earth, NED [m/s^2] */
#define NPLAT 9
static const int inputs[NPLAT] = {VR_roll_deg,     VR_pitch_deg,    VR_heading_deg,  VR_rate_x_deg_s, VR_rate_y_deg_s,
                                  VR_rate_z_deg_s, VR_accel_n_m_s2, VR_accel_e_m_s2, VR_accel_d_m_s2};

typedef struct {
    fc_imu_params p;
    fc_imu_state st;
    fc_key key;
    double fs, w_ie[3], g;
    int64_t generated;
    double prev[NPLAT];
    fc_inc inc; /* the step's delta angle and delta velocity */
    /* the truth of the last attitude seen (a static platform reuses it) */
    int have_truth;
    double truth_att[NPLAT], truth_gyro[3], truth_accel[3];
} imu_model;

/* table_angle_deg = table_encoder_deg (fog_imu_fmu's _pass_encoder: checked first, so a NaN stops the step
 * before any sample; 0, or -1 with sensor_ok false and the error logged).  when: "at initialisation" or
 * NULL for "at t = <t> s" */
static int pass_encoder(fc_inst *in, const char *when, double t)
{
    double angle = in->r[VR_table_encoder_deg];
    char buf[64], at[64];
    if (!isfinite(angle)) {
        in->iv[VR_sensor_ok] = 0;
        if (when)
            snprintf(at, sizeof(at), "%s", when);
        else
            snprintf(at, sizeof(at), "at t = %g s", t);
        fc_log(in, fmi2Error, "input %s = %s %s is not finite; outputs held, sensor_ok = false",
               fc_vars[VR_table_encoder_deg].name, fc_fmt_value(in, VR_table_encoder_deg, buf, sizeof(buf)), at);
        return -1;
    }
    in->r[VR_table_angle_deg] = angle;
    return 0;
}

static const fc_profile *find_profile(const char *name)
{
    int i;
    for (i = 0; i < fc_profile_count; ++i)
        if (strcmp(fc_profiles[i].name, name) == 0)
            return &fc_profiles[i];
    return NULL;
}

/* parameters -> model (checks the FogImu-specific rules; 0 or -1 with the message logged) */
static int configure(fc_inst *in, imu_model *m)
{
    static const int overrides[4] = {VR_arw_deg_sqrt_h, VR_bias_instability_deg_h, VR_rrw_deg_h_sqrt_h,
                                     VR_turn_on_bias_sigma_deg_h};
    const fc_profile *prof = find_profile(in->s[VR_noise_profile]);
    fc_imu_terms t;
    double lat;
    int i, ax;
    if (!prof) {
        fc_log(in, fmi2Error, "noise_profile = '%s' is not a noise profile", in->s[VR_noise_profile]);
        return -1;
    }
    for (i = 0; i < 4; ++i) {
        double v = in->r[overrides[i]];
        if (!(v >= 0 || v == -1.0)) {
            fc_log(in, fmi2Error, "%s = %g must be >= 0 (or -1 for the profile value)", fc_vars[overrides[i]].name, v);
            return -1;
        }
    }
    memset(&t, 0, sizeof(t));
    for (ax = 0; ax < 3; ++ax) {
        t.gyro[ax] = prof->gyro[ax];
        t.accel[ax] = prof->accel[ax];
        if (in->r[VR_arw_deg_sqrt_h] >= 0)
            t.gyro[ax].arw_deg_sqrt_h = in->r[VR_arw_deg_sqrt_h];
        if (in->r[VR_bias_instability_deg_h] >= 0)
            t.gyro[ax].bias_instability_deg_h = in->r[VR_bias_instability_deg_h];
        if (in->r[VR_rrw_deg_h_sqrt_h] >= 0)
            t.gyro[ax].rrw_deg_h_sqrt_h = in->r[VR_rrw_deg_h_sqrt_h];
        if (in->r[VR_turn_on_bias_sigma_deg_h] >= 0)
            t.gyro[ax].turn_on_bias_sigma_deg_h = in->r[VR_turn_on_bias_sigma_deg_h];
        if (in->iv[VR_override_theta])
            t.gyro[ax].ma1_theta = in->r[VR_ma1_theta];
    }
    memcpy(t.gyro_mis_mrad, prof->gyro_mis_mrad, sizeof(t.gyro_mis_mrad));
    memcpy(t.accel_mis_mrad, prof->accel_mis_mrad, sizeof(t.accel_mis_mrad));
    m->fs = in->r[VR_sample_rate_hz];
    fc_imu_params_init(&m->p, &t, m->fs);
    m->key = fc_rng_key((uint64_t)in->iv[VR_seed]);
    lat = in->r[VR_latitude_deg] * FC_DEG_TO_RAD;
    m->w_ie[0] = FC_EARTH_RATE * cos(lat);
    m->w_ie[1] = FC_EARTH_RATE * 0.0;
    m->w_ie[2] = FC_EARTH_RATE * -sin(lat);
    m->g = fc_normal_gravity(lat, in->r[VR_height_m]);
    m->have_truth = 0;
    return 0;
}

fmi2Status fc_model_exit_init(fc_inst *in)
{
    imu_model *m;
    const char *src = in->s[VR_source];
    char buf[64];
    int i;
    if (strcmp(src, "simulated") != 0) {
        if (strncmp(src, "serial:", 7) == 0 || strncmp(src, "replay:", 7) == 0)
            fc_log(in, fmi2Error,
                   "source = '%s': the native FogImu has the simulated source only; for a serial or replay source "
                   "build the FMU with 'fogcompass build-fmus --binary pythonfmu' (or shim)", src);
        else
            fc_log(in, fmi2Error, "source = '%s' is not 'simulated', 'serial:<url>?...' or 'replay:<path>?...'", src);
        return fmi2Error;
    }
    m = (imu_model *)fc_model_new(in, sizeof(imu_model));
    if (!m)
        return fmi2Error;
    if (configure(in, m) != 0)
        return fmi2Error;
    fc_imu_state_init(&m->st, &m->p, m->key);
    fc_inc_init(&m->inc);
    m->generated = 0;
    for (i = 0; i < NPLAT; ++i) {
        m->prev[i] = in->r[inputs[i]];
        if (!isfinite(m->prev[i])) {
            fc_log(in, fmi2Error, "input %s = %s at initialisation is not finite", fc_vars[inputs[i]].name,
                   fc_fmt_value(in, inputs[i], buf, sizeof(buf)));
            return fmi2Error;
        }
    }
    if (pass_encoder(in, "at initialisation", 0.0) != 0)
        return fmi2Error;
    return fmi2OK;
}

static void truth_of(imu_model *m, const double att[NPLAT], double gyro[3], double accel[3])
{
    int i;
    if (m->have_truth && memcmp(att, m->truth_att, sizeof(m->truth_att)) == 0) {
        memcpy(gyro, m->truth_gyro, sizeof(m->truth_gyro));
        memcpy(accel, m->truth_accel, sizeof(m->truth_accel));
        return;
    }
    {
        double rad[6];
        for (i = 0; i < 6; ++i)
            rad[i] = att[i] * FC_DEG_TO_RAD;
        fc_ideal_imu(m->w_ie, m->g, rad[0], rad[1], rad[2], rad + 3, att + 6, gyro, accel);
    }
    memcpy(m->truth_att, att, sizeof(m->truth_att));
    memcpy(m->truth_gyro, gyro, sizeof(m->truth_gyro));
    memcpy(m->truth_accel, accel, sizeof(m->truth_accel));
    m->have_truth = 1;
}

static double py_mod(double x, double md)
{
    double r = fmod(x, md);
    if (r != 0.0 && ((md < 0) != (r < 0)))
        r += md;
    return r;
}

void fc_model_init_outputs(fc_inst *in) { (void)in; } /* nothing before the first step */

fmi2Status fc_model_do_step(fc_inst *in, double t, double h)
{
    imu_model *m = (imu_model *)in->model;
    double now[NPLAT], gsum[3] = {0.0, 0.0, 0.0}, asum[3] = {0.0, 0.0, 0.0}, t_end, t_step0, d_heading;
    int64_t total, n, k;
    char buf[64];
    int i;
    if (pass_encoder(in, NULL, t) != 0)
        return fmi2Error;
    for (i = 0; i < NPLAT; ++i) {
        now[i] = in->r[inputs[i]];
        if (!isfinite(now[i])) {
            in->iv[VR_sensor_ok] = 0;
            fc_log(in, fmi2Error, "input %s = %s at t = %g s is not finite; outputs held, sensor_ok = false",
                   fc_vars[inputs[i]].name, fc_fmt_value(in, inputs[i], buf, sizeof(buf)), t);
            return fmi2Error;
        }
    }
    t_end = t + h - in->t0;
    if (!(t - in->t0 >= -1e-9 * (fabs(in->t0) > 1.0 ? fabs(in->t0) : 1.0))) {
        in->iv[VR_sensor_ok] = 0;
        fc_log(in, fmi2Error, "fmi2DoStep: t = %g s is before the start time %g s; outputs held, sensor_ok = false", t,
               in->t0);
        return fmi2Error;
    }
    if (!(t_end * m->fs <= FC_MAX_SAMPLE_CLOCK)) {
        in->iv[VR_sensor_ok] = 0;
        fc_log(in, fmi2Error,
               "fmi2DoStep: the step to t = %g s is %.3g samples from the start at sample_rate_hz = %g Hz, beyond the "
               "sample clock's range (%.3g); outputs held, sensor_ok = false",
               t + h, t_end * m->fs, m->fs, FC_MAX_SAMPLE_CLOCK);
        return fmi2Error;
    }
    total = FC_SAMPLES_DUE(t_end, 0.0, m->fs);
    if (total - m->generated > (int64_t)FC_MAX_STEP_SAMPLES) {
        in->iv[VR_sensor_ok] = 0;
        fc_log(in, fmi2Error,
               "fmi2DoStep: the step from t = %g s to %g s is %lld samples at sample_rate_hz = %g Hz, more than the %.0f "
               "one step may produce: take shorter steps; outputs held, sensor_ok = false",
               t, t + h, (long long)(total - m->generated), m->fs, FC_MAX_STEP_SAMPLES);
        return fmi2Error;
    }
    n = total - m->generated;
    if (n <= 0) {
        memcpy(m->prev, now, sizeof(now));
        in->iv[VR_samples_in_step] = 0;
        in->r[VR_delta_angle_x_rad] = in->r[VR_delta_angle_y_rad] = in->r[VR_delta_angle_z_rad] = 0.0;
        in->r[VR_delta_velocity_x_m_s] = in->r[VR_delta_velocity_y_m_s] = in->r[VR_delta_velocity_z_m_s] = 0.0;
        return fmi2OK;
    }
    fc_inc_begin(&m->inc);
    t_step0 = t - in->t0;
    d_heading = py_mod(now[2] - m->prev[2] + 180.0, 360.0) - 180.0;
    for (k = m->generated; k < total; ++k) {
        double mid = ((double)k + 0.5) / m->fs, frac = 1.0, att[NPLAT], wg[3], fa[3], gy[3], ac[3];
        if (h > 0) {
            frac = (mid - t_step0) / h;
            frac = frac < 0.0 ? 0.0 : (frac > 1.0 ? 1.0 : frac);
        }
        for (i = 0; i < NPLAT; ++i)
            att[i] = m->prev[i] + frac * (now[i] - m->prev[i]);
        att[2] = m->prev[2] + frac * d_heading;
        truth_of(m, att, wg, fa);
        fc_imu_sample(&m->p, &m->st, m->key, wg, fa, gy, ac);
        fc_inc_sample(&m->inc, gy, ac, 1.0 / m->fs);
        for (i = 0; i < 3; ++i) {
            gsum[i] += gy[i];
            asum[i] += ac[i];
        }
    }
    memcpy(m->prev, now, sizeof(now));
    m->generated = total;
    in->r[VR_gyro_x_deg_h] = gsum[0] / (double)n / FC_DEG_PER_H;
    in->r[VR_gyro_y_deg_h] = gsum[1] / (double)n / FC_DEG_PER_H;
    in->r[VR_gyro_z_deg_h] = gsum[2] / (double)n / FC_DEG_PER_H;
    in->r[VR_accel_x_m_s2] = asum[0] / (double)n;
    in->r[VR_accel_y_m_s2] = asum[1] / (double)n;
    in->r[VR_accel_z_m_s2] = asum[2] / (double)n;
    {
        double d[6];
        fc_inc_result(&m->inc, d);
        in->r[VR_delta_angle_x_rad] = d[0];
        in->r[VR_delta_angle_y_rad] = d[1];
        in->r[VR_delta_angle_z_rad] = d[2];
        in->r[VR_delta_velocity_x_m_s] = d[3];
        in->r[VR_delta_velocity_y_m_s] = d[4];
        in->r[VR_delta_velocity_z_m_s] = d[5];
    }
    in->iv[VR_samples_in_step] = (int)(n > 2147483647 ? 2147483647 : n);
    in->r[VR_time_since_power_on_s] = (double)total / m->fs;
    in->iv[VR_sensor_ok] = 1;
    return fmi2OK;
}

void fc_model_free(fc_inst *in)
{
    fc_free(in, in->model);
    in->model = NULL;
}

void fc_model_write_state(fc_inst *in, fc_writer *w)
{
    imu_model *m = (imu_model *)in->model;
    fc_w_u64(w, m->st.k);
    fc_w_f64s(w, m->st.e_prev, 3);
    fc_w_f64s(w, m->st.rrw, 3);
    fc_w_f64s(w, m->st.quant_residual, 3);
    fc_w_f64s(w, m->st.turn_on, 3);
    fc_w_f64s(w, m->st.accel_turn_on, 3);
    fc_w_u64(w, (uint64_t)m->p.gm_total);
    fc_w_f64s(w, m->st.gm_state, (size_t)m->p.gm_total);
    fc_w_i64(w, m->generated);
    fc_w_f64s(w, m->prev, NPLAT);
    fc_w_f64s(w, m->inc.carry, 7);
}

int fc_model_read_state(fc_inst *in, fc_reader *r)
{
    imu_model *m = (imu_model *)fc_model_new(in, sizeof(imu_model));
    int64_t gm;
    if (!m) {
        fc_r_fail(r, "out of memory");
        return -1;
    }
    if (strcmp(in->s[VR_source], "simulated") != 0 || configure(in, m) != 0) {
        fc_r_fail(r, "the state's parameters do not make a simulated FogImu");
        return -1;
    }
    m->st.k = fc_r_u64(r);
    fc_r_f64s(r, m->st.e_prev, 3);
    fc_r_f64s(r, m->st.rrw, 3);
    fc_r_f64s(r, m->st.quant_residual, 3);
    fc_r_f64s(r, m->st.turn_on, 3);
    fc_r_f64s(r, m->st.accel_turn_on, 3);
    gm = fc_r_i64_range(r, m->p.gm_total, m->p.gm_total, "Gauss-Markov states");
    if (r->failed)
        return -1;
    fc_r_f64s(r, m->st.gm_state, (size_t)gm);
    m->generated = fc_r_i64_range(r, 0, INT64_MAX, "samples generated");
    fc_r_f64s(r, m->prev, NPLAT);
    fc_inc_init(&m->inc);
    fc_r_f64s(r, m->inc.carry, 7);
    if (!r->failed && (uint64_t)m->generated != m->st.k)
        fc_r_fail(r, "the sample counters of the state disagree");
    return r->failed ? -1 : 0;
}
