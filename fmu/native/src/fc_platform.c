/* fc_platform: the expressions of fogcompass.model.platform.platform_motion and of
   fogcompass.model.table.TableSchedule, in the same order. */
#include "fc_platform.h"

#include <math.h>

#include "fc_earth.h"

#define FC_PI 3.14159265358979323846

static double py_mod(double x, double m)
{
    double r = fmod(x, m);
    if (r != 0.0 && ((m < 0) != (r < 0)))
        r += m;
    return r;
}

double fc_table_encoder_deg(double theta)
{
    return py_mod(theta * (180.0 / FC_PI), 360.0);
}

void fc_table_schedule(const fc_platform_config *c, double t, double *angle, double *rate)
{
    if (c->table_kind == FC_TABLE_CONTINUOUS) {
        *angle = c->table_rate * t;
        *rate = c->table_rate;
    } else if (c->table_kind == FC_TABLE_POSITIONS) {
        double step = 2.0 * FC_PI / (double)c->table_positions;
        double slew = FC_PI / 2.0 * step / c->table_slew_rate;
        double period = c->table_dwell_s + slew;
        double tt = t > 0.0 ? t : 0.0;
        double k = floor(tt / period);
        double local = tt - k * period;
        int moving = local > c->table_dwell_s;
        double frac = moving ? (local - c->table_dwell_s) / slew : 0.0;
        *angle = step * (k + 0.5 * (1.0 - cos(FC_PI * frac)));
        *rate = moving ? step * 0.5 * FC_PI * sin(FC_PI * frac) / slew : 0.0;
    } else {
        *angle = 0.0;
        *rate = 0.0;
    }
}

/* accel of platform._linear_accel: heave, surge and lateral harmonic motion, NED */
static void linear_accel(const fc_platform_config *c, double t, double accel[3])
{
    double along = 0.0, across = 0.0, down = 0.0, w, ch, sh;
    if (c->surge_amplitude != 0.0) {
        w = 2.0 * FC_PI / c->surge_period_s;
        along += -c->surge_amplitude * w * w * sin(w * t);
    }
    if (c->lateral_amplitude != 0.0) {
        w = 2.0 * FC_PI / c->lateral_period_s;
        across += -c->lateral_amplitude * w * w * sin(w * t);
    }
    if (c->heave_amplitude != 0.0) {
        w = 2.0 * FC_PI / c->heave_period_s;
        down += -c->heave_amplitude * w * w * sin(w * t);
    }
    ch = cos(c->heading);
    sh = sin(c->heading);
    accel[0] = ch * along - sh * across;
    accel[1] = sh * along + ch * across;
    accel[2] = down;
}

