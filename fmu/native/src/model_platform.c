/* Native Platform FMU: fogcompass.fmu.platform_fmu on fc_platform (see fc_fmi.h for the interface). */
#include <math.h>
#include <string.h>

#include "fc_fmi.h"
#include "fc_platform.h"
#include "fc_vars.h"

#define FC_DEG_TO_RAD (3.14159265358979323846 / 180.0)
#define FC_RAD_TO_DEG (180.0 / 3.14159265358979323846)

typedef struct {
    fc_platform_config cfg;
} platform_model;

static int mode_of(const char *s)
{
    return strcmp(s, "turntable") == 0 ? FC_PLATFORM_TURNTABLE : strcmp(s, "sway") == 0 ? FC_PLATFORM_SWAY
                                                                                           : FC_PLATFORM_STATIC;
}

static int table_kind_of(const char *s)
{
    return strcmp(s, "positions") == 0 ? FC_TABLE_POSITIONS : strcmp(s, "continuous") == 0 ? FC_TABLE_CONTINUOUS
                                                                                             : FC_TABLE_STATIC;
}

/* why the table parameters make no TableSchedule (fogcompass.fmu.platform_fmu._table), or NULL */
static const char *table_error(const fc_inst *in)
{
    if (table_kind_of(in->s[VR_table_mode]) == FC_TABLE_CONTINUOUS && in->r[VR_table_rate_deg_s] == 0.0)
        return "table_rate_deg_s = 0 is not a rotation: table_mode = 'continuous' needs a non-zero rate";
    return NULL;
}

/* the configuration from the parameters; the attitude from the values given (start values or state) */
static void configure(fc_inst *in, platform_model *m, double roll, double pitch, double heading)
{
    fc_platform_config *c = &m->cfg;
    memset(c, 0, sizeof(*c));
    c->mode = mode_of(in->s[VR_mode]);
    c->heading = heading;
    c->pitch = pitch;
    c->roll = roll;
    c->step = in->r[VR_step_deg] * FC_DEG_TO_RAD;
    c->dwell_s = in->r[VR_dwell_s];
    c->slew_rate = in->r[VR_slew_rate_deg_s] * FC_DEG_TO_RAD;
    c->positions = in->iv[VR_positions];
    c->sway_amplitude[0] = in->r[VR_sway_roll_amplitude_deg] * FC_DEG_TO_RAD;
    c->sway_amplitude[1] = in->r[VR_sway_pitch_amplitude_deg] * FC_DEG_TO_RAD;
    c->sway_amplitude[2] = in->r[VR_sway_yaw_amplitude_deg] * FC_DEG_TO_RAD;
    c->sway_period_s[0] = in->r[VR_sway_roll_period_s];
    c->sway_period_s[1] = in->r[VR_sway_pitch_period_s];
    c->sway_period_s[2] = in->r[VR_sway_yaw_period_s];
    c->table_kind = table_kind_of(in->s[VR_table_mode]);
    c->table_positions = in->iv[VR_table_positions];
    c->table_dwell_s = in->r[VR_table_dwell_s];
    c->table_slew_rate = in->r[VR_table_slew_rate_deg_s] * FC_DEG_TO_RAD;
    c->table_rate = in->r[VR_table_rate_deg_s] * FC_DEG_TO_RAD;
    c->heave_amplitude = in->r[VR_heave_amplitude_m];
    c->heave_period_s = in->r[VR_heave_period_s];
    c->surge_amplitude = in->r[VR_surge_amplitude_m];
    c->surge_period_s = in->r[VR_surge_period_s];
    c->lateral_amplitude = in->r[VR_lateral_amplitude_m];
    c->lateral_period_s = in->r[VR_lateral_period_s];
    c->lever[0] = in->r[VR_lever_arm_x_m];
    c->lever[1] = in->r[VR_lever_arm_y_m];
    c->lever[2] = in->r[VR_lever_arm_z_m];
}

