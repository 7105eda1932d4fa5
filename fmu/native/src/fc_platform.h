/* fc_platform: platform_motion of fogcompass.model.platform (static, turntable, sway) with the table of
   fogcompass.model.table (static, positions, continuous) turning the IMU on it, for one time. */
#ifndef FC_PLATFORM_H
#define FC_PLATFORM_H

enum { FC_PLATFORM_STATIC = 0, FC_PLATFORM_TURNTABLE = 1, FC_PLATFORM_SWAY = 2 };
/* TableKind (the user schedule is not offered by the FMUs) */
enum { FC_TABLE_STATIC = 0, FC_TABLE_POSITIONS = 1, FC_TABLE_CONTINUOUS = 2 };

typedef struct {
    int mode, positions;
    double heading, pitch, roll, step, dwell_s, slew_rate; /* rad, s, rad/s */
    double sway_amplitude[3], sway_period_s[3], sway_phase[3];
    /* the table: TableSchedule(kind, positions, dwell_s, slew_rate [rad/s], rate [rad/s]) */
    int table_kind, table_positions;
    double table_dwell_s, table_slew_rate, table_rate;
    /* sway mode: harmonic heave (down), surge (along the mean heading), lateral (to its right) [m, s] */
    double heave_amplitude, heave_period_s, surge_amplitude, surge_period_s, lateral_amplitude, lateral_period_s;
    double lever[3]; /* the IMU from the roll/pitch centre, vehicle FRD [m] */
} fc_platform_config;

/* the IMU's attitude [rad] (heading wrapped to [0, 2 pi)), its body rate relative to NED [rad/s] and the
   unwrapped table angle [rad] at time t [s]: the vehicle's motion with the table on it, C_b^n = C_v^n Rz(theta),
   w_b = Rz(theta)^T w_v + [0, 0, theta'], and the IMU's acceleration relative to the Earth, NED [m/s^2] */
void fc_platform_motion(const fc_platform_config *c, double t, double *roll, double *pitch, double *heading,
                        double rate[3], double *table_angle, double accel[3]);
/* the table encoder's reading [deg, 0..360) of the unwrapped table angle theta [rad] (degrees, modulo 360) */
double fc_table_encoder_deg(double theta);
/* TableSchedule.angle and rate_at of the table of c at time t [s]: angle [rad], rate [rad/s] */
void fc_table_schedule(const fc_platform_config *c, double t, double *angle, double *rate);

#endif
