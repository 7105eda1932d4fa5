/*
 * fc_rotation: the indexed gyrocompass of fogcompass.model.rotation (method "indexed"), in C.
 *
 * The IMU turns on a table of known angle theta about the vertical; the horizontal gyros read the
 * vehicle-frame horizontal Earth rate h rotated by theta, a body-fixed bias b, the table-rate coupling m
 * and the modelled coloured noise.  A Kalman filter on [h_x, h_y, b_x, b_y, m_x, m_y, (g_1 .. g_M, r, s)_x,
 * (g_1 .. g_M, r, s)_y] is the recursive GLS of h (table_design, TableFilter's _table_kernel for one run,
 * in the same order of operations, so the numbers are the Python model's to rounding).  A block (the mean
 * of m sensor samples) is m ticks holding the mean, the table angle of each tick interpolated from the
 * previous block's angle the shorter way round (block_ticks).  The heading, levelling and sigma are
 * indexed_alignment's (the vehicle-frame vertical rate from the known vertical Earth rate, vertical_rate,
 * not from the z gyro).  O(D^2) per sample, D = 6 + 2 (M + 2) <= FC_TABLE_D_MAX, bounded memory.
 */
#ifndef FC_ROTATION_H
#define FC_ROTATION_H

#include <stdint.h>

#include "fc_gyrocompass.h"

/* noise states per axis: the Gauss-Markov terms, the rate random walk and the MA(1) state */
#define FC_TABLE_WIDTH_MAX (FC_MAX_GM_AXIS + 2)
#define FC_TABLE_D_MAX (6 + 2 * FC_TABLE_WIDTH_MAX)
/* the sums of the ticks: [n, sum z gyro, sum table rate, sum f_v (3), sum f_v^2 (3)] */
#define FC_TABLE_SUMS 9

/* TableDesign: transition (diagonal), process-noise variances, prior variances, the MA(1) cross covariance */
typedef struct {
    int d, width;
    double f[FC_TABLE_D_MAX], q[FC_TABLE_D_MAX], p0[FC_TABLE_D_MAX], cross[FC_TABLE_D_MAX];
    double r;
} fc_table_design;

/* IndexedGyrocompass's state (one run) */
typedef struct {
    double P[FC_TABLE_D_MAX][FC_TABLE_D_MAX], x[FC_TABLE_D_MAX];
    double sums[FC_TABLE_SUMS];
    double angle; /* unwrapped table angle at the end of the last block [rad] */
    int64_t received, ticks;
    double nis; /* summed normalised innovation squared of the ticks (TableFilter.nis) */
} fc_indexed;

/* table_design of the gyro prior of c (c->prior at c->fs): bias_sigma [rad/s], coupling_sigma [rad] */
void fc_table_design_init(fc_table_design *d, const fc_gc_config *c, double bias_sigma, double coupling_sigma);
/* a new filter: the prior covariance, zero state, the table at initial_angle [rad] */
void fc_indexed_reset(fc_indexed *s, const fc_table_design *d, double initial_angle);
/* push_block: the mean of m >= 1 samples, gyro z [rad/s], accel f [m/s^2], ending at table angle [rad] */
void fc_indexed_push_block(const fc_gc_config *c, const fc_table_design *d, fc_indexed *s, const double z[3],
                           const double f[3], int64_t m, double angle);
/* indexed_alignment of the state: 0, or -1 before 4 samples */
int fc_indexed_result(const fc_gc_config *c, const fc_indexed *s, fc_gc_result *r);

#endif