/* the outputs at time t; attitude 0: leave the attitude outputs as set (initialisation mode: their start values) */
static void publish_at(fc_inst *in, double t, int attitude)
{
    platform_model *m = (platform_model *)in->model;
    double roll, pitch, heading, rate[3], theta, accel[3];
    fc_platform_motion(&m->cfg, t - in->t0, &roll, &pitch, &heading, rate, &theta, accel);
    in->r[VR_accel_n_m_s2] = accel[0];
    in->r[VR_accel_e_m_s2] = accel[1];
    in->r[VR_accel_d_m_s2] = accel[2];
    if (attitude) {
        in->r[VR_roll_deg] = roll * FC_RAD_TO_DEG;
        in->r[VR_pitch_deg] = pitch * FC_RAD_TO_DEG;
        in->r[VR_heading_deg] = heading * FC_RAD_TO_DEG;
    }
    in->r[VR_rate_x_deg_s] = rate[0] * FC_RAD_TO_DEG;
    in->r[VR_rate_y_deg_s] = rate[1] * FC_RAD_TO_DEG;
    in->r[VR_rate_z_deg_s] = rate[2] * FC_RAD_TO_DEG;
    in->r[VR_table_angle_deg] = fc_table_encoder_deg(theta);
}

static void publish(fc_inst *in, double t) { publish_at(in, t, 1); }

fmi2Status fc_model_exit_init(fc_inst *in)
{
    static const int attitude[3] = {VR_roll_deg, VR_pitch_deg, VR_heading_deg};
    platform_model *m;
    char buf[64];
    int i;
    for (i = 0; i < 3; ++i)
        if (!isfinite(in->r[attitude[i]])) {
            fc_log(in, fmi2Error, "%s = %s is not finite", fc_vars[attitude[i]].name,
                   fc_fmt_value(in, attitude[i], buf, sizeof(buf)));
            return fmi2Error;
        }
    if (!(fabs(in->r[VR_pitch_deg]) < 90.0)) {
        fc_log(in, fmi2Error, "pitch_deg = %g must satisfy |pitch| < 90", in->r[VR_pitch_deg]);
        return fmi2Error;
    }
    if (table_error(in)) {
        fc_log(in, fmi2Error, "%s", table_error(in));
        return fmi2Error;
    }
    m = (platform_model *)fc_model_new(in, sizeof(platform_model));
    if (!m)
        return fmi2Error;
    configure(in, m, in->r[VR_roll_deg] * FC_DEG_TO_RAD, in->r[VR_pitch_deg] * FC_DEG_TO_RAD,
              in->r[VR_heading_deg] * FC_DEG_TO_RAD);
    publish(in, in->t0);
    return fmi2OK;
}

/* the outputs at the start time from the parameters set so far (platform_fmu.Platform.initial_outputs) */
void fc_model_init_outputs(fc_inst *in)
{
    platform_model tmp, *saved = (platform_model *)in->model;
    double roll = in->r[VR_roll_deg], pitch = in->r[VR_pitch_deg], heading = in->r[VR_heading_deg];
    if (!isfinite(roll) || !isfinite(heading) || !(fabs(pitch) < 90.0) || table_error(in) || !fc_declared_ok(in))
        return; /* not valid yet: fc_model_exit_init names the problem */
    configure(in, &tmp, roll * FC_DEG_TO_RAD, pitch * FC_DEG_TO_RAD, heading * FC_DEG_TO_RAD);
    in->model = &tmp;
    publish_at(in, in->t0, 0);
    in->model = saved;
}

fmi2Status fc_model_do_step(fc_inst *in, double t, double h)
{
    publish(in, t + h);
    return fmi2OK;
}

void fc_model_free(fc_inst *in)
{
    fc_free(in, in->model);
    in->model = NULL;
}

void fc_model_write_state(fc_inst *in, fc_writer *w)
{
    platform_model *m = (platform_model *)in->model;
    fc_w_f64(w, m->cfg.roll);
    fc_w_f64(w, m->cfg.pitch);
    fc_w_f64(w, m->cfg.heading);
}

int fc_model_read_state(fc_inst *in, fc_reader *r)
{
    platform_model *m;
    double roll = fc_r_f64(r), pitch = fc_r_f64(r), heading = fc_r_f64(r);
    if (r->failed)
        return -1;
    if (!isfinite(roll) || !isfinite(heading) || !(fabs(pitch) < 3.14159265358979323846 / 2.0)) {
        fc_r_fail(r, "the platform attitude of the state is not finite or |pitch| >= 90 deg");
        return -1;
    }
    if (table_error(in)) {
        fc_r_fail(r, table_error(in));
        return -1;
    }
    m = (platform_model *)fc_model_new(in, sizeof(platform_model));
    if (!m) {
        fc_r_fail(r, "out of memory");
        return -1;
    }
    configure(in, m, roll, pitch, heading);
    return 0;
}
