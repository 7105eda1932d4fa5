/* Native Gyrocompass FMU: fogcompass.fmu.gyrocompass_fmu on fc_gyrocompass, and fc_rotation for method indexed.

   table_angle_deg is the IMU's angle on its table at the end of the step: method indexed turns its measurement
   model with it (its heading is the vehicle's already), the other methods take it as a fixed mount angle and
   give the IMU's heading minus it -- heading_deg is always the vehicle's. */
#include <math.h>
#include <string.h>

#include "fc_fmi.h"
#include "fc_gyrocompass.h"
#include "fc_rotation.h"
#include "fc_swaying.h"
#include "fc_tables.h"
#include "fc_vars.h"

#define FC_PI 3.14159265358979323846
#define FC_DEG_TO_RAD (FC_PI / 180.0)
#define FC_RAD_TO_DEG (180.0 / FC_PI)
#define MAX_LATITUDE_DEG 80.0

/* the Real inputs, in the order of the Python build's check (gyrocompass_fmu._IN) */
#define NIN 13
static const int imu_in[NIN] = {VR_gyro_x_deg_h,       VR_gyro_y_deg_h,       VR_gyro_z_deg_h,
                                VR_accel_x_m_s2,       VR_accel_y_m_s2,       VR_accel_z_m_s2,
                                VR_table_angle_deg,    VR_delta_angle_x_rad,  VR_delta_angle_y_rad,
                                VR_delta_angle_z_rad,  VR_delta_velocity_x_m_s, VR_delta_velocity_y_m_s,
                                VR_delta_velocity_z_m_s};

/* methods swaying and auto (fogcompass.model.moving_base) */
enum { SW_NONE = 0, SW_SWAYING = 1, SW_AUTO = 2 };

typedef struct {
    fc_gc_config cfg;
    fc_gc_stream st;
    /* method indexed */
    int indexed;
    fc_table_design design;
    fc_indexed ix;
    int have_update;
    double last_update;
    /* methods swaying / auto */
    int sway;
    int moving;   /* auto: the motion test decided motion once (latched) */
    int inc_seen; /* a non-zero increment input was seen */
    fc_sw_config swc;
    fc_sw_stream sws;
    /* the last result and the samples it used: no new sample since, the same result */
    int have_cached;
    int64_t cached_n;
    fc_gc_result cached;
} gc_model;

static void *host_alloc(void *env, size_t n) { return fc_alloc((fc_inst *)env, n); }
static void host_free(void *env, void *p) { fc_free((fc_inst *)env, p); }

static int method_of(const char *s)
{
    return strcmp(s, "okf") == 0 ? FC_GC_OKF : strcmp(s, "swakf") == 0 ? FC_GC_SWAKF
                                             : strcmp(s, "best") == 0 || strcmp(s, "swaying") == 0 ||
                                                       strcmp(s, "auto") == 0 ? FC_GC_BEST
                                             : strcmp(s, "indexed") == 0 ? FC_GC_INDEXED : FC_GC_RAW;
}

static int sway_of(const char *s)
{
    return strcmp(s, "swaying") == 0 ? SW_SWAYING : strcmp(s, "auto") == 0 ? SW_AUTO : SW_NONE;
}

/* samples received and used */
static int64_t received_of(const gc_model *m)
{
    return m->sway == SW_SWAYING ? m->sws.ic[0] : m->indexed ? m->ix.received : m->st.received;
}
static int64_t used_of(const gc_model *m)
{
    return m->sway == SW_SWAYING ? m->sws.ic[0] : m->indexed ? (int64_t)m->ix.sums[0] : m->st.n;
}

