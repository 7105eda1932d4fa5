/* fc_earth: Earth rate, WGS-84 normal gravity and ideal IMU readings (fogcompass.model.earth). */
#ifndef FC_EARTH_H
#define FC_EARTH_H

double fc_normal_gravity(double latitude, double height);
/* ideal gyro [rad/s] and accelerometer [m/s^2] readings, body FRD, of a unit with the given attitude
   [rad] and body rate relative to NED [rad/s]; w_ie = U [cos lat, 0, -sin lat], f^n = [0, 0, -g] */
void fc_ideal_imu(const double w_ie[3], double g, double roll, double pitch, double heading, const double rate[3],
                  double gyro[3], double accel[3]);

#endif
