/* fc_platform: platform_motion of fogcompass.model.platform (static, turntable, sway), for one time. */
#ifndef FC_PLATFORM_H
#define FC_PLATFORM_H

enum { FC_PLATFORM_STATIC = 0, FC_PLATFORM_TURNTABLE = 1, FC_PLATFORM_SWAY = 2 };

typedef struct {
    int mode, positions;
    double heading, pitch, roll, step, dwell_s, slew_rate; /* rad, s, rad/s */
    double sway_amplitude[3], sway_period_s[3], sway_phase[3];
} fc_platform_config;

/* attitude [rad] (heading wrapped to [0, 2 pi)) and body rate relative to NED [rad/s] at time t [s] */
void fc_platform_motion(const fc_platform_config *c, double t, double *roll, double *pitch, double *heading,
                        double rate[3]);

#endif