static int configure(fc_inst *in, gc_model *m)
{
    double lat = in->r[VR_latitude_deg] * FC_DEG_TO_RAD, lat_deg = lat * FC_RAD_TO_DEG;
    double fs = in->r[VR_sample_rate_hz], req = in->r[VR_required_accuracy_deg];
    const char *prof = in->s[VR_noise_profile];
    int method = method_of(in->s[VR_method]);
    fc_prior prior;
    char why[256];
    double bytes;
    int i;
    if (fabs(lat_deg) > MAX_LATITUDE_DEG) {
        fc_log(in, fmi2Error,
               "latitude_deg = %g is outside the usable range |lat| <= %g deg: the horizontal Earth rate is only "
               "%.3g deg/h there, too small to gyrocompass",
               lat_deg, MAX_LATITUDE_DEG, FC_EARTH_RATE * cos(lat) / FC_DEG_PER_H);
        return -1;
    }
    m->sway = sway_of(in->s[VR_method]);
    if (m->sway != SW_NONE && !(in->r[VR_turn_on_bias_sigma_deg_h] >= 0 || in->r[VR_turn_on_bias_sigma_deg_h] == -1.0)) {
        fc_log(in, fmi2Error, "turn_on_bias_sigma_deg_h = %g must be >= 0 (or -1 for the profile value)",
               in->r[VR_turn_on_bias_sigma_deg_h]);
        return -1;
    }
    if (m->sway != SW_NONE && strcmp(prof, "none") == 0) {
        fc_log(in, fmi2Error, "method = '%s' needs a noise prior to set up its filter: noise_profile = 'none'",
               in->s[VR_method]);
        return -1;
    }
    memset(&prior, 0, sizeof(prior));
    if (strcmp(prof, "none") != 0) {
        for (i = 0; i < fc_profile_count; ++i)
            if (strcmp(fc_profiles[i].name, prof) == 0) {
                fc_prior_from_terms(&prior, &fc_profiles[i].gyro[0], fs);
                if (m->sway != SW_NONE)
                    fc_sw_config_init(&m->swc, fc_profiles[i].gyro, fc_profiles[i].accel, lat, fs,
                                      req == 0 ? 0.3 * FC_DEG / cos(lat) : req * FC_DEG_TO_RAD,
                                      in->r[VR_sway_position_sigma_m], in->r[VR_turn_on_bias_sigma_deg_h]);
            }
    } else if (method == FC_GC_OKF || method == FC_GC_SWAKF) {
        fc_log(in, fmi2Error, "method = '%s' needs a noise prior to set up its filter: noise_profile = 'none'",
               in->s[VR_method]);
        return -1;
    }
    /* the okf/swakf accumulators are checked against FC_MEMORY_BUDGET_BYTES here (the message names
       swakf_window_s or settling_s) */
    if (fc_gc_config_init(&m->cfg, lat, fs, method, strcmp(in->s[VR_formula], "acos") == 0 ? FC_GC_ACOS : FC_GC_ATAN2,
                          req == 0 ? 0.3 * FC_DEG / cos(lat) : req * FC_DEG_TO_RAD, in->r[VR_settling_s],
                          in->r[VR_swakf_window_s], &prior, why, (int)sizeof(why)) != 0) {
        fc_log(in, fmi2Error, "%s", why);
        return -1;
    }
    m->indexed = method == FC_GC_INDEXED;
    if (m->indexed) {
        if (!m->cfg.prior.present) {
            fc_log(in, fmi2Error, "method = '%s' needs a noise prior to design its filter: noise_profile = 'none'",
                   in->s[VR_method]);
            return -1;
        }
        fc_table_design_init(&m->design, &m->cfg, in->r[VR_bias_prior_deg_h] * FC_DEG_PER_H, FC_TABLE_COUPLING_SIGMA);
    }
    bytes = fc_gc_heap_bytes(&m->cfg);
    if (fc_gc_stream_alloc(&m->st, &m->cfg, host_alloc, in) != 0) {
        fc_gc_stream_free(&m->st, host_free, in);
        fc_log(in, fmi2Error, "out of memory for the %s accumulators of %.0f MiB", in->s[VR_method],
               bytes / 1048576.0);
        return -1;
    }
    fc_gc_stream_reset(&m->st, &m->cfg);
    if (m->sway != SW_NONE)
        fc_sw_reset(&m->swc, &m->sws);
    m->moving = 0;
    m->inc_seen = 0;
    return 0;
}

