/* fc_platform: the expressions of fogcompass.model.platform.platform_motion, in the same order. */
#include "fc_platform.h"

#include <math.h>

#define FC_PI 3.14159265358979323846

static double py_mod(double x, double m)
{
    double r = fmod(x, m);
    if (r != 0.0 && ((m < 0) != (r < 0)))
        r += m;
    return r;
}

void fc_platform_motion(const fc_platform_config *c, double t, double *roll_out, double *pitch_out,
                        double *heading_out, double rate[3])
{
    double roll = c->roll, pitch = c->pitch, heading = c->heading;
    double d_roll = 0.0, d_pitch = 0.0, d_heading = 0.0, cr, sr, cp, sp;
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
    }
    cr = cos(roll);
    sr = sin(roll);
    cp = cos(pitch);
    sp = sin(pitch);
    rate[0] = d_roll - d_heading * sp;
    rate[1] = d_pitch * cr + d_heading * cp * sr;
    rate[2] = -d_pitch * sr + d_heading * cp * cr;
    *roll_out = roll;
    *pitch_out = pitch;
    *heading_out = py_mod(heading, 2.0 * FC_PI);
}
