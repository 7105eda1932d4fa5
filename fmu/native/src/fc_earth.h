/* fc_earth: Earth rate, WGS-84 normal gravity and ideal IMU readings (fogcompass.model.earth). */
#ifndef FC_EARTH_H
#define FC_EARTH_H

double fc_normal_gravity(double latitude, double height);
/* dcm_body_to_nav: C_b^n = Rz(heading) Ry(pitch) Rx(roll) of the attitude [rad] */
void fc_dcm_body_to_nav(double roll, double pitch, double heading, double c[3][3]);
/* euler_from_dcm: roll, pitch, heading [rad] (heading in [0, 2 pi)) of C_b^n, |pitch| < 90 deg */
void fc_euler_from_dcm(const double c[3][3], double *roll, double *pitch, double *heading);
/* ideal gyro [rad/s] and accelerometer [m/s^2] readings, body FRD, of a unit with the given attitude
   [rad] and body rate relative to NED [rad/s]; w_ie = U [cos lat, 0, -sin lat], f^n = [0, 0, -g] */
void fc_ideal_imu(const double w_ie[3], double g, double roll, double pitch, double heading, const double rate[3],
                  const double acc[3], double gyro[3], double accel[3]);

#endif