fmi2Status fc_model_exit_init(fc_inst *in)
{
    gc_model *m;
    char buf[64];
    if (!isfinite(in->r[VR_table_angle_deg])) {
        fc_log(in, fmi2Error, "input table_angle_deg = %s at initialisation is not finite",
               fc_fmt_value(in, VR_table_angle_deg, buf, sizeof(buf)));
        return fmi2Error;
    }
    m = (gc_model *)fc_model_new(in, sizeof(gc_model));
    if (!m)
        return fmi2Error;
    if (configure(in, m) != 0)
        return fmi2Error;
    if (m->indexed)
        fc_indexed_reset(&m->ix, &m->design, in->r[VR_table_angle_deg] * FC_DEG_TO_RAD);
    m->have_update = 0;
    in->r[VR_alignment_time_s] = -1.0;
    in->iv[VR_aligned] = 0;
    return fmi2OK;
}

void fc_model_init_outputs(fc_inst *in) { (void)in; } /* nothing before the first step */

fmi2Status fc_model_do_step(fc_inst *in, double t, double h)
{
    gc_model *m = (gc_model *)in->model;
    double x[NIN], tt, due_t, mount;
    int64_t mm, due;
    char buf[64];
    int i;
    for (i = 0; i < NIN; ++i) {
        x[i] = in->r[imu_in[i]];
        if (!isfinite(x[i])) {
            in->iv[VR_status_ok] = 0;
            in->iv[VR_aligned] = 0;
            fc_log(in, fmi2Error, "input %s = %s at t = %g s is not finite; aligned = false", fc_vars[imu_in[i]].name,
                   fc_fmt_value(in, imu_in[i], buf, sizeof(buf)), t);
            return fmi2Error;
        }
    }
    mm = in->iv[VR_samples_in_step];
    if (mm <= 0)
        return fmi2OK;
    tt = t + h;
    if (!((tt - in->t0) * m->cfg.fs <= FC_MAX_SAMPLE_CLOCK)) {
        in->iv[VR_status_ok] = 0;
        in->iv[VR_aligned] = 0;
        fc_log(in, fmi2Error,
               "fmi2DoStep: the step to t = %g s is %.3g samples from the start at sample_rate_hz = %g Hz, beyond the "
               "sample clock's range (%.3g); aligned = false",
               tt, (tt - in->t0) * m->cfg.fs, m->cfg.fs, FC_MAX_SAMPLE_CLOCK);
        return fmi2Error;
    }
    due = FC_SAMPLES_DUE(tt, in->t0, m->cfg.fs);
    if (received_of(m) + mm > due + FC_SAMPLE_CLOCK_SLACK) {
        in->iv[VR_status_ok] = 0;
        in->iv[VR_aligned] = 0;
        fc_log(in, fmi2Error,
               "samples_in_step inputs add up to %lld samples by t = %g s, more than sample_rate_hz = %g allows "
               "(%lld): set sample_rate_hz to the IMU's sample rate",
               (long long)(received_of(m) + mm), tt, m->cfg.fs, (long long)due);
        return fmi2Error;
    }
    mount = x[6] * FC_DEG_TO_RAD;
    {
        double z[3];
        for (i = 0; i < 3; ++i)
            z[i] = x[i] * FC_DEG_PER_H;
        if (m->indexed) {
            fc_indexed_push_block(&m->cfg, &m->design, &m->ix, z, x + 3, mm, mount);
        } else if (m->sway == SW_SWAYING) {
            fc_sw_push_block(&m->swc, &m->sws, x + 7, x + 10, mm);
        } else if (m->sway == SW_AUTO) {
            fc_sw_push_block(&m->swc, &m->sws, x + 7, x + 10, mm);
            fc_gc_push_block(&m->cfg, &m->st, z, x + 3, mm);
        } else {
            fc_gc_push_block(&m->cfg, &m->st, z, x + 3, mm);
        }
    }
    if (m->sway != SW_NONE) {
        if (!m->inc_seen && (x[7] != 0.0 || x[8] != 0.0 || x[9] != 0.0 || x[10] != 0.0 || x[11] != 0.0 || x[12] != 0.0))
            m->inc_seen = 1;
        if (!m->inc_seen && received_of(m) == mm)
            fc_log(in, fmi2Warning,
                   "method = '%s' integrates the IMU's increments, but delta_angle_*_rad and delta_velocity_*_m_s are "
                   "0 at the first step with samples: connect them to FogImu's outputs of the same names (until then "
                   "the moving-base estimate has no gravity: sigma 180)",
                   in->s[VR_method]);
    }
    due_t = in->r[VR_update_interval_s] - 1e-9 * (tt > 1.0 ? tt : 1.0);
    if (!m->have_update || tt - m->last_update >= due_t) {
        fc_gc_result r;
        int ok = 0, use_sway = m->sway == SW_SWAYING;
        if (m->sway == SW_AUTO && !m->moving) {
            /* auto: the best stream's motion test decides (latched) */
            fc_gc_result rs;
            int got = 0;
            if (m->have_cached && m->cached_n == used_of(m)) {
                rs = m->cached;
                got = 1;
            } else if (fc_gc_result_get(&m->cfg, &m->st, &rs) == 0) {
                m->cached = rs;
                m->cached_n = used_of(m);
                m->have_cached = 1;
                got = 1;
            }
            if (got && rs.motion_decided && !rs.is_static)
                m->moving = 1;
        }
        if (m->sway == SW_AUTO && m->moving)
            use_sway = 1;
        if (use_sway) {
            fc_sw_result sr;
            if (fc_sw_result_get(&m->swc, &m->sws, mount, &sr) == 0) {
                memset(&r, 0, sizeof(r));
                r.heading = sr.heading;
                r.heading_sigma = sr.heading_sigma;
                r.pitch = sr.pitch;
                r.roll = sr.roll;
                r.is_static = sr.valid;
                r.aligned = sr.aligned;
                ok = 1;
            }
            mount = 0.0; /* the vehicle's heading already */
        } else if (m->have_cached && m->cached_n == used_of(m)) {
            r = m->cached;
            ok = 1;
        } else if ((m->indexed ? fc_indexed_result(&m->cfg, &m->ix, &r) : fc_gc_result_get(&m->cfg, &m->st, &r)) ==
                   0) {
            m->cached = r;
            m->cached_n = used_of(m);
            m->have_cached = 1;
            ok = 1;
        }
        if (m->indexed)
            mount = 0.0; /* the indexed heading is the vehicle's already */
        if (ok) {
            m->have_update = 1;
            m->last_update = tt;
            in->r[VR_heading_deg] = fc_gc_mod(fc_gc_mod(r.heading - mount, 2.0 * FC_PI) * FC_RAD_TO_DEG, 360.0);
            double sd = r.heading_sigma * FC_RAD_TO_DEG, no_sigma = fc_vars[VR_heading_sigma_deg].max;
            in->r[VR_heading_sigma_deg] = sd < no_sigma ? sd : no_sigma; /* 180: no estimate (also inf, NaN) */
            in->r[VR_pitch_deg] = r.pitch * FC_RAD_TO_DEG;
            in->r[VR_roll_deg] = r.roll * FC_RAD_TO_DEG;
            in->iv[VR_static] = r.is_static ? 1 : 0;
            /* alignment_time_s: the start of the current aligned stretch, -1 when not aligned */
            if (!r.aligned)
                in->r[VR_alignment_time_s] = -1.0;
            else if (!(in->iv[VR_aligned] && in->r[VR_alignment_time_s] >= 0))
                in->r[VR_alignment_time_s] = tt - in->t0;
            in->iv[VR_aligned] = r.aligned ? 1 : 0;
        }
    }
    in->iv[VR_samples] = (int)(used_of(m) > 2147483647 ? 2147483647 : used_of(m));
    {
        double fn = sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5]);
        int gravity = fn >= FC_LEVEL_F_MIN && fn <= FC_LEVEL_F_MAX;
        if (!gravity && (in->iv[VR_status_ok] || received_of(m) == mm)) /* the first step and each change */
            fc_log(in, fmi2Warning,
                   "specific force (%g, %g, %g) m/s^2 at t = %g s is not gravity (%g .. %g m/s^2 in magnitude): are "
                   "the accel inputs connected? status_ok = false",
                   x[3], x[4], x[5], t, FC_LEVEL_F_MIN, FC_LEVEL_F_MAX);
        in->iv[VR_status_ok] = gravity;
    }
    return fmi2OK;
}