static void cross(const double a[3], const double b[3], double out[3])
{
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

void fc_platform_motion(const fc_platform_config *c, double t, double *roll_out, double *pitch_out,
                        double *heading_out, double rate[3], double *table_angle, double accel[3])
{
    double roll = c->roll, pitch = c->pitch, heading = c->heading;
    double d_roll = 0.0, d_pitch = 0.0, d_heading = 0.0, cr, sr, cp, sp;
    double dd_roll = 0.0, dd_pitch = 0.0, dd_heading = 0.0;
    accel[0] = accel[1] = accel[2] = 0.0;
    if (c->mode == FC_PLATFORM_TURNTABLE) {
        double slew = FC_PI / 2.0 * fabs(c->step) / c->slew_rate;
        double period = c->dwell_s + slew;
        double k = floor(t / period);
        double k_clip = k < (double)(c->positions - 1) ? k : (double)(c->positions - 1);
        double local = t - k * period;
        int slewing = local > c->dwell_s && k < (double)(c->positions - 1);
        double frac = slewing ? (local - c->dwell_s) / slew : 0.0;
        double shape = 0.5 * (1.0 - cos(FC_PI * frac));
        heading = c->heading + c->step * (k_clip + shape);
        d_heading = slewing ? c->step * 0.5 * FC_PI * sin(FC_PI * frac) / slew : 0.0;
        dd_heading = slewing ? c->step * 0.5 * FC_PI * FC_PI * cos(FC_PI * frac) / (slew * slew) : 0.0;
    } else if (c->mode == FC_PLATFORM_SWAY) {
        double w[3], arg[3];
        int i;
        for (i = 0; i < 3; ++i) {
            w[i] = 2.0 * FC_PI / c->sway_period_s[i];
            arg[i] = w[i] * t + c->sway_phase[i];
        }
        roll = c->roll + c->sway_amplitude[0] * sin(arg[0]);
        pitch = c->pitch + c->sway_amplitude[1] * sin(arg[1]);
        heading = c->heading + c->sway_amplitude[2] * sin(arg[2]);
        d_roll = c->sway_amplitude[0] * w[0] * cos(arg[0]);
        d_pitch = c->sway_amplitude[1] * w[1] * cos(arg[1]);
        d_heading = c->sway_amplitude[2] * w[2] * cos(arg[2]);
        dd_roll = -c->sway_amplitude[0] * w[0] * w[0] * sin(arg[0]);
        dd_pitch = -c->sway_amplitude[1] * w[1] * w[1] * sin(arg[1]);
        dd_heading = -c->sway_amplitude[2] * w[2] * w[2] * sin(arg[2]);
        linear_accel(c, t, accel);
    }
    cr = cos(roll);
    sr = sin(roll);
    cp = cos(pitch);
    sp = sin(pitch);
    rate[0] = d_roll - d_heading * sp;
    rate[1] = d_pitch * cr + d_heading * cp * sr;
    rate[2] = -d_pitch * sr + d_heading * cp * cr;
    if (c->lever[0] != 0.0 || c->lever[1] != 0.0 || c->lever[2] != 0.0) {
        /* platform._lever_arm_accel: C_v^n (w' x r + w x (w x r)) */
        double wdot[3], a1[3], wr[3], a2[3], a_v[3], v[3][3];
        int i;
        wdot[0] = dd_roll - dd_heading * sp - d_heading * cp * d_pitch;
        wdot[1] = dd_pitch * cr - d_pitch * sr * d_roll + dd_heading * cp * sr - d_heading * sp * d_pitch * sr +
                  d_heading * cp * cr * d_roll;
        wdot[2] = -dd_pitch * sr - d_pitch * cr * d_roll + dd_heading * cp * cr - d_heading * sp * d_pitch * cr -
                  d_heading * cp * sr * d_roll;
        cross(wdot, c->lever, a1);
        cross(rate, c->lever, wr);
        cross(rate, wr, a2);
        for (i = 0; i < 3; ++i)
            a_v[i] = a1[i] + a2[i];
        fc_dcm_body_to_nav(roll, pitch, heading, v);
        for (i = 0; i < 3; ++i)
            accel[i] = accel[i] + (v[i][0] * a_v[0] + v[i][1] * a_v[1] + v[i][2] * a_v[2]);
    }
    heading = py_mod(heading, 2.0 * FC_PI);
    *table_angle = 0.0;
    if (c->table_kind != FC_TABLE_STATIC) {
        /* C_b^n = C_v^n Rz(theta) (the products of the matrix product, zeros included), then euler_from_dcm;
           w_b = Rz(theta)^T w_v + [0, 0, theta'] */
        double theta, theta_rate, ct, st, v[3][3], m[3][3], w[3];
        int i;
        fc_table_schedule(c, t, &theta, &theta_rate);
        ct = cos(theta);
        st = sin(theta);
        fc_dcm_body_to_nav(roll, pitch, heading, v);
        for (i = 0; i < 3; ++i) {
            m[i][0] = v[i][0] * ct + v[i][1] * st + v[i][2] * 0.0;
            m[i][1] = v[i][0] * -st + v[i][1] * ct + v[i][2] * 0.0;
            m[i][2] = v[i][0] * 0.0 + v[i][1] * 0.0 + v[i][2] * 1.0;
        }
        fc_euler_from_dcm(m, &roll, &pitch, &heading);
        w[0] = ct * rate[0] + st * rate[1] + 0.0 * rate[2];
        w[1] = -st * rate[0] + ct * rate[1] + 0.0 * rate[2];
        w[2] = 0.0 * rate[0] + 0.0 * rate[1] + 1.0 * rate[2];
        rate[0] = w[0];
        rate[1] = w[1];
        rate[2] = w[2] + theta_rate;
        *table_angle = theta;
    }
    *roll_out = roll;
    *pitch_out = pitch;
    *heading_out = heading;
}
