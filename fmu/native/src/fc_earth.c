/* fc_earth: the expressions of fogcompass.model.earth, in the same order. */
#include "fc_earth.h"

#include <math.h>

#include "fc_tables.h"

#define FC_PI 3.14159265358979323846

double fc_normal_gravity(double latitude, double height)
{
    double s = sin(latitude);
    double s2 = s * s;
    double gamma = FC_GAMMA_E * (1.0 + FC_SOMIGLIANA_K * s2) / sqrt(1.0 - FC_E2 * s2);
    double a = FC_WGS84_A;
    double correction = 1.0 - 2.0 / a * (1.0 + FC_WGS84_F + FC_M_RATIO - 2.0 * FC_WGS84_F * s2) * height
                        + 3.0 * (height * height) / (a * a);
    return gamma * correction;
}

void fc_dcm_body_to_nav(double roll, double pitch, double heading, double c[3][3])
{
    double cr = cos(roll), sr = sin(roll), cp = cos(pitch), sp = sin(pitch), ch = cos(heading), sh = sin(heading);
    c[0][0] = ch * cp;
    c[0][1] = ch * sp * sr - sh * cr;
    c[0][2] = ch * sp * cr + sh * sr;
    c[1][0] = sh * cp;
    c[1][1] = sh * sp * sr + ch * cr;
    c[1][2] = sh * sp * cr - ch * sr;
    c[2][0] = -sp;
    c[2][1] = cp * sr;
    c[2][2] = cp * cr;
}

void fc_euler_from_dcm(const double c[3][3], double *roll, double *pitch, double *heading)
{
    double s = c[2][0] > 1.0 ? 1.0 : (c[2][0] < -1.0 ? -1.0 : c[2][0]);
    double h = fmod(atan2(c[1][0], c[0][0]), 2.0 * FC_PI); /* np.mod: the sign of the divisor */
    if (h < 0.0)
        h += 2.0 * FC_PI;
    *roll = atan2(c[2][1], c[2][2]);
    *pitch = -asin(s);
    *heading = h;
}

void fc_ideal_imu(const double w_ie[3], double g, double roll, double pitch, double heading, const double rate[3],
                  const double acc[3], double gyro[3], double accel[3])
{
    double c[3][3];
    int i;
    fc_dcm_body_to_nav(roll, pitch, heading, c);
    for (i = 0; i < 3; ++i) { /* C_n^b = (C_b^n)^T; f = C_n^b (a - g), g = [0, 0, g] */
        gyro[i] = (c[0][i] * w_ie[0] + c[1][i] * w_ie[1] + c[2][i] * w_ie[2]) + rate[i];
        accel[i] = (c[0][i] * acc[0] + c[1][i] * acc[1]) + c[2][i] * (acc[2] - g);
    }
}