void fc_model_free(fc_inst *in)
{
    gc_model *m = (gc_model *)in->model;
    if (!m)
        return;
    fc_gc_stream_free(&m->st, host_free, in);
    fc_free(in, m);
    in->model = NULL;
}

/* the indexed filter's state: counters, table angle, sums, state vector and covariance (fc_rotation.h) */
static void write_indexed(const gc_model *m, fc_writer *w)
{
    const fc_indexed *s = &m->ix;
    int i, d = m->design.d;
    fc_w_i64(w, s->received);
    fc_w_i64(w, s->ticks);
    fc_w_f64(w, s->angle);
    fc_w_f64(w, s->nis);
    fc_w_f64s(w, s->sums, FC_TABLE_SUMS);
    fc_w_f64s(w, s->x, (size_t)d);
    for (i = 0; i < d; ++i)
        fc_w_f64s(w, s->P[i], (size_t)d);
}

static int all_finite(const double *v, int n)
{
    int i;
    for (i = 0; i < n; ++i)
        if (!isfinite(v[i]))
            return 0;
    return 1;
}

/* as IndexedGyrocompass.set_state: counters that agree, finite values */
static int read_indexed(gc_model *m, fc_reader *r)
{
    fc_indexed *s = &m->ix;
    int i, ok, d = m->design.d;
    s->received = fc_r_i64_range(r, 0, INT64_MAX, "indexed samples received");
    s->ticks = fc_r_i64_range(r, s->received, s->received, "indexed filter ticks");
    s->angle = fc_r_f64(r);
    s->nis = fc_r_f64(r);
    fc_r_f64s(r, s->sums, FC_TABLE_SUMS);
    fc_r_f64s(r, s->x, (size_t)d);
    for (i = 0; i < d; ++i)
        fc_r_f64s(r, s->P[i], (size_t)d);
    if (r->failed)
        return -1;
    if (s->sums[0] != (double)s->ticks) {
        fc_r_fail(r, "the indexed state's sample count does not match its counters");
        return -1;
    }
    ok = all_finite(s->sums, FC_TABLE_SUMS) && all_finite(s->x, d) && all_finite(&s->angle, 1) && s->nis >= 0.0 &&
         isfinite(s->nis);
    for (i = 0; i < d; ++i)
        ok = ok && all_finite(s->P[i], d);
    if (!ok) {
        fc_r_fail(r, "the indexed state holds non-finite values");
        return -1;
    }
    return 0;
}

/* the stream's state, field by field (fc_gyrocompass.h), or the indexed filter's */
void fc_model_write_state(fc_inst *in, fc_writer *w)
{
    gc_model *m = (gc_model *)in->model;
    fc_gc_stream *s = &m->st;
    const fc_gc_config *c = &m->cfg;
    int64_t used = c->filters ? (s->n < c->gains_cap ? s->n : c->gains_cap) : 0;
    fc_w_i64(w, m->have_update);
    fc_w_f64(w, m->last_update);
    if (m->indexed) {
        write_indexed(m, w);
        return;
    }
    if (m->sway != SW_NONE) {
        int i, n = m->swc.n;
        fc_w_i64(w, m->moving);
        fc_w_i64(w, m->inc_seen);
        fc_w_f64s(w, m->sws.nav, 23);
        fc_w_i64(w, m->sws.ic[0]);
        fc_w_i64(w, m->sws.ic[1]);
        fc_w_i64(w, m->sws.ic[2]);
        fc_w_f64s(w, m->sws.x, (size_t)n);
        for (i = 0; i < n; ++i)
            fc_w_f64s(w, m->sws.P[i], (size_t)n);
        fc_w_f64s(w, m->sws.nis, 2);
        if (m->sway == SW_SWAYING)
            return;
    }
    fc_w_i64(w, s->n);
    fc_w_i64(w, s->received);
    fc_w_i64(w, s->blocks);
    fc_w_i64(w, s->seg_l);
    fc_w_i64(w, s->seg_k);
    fc_w_i64(w, s->seg_fill);
    fc_w_i64(w, s->diffs);
    fc_w_f64s(w, &s->gy[0][0], 8 * 3);
    fc_w_f64s(w, s->sh, 3);
    fc_w_f64s(w, &s->acc[0][0], 4 * 3);
    fc_w_f64s(w, &s->mo[0][0], 3 * 6);
    fc_w_f64s(w, &s->seg[0][0], 6 * FC_GC_SEG_SLOTS);
    fc_w_f64s(w, s->part, 6);
    fc_w_f64s(w, &s->qf[0][0], 2 * FC_MAX_GM_AXIS);
    fc_w_f64s(w, &s->P[0][0], FC_GLS_MAX * FC_GLS_MAX);
    fc_w_f64s(w, &s->M[0][0], FC_GLS_MAX * FC_GLS_MAX);
    fc_w_f64s(w, &s->N[0][0], FC_GLS_MAX * FC_GLS_MAX);
    fc_w_f64s(w, s->y, FC_GLS_MAX);
    fc_w_f64s(w, s->kprev, FC_GLS_MAX);
    fc_w_f64s(w, &s->x[0][0], 3 * FC_GLS_MAX);
    if (c->filters) {
        int h;
        fc_w_i64(w, s->kf.step);
        fc_w_f64s(w, &s->kf.x[0][0], FC_KF_CHANNELS * FC_KF_N);
        fc_w_f64s(w, &s->kf.P[0][0][0], FC_KF_CHANNELS * FC_KF_N * FC_KF_N);
        fc_w_f64s(w, &s->kf.sums[0][0], FC_KF_CHANNELS * 2);
        fc_w_f64s(w, s->kf_buf, (size_t)c->kf.n_window * 3);
        fc_w_f64s(w, &s->pg[0][0][0], FC_KF_CHANNELS * FC_KF_N * FC_KF_N);
        fc_w_f64s(w, s->ftotal, 3);
        fc_w_f64s(w, s->prefix, ((size_t)c->settle_n + 1) * 3);
        fc_w_i64(w, used);
        for (h = 0; h < c->histories; ++h)
            fc_w_f64s(w, s->gains + (size_t)h * (size_t)c->gains_cap * FC_KF_N, (size_t)used * FC_KF_N);
        /* the forward accumulators (fc_gyrocompass.h) */
        fc_w_f64s(w, s->fw_V, (size_t)(c->histories * c->fw_np * c->fw_m * c->fw_m));
        fc_w_f64s(w, s->fw_C, (size_t)(c->histories * c->fw_np * c->fw_m) * (size_t)c->fw_nw);
        fc_w_f64s(w, s->fw_E, (size_t)(c->histories * c->fw_np) * (size_t)c->fw_nw * (size_t)c->fw_nw);
    }
}

int fc_model_read_state(fc_inst *in, fc_reader *r)
{
    gc_model *m = (gc_model *)fc_model_new(in, sizeof(gc_model));
    fc_gc_stream *s;
    const fc_gc_config *c;
    if (!m) {
        fc_r_fail(r, "out of memory");
        return -1;
    }
    if (configure(in, m) != 0) {
        fc_r_fail(r, "the state's parameters do not make a gyrocompass");
        return -1;
    }
    s = &m->st;
    c = &m->cfg;
    m->have_update = (int)fc_r_i64_range(r, 0, 1, "update flag");
    m->last_update = fc_r_f64(r);
    if (m->indexed)
        return read_indexed(m, r);
    if (m->sway != SW_NONE) {
        int i, ok, n = m->swc.n;
        m->moving = (int)fc_r_i64_range(r, 0, 1, "auto's motion latch");
        m->inc_seen = (int)fc_r_i64_range(r, 0, 1, "increments-seen flag");
        fc_r_f64s(r, m->sws.nav, 23);
        m->sws.ic[0] = fc_r_i64_range(r, 0, INT64_MAX, "swaying samples");
        m->sws.ic[1] = fc_r_i64_range(r, 0, m->sws.ic[0], "swaying epoch samples");
        m->sws.ic[2] = fc_r_i64_range(r, 0, m->sws.ic[0], "swaying epochs");
        fc_r_f64s(r, m->sws.x, (size_t)n);
        for (i = 0; i < n; ++i)
            fc_r_f64s(r, m->sws.P[i], (size_t)n);
        fc_r_f64s(r, m->sws.nis, 2);
        if (r->failed)
            return -1;
        ok = all_finite(m->sws.nav, 23) && all_finite(m->sws.x, n) && all_finite(m->sws.nis, 2);
        for (i = 0; i < n; ++i)
            ok = ok && all_finite(m->sws.P[i], n);
        if (!ok) {
            fc_r_fail(r, "the swaying state holds non-finite values");
            return -1;
        }
        if (m->sway == SW_SWAYING)
            return 0;
    }
    s->n = fc_r_i64_range(r, 0, INT64_MAX, "samples used");
    s->received = fc_r_i64_range(r, s->n, INT64_MAX, "samples received");
    s->blocks = fc_r_i64_range(r, 0, s->n, "blocks");
    s->seg_l = fc_r_i64_range(r, 1, (int64_t)1 << 62, "segment length");
    s->seg_k = fc_r_i64_range(r, 0, FC_GC_SEG_SLOTS - 1, "segments");
    s->seg_fill = fc_r_i64_range(r, 0, s->seg_l - 1, "segment fill");
    s->diffs = fc_r_i64_range(r, 0, s->blocks, "block differences");
    fc_r_f64s(r, &s->gy[0][0], 8 * 3);
    fc_r_f64s(r, s->sh, 3);
    fc_r_f64s(r, &s->acc[0][0], 4 * 3);
    fc_r_f64s(r, &s->mo[0][0], 3 * 6);
    fc_r_f64s(r, &s->seg[0][0], 6 * FC_GC_SEG_SLOTS);
    fc_r_f64s(r, s->part, 6);
    fc_r_f64s(r, &s->qf[0][0], 2 * FC_MAX_GM_AXIS);
    fc_r_f64s(r, &s->P[0][0], FC_GLS_MAX * FC_GLS_MAX);
    fc_r_f64s(r, &s->M[0][0], FC_GLS_MAX * FC_GLS_MAX);
    fc_r_f64s(r, &s->N[0][0], FC_GLS_MAX * FC_GLS_MAX);
    fc_r_f64s(r, s->y, FC_GLS_MAX);
    fc_r_f64s(r, s->kprev, FC_GLS_MAX);
    fc_r_f64s(r, &s->x[0][0], 3 * FC_GLS_MAX);
    if (c->filters) {
        int64_t used, want = s->n < c->gains_cap ? s->n : c->gains_cap;
        int h;
        s->kf.step = fc_r_i64_range(r, s->n, s->n, "filter step");
        fc_r_f64s(r, &s->kf.x[0][0], FC_KF_CHANNELS * FC_KF_N);
        fc_r_f64s(r, &s->kf.P[0][0][0], FC_KF_CHANNELS * FC_KF_N * FC_KF_N);
        fc_r_f64s(r, &s->kf.sums[0][0], FC_KF_CHANNELS * 2);
        fc_r_f64s(r, s->kf_buf, (size_t)c->kf.n_window * 3);
        fc_r_f64s(r, &s->pg[0][0][0], FC_KF_CHANNELS * FC_KF_N * FC_KF_N);
        fc_r_f64s(r, s->ftotal, 3);
        fc_r_f64s(r, s->prefix, ((size_t)c->settle_n + 1) * 3);
        used = fc_r_i64_range(r, want, want, "gain history length");
        if (r->failed)
            return -1;
        for (h = 0; h < c->histories; ++h)
            fc_r_f64s(r, s->gains + (size_t)h * (size_t)c->gains_cap * FC_KF_N, (size_t)used * FC_KF_N);
        fc_r_f64s(r, s->fw_V, (size_t)(c->histories * c->fw_np * c->fw_m * c->fw_m));
        fc_r_f64s(r, s->fw_C, (size_t)(c->histories * c->fw_np * c->fw_m) * (size_t)c->fw_nw);
        fc_r_f64s(r, s->fw_E, (size_t)(c->histories * c->fw_np) * (size_t)c->fw_nw * (size_t)c->fw_nw);
    }
    return r->failed ? -1 : 0;
}
