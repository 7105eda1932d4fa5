/* fc_rotation: the expressions of fogcompass.model.rotation, in the same order (see fc_rotation.h). */
#include "fc_rotation.h"

#include <math.h>
#include <string.h>

#include "fc_tables.h"

#define FC_PI 3.14159265358979323846

void fc_table_design_init(fc_table_design *d, const fc_gc_config *c, double bias_sigma, double coupling_sigma)
{
    const fc_prior *pr = &c->prior;
    double s2 = pr->white_sigma * pr->white_sigma, h0 = FC_TABLE_RATE_PRIOR_SCALE * FC_EARTH_RATE;
    double bf[FC_TABLE_WIDTH_MAX], bq[FC_TABLE_WIDTH_MAX], bp[FC_TABLE_WIDTH_MAX], bc[FC_TABLE_WIDTH_MAX];
    int i, j, w = 0;
    memset(d, 0, sizeof(*d));
    for (i = 0; i < 6; ++i)
        d->f[i] = 1.0;
    d->p0[0] = d->p0[1] = h0 * h0;
    d->p0[2] = d->p0[3] = bias_sigma * bias_sigma;
    d->p0[4] = d->p0[5] = coupling_sigma * coupling_sigma;
    for (j = 0; j < pr->nlow; ++j, ++w) { /* Gauss-Markov, stationary from power-on */
        double s = pr->gm_sigma[j], a = c->low_a[j];
        bf[w] = a;
        bq[w] = s * s * (1.0 - a * a);
        bp[w] = s * s;
        bc[w] = 0.0;
    }
    if (pr->rrw_step > 0) { /* the rate random walk, q^2 at sample 0 */
        bf[w] = 1.0;
        bq[w] = pr->rrw_step * pr->rrw_step;
        bp[w] = pr->rrw_step * pr->rrw_step;
        bc[w] = 0.0;
        ++w;
    }
    if (pr->theta != 0.0) { /* s_k = theta e_k, its noise correlated with the measurement's */
        bf[w] = 0.0;
        bq[w] = pr->theta * pr->theta * s2;
        bp[w] = pr->theta * pr->theta * s2;
        bc[w] = pr->theta * s2;
        ++w;
    }
    d->width = w;
    d->d = 6 + 2 * w;
    for (i = 0; i < 2; ++i)
        for (j = 0; j < w; ++j) {
            d->f[6 + i * w + j] = bf[j];
            d->q[6 + i * w + j] = bq[j];
            d->p0[6 + i * w + j] = bp[j];
            d->cross[6 + i * w + j] = bc[j];
        }
    d->r = s2 > FC_TABLE_MIN_VARIANCE ? s2 : FC_TABLE_MIN_VARIANCE;
}

void fc_indexed_reset(fc_indexed *s, const fc_table_design *d, double initial_angle)
{
    int i;
    memset(s, 0, sizeof(*s));
    for (i = 0; i < d->d; ++i)
        s->P[i][i] = d->p0[i];
    s->angle = initial_angle;
}

/* one tick of _table_kernel (one run): measurement (zx, zy), table angle cos/sin c, sn, table rate w */
static void kernel_tick(const fc_table_design *dz, fc_indexed *st, double zx, double zy, double c, double sn,
                        double w)
{
    const int d = dz->d, width = dz->width, b0 = 6, b1 = 6 + width;
    const double *f = dz->f, *q = dz->q, *cross = dz->cross, r = dz->r;
    double (*P)[FC_TABLE_D_MAX] = st->P, *x = st->x;
    double ph[FC_TABLE_D_MAX][2], kg[FC_TABLE_D_MAX][2];
    double sxx, sxy, syy, det, ixx, ixy, iyy, hx, hy, vx, vy;
    int i, j;
    /* ph = P H^T; H row x: [c, s, 1, 0, w, 0, 1.. (block x), 0..], row y: [-s, c, 0, 1, 0, w, 0.., 1..] */
    for (i = 0; i < d; ++i) {
        double p0 = P[i][0], p1 = P[i][1];
        double ax = c * p0 + sn * p1 + P[i][2] + w * P[i][4];
        double ay = -sn * p0 + c * p1 + P[i][3] + w * P[i][5];
        for (j = 0; j < width; ++j) {
            ax += P[i][b0 + j];
            ay += P[i][b1 + j];
        }
        ph[i][0] = ax;
        ph[i][1] = ay;
    }
    /* innovation covariance (2 x 2) */
    sxx = c * ph[0][0] + sn * ph[1][0] + ph[2][0] + w * ph[4][0] + r;
    sxy = c * ph[0][1] + sn * ph[1][1] + ph[2][1] + w * ph[4][1];
    syy = -sn * ph[0][1] + c * ph[1][1] + ph[3][1] + w * ph[5][1] + r;
    for (j = 0; j < width; ++j) {
        sxx += ph[b0 + j][0];
        sxy += ph[b0 + j][1];
        syy += ph[b1 + j][1];
    }
    det = sxx * syy - sxy * sxy;
    ixx = syy / det;
    ixy = -sxy / det;
    iyy = sxx / det;
    /* K = (F P H^T + S) Sigma^-1; the cross term S of the MA(1) state couples each axis' block to its own row */
    for (i = 0; i < d; ++i) {
        double gx = f[i] * ph[i][0], gy = f[i] * ph[i][1];
        if (cross[i] != 0.0) {
            if (i < b1)
                gx += cross[i];
            else
                gy += cross[i];
        }
        kg[i][0] = gx * ixx + gy * ixy;
        kg[i][1] = gx * ixy + gy * iyy;
    }
    /* the state */
    hx = c * x[0] + sn * x[1] + x[2] + w * x[4];
    hy = -sn * x[0] + c * x[1] + x[3] + w * x[5];
    for (j = 0; j < width; ++j) {
        hx += x[b0 + j];
        hy += x[b1 + j];
    }
    vx = zx - hx;
    vy = zy - hy;
    st->nis += vx * vx * ixx + 2.0 * vx * vy * ixy + vy * vy * iyy;
    for (i = 0; i < d; ++i)
        x[i] = f[i] * x[i] + kg[i][0] * vx + kg[i][1] * vy;
    /* P <- F P F + Q - K Sigma K^T */
    for (i = 0; i < d; ++i) {
        double ax = kg[i][0] * sxx + kg[i][1] * sxy, ay = kg[i][0] * sxy + kg[i][1] * syy;
        for (j = i; j < d; ++j) {
            double v = f[i] * f[j] * P[i][j] - (ax * kg[j][0] + ay * kg[j][1]);
            if (i == j)
                v += q[i];
            P[i][j] = v;
            P[j][i] = v;
        }
    }
}

/* numpy's pairwise sum (np.add.reduce of a 1-d array) of n copies of v: the sum of the block's held samples */
static double pairwise_const(double v, int64_t n)
{
    if (n < 8) {
        double res = 0.0;
        int64_t i;
        for (i = 0; i < n; ++i)
            res += v;
        return res;
    }
    if (n <= 128) {
        double r[8], res;
        int64_t i;
        int j;
        for (j = 0; j < 8; ++j)
            r[j] = v;
        for (i = 8; i < n - (n % 8); i += 8)
            for (j = 0; j < 8; ++j)
                r[j] += v;
        res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for (; i < n; ++i)
            res += v;
        return res;
    }
    {
        int64_t n2 = n / 2;
        n2 -= n2 % 8;
        return pairwise_const(v, n2) + pairwise_const(v, n - n2);
    }
}

void fc_indexed_push_block(const fc_gc_config *c, const fc_table_design *d, fc_indexed *s, const double z[3],
                           const double f[3], int64_t m, double angle)
{
    /* block_ticks: linear at the ticks' mid-times, the shorter way round; the rate the change over the block */
    double prev = s->angle, delta = fc_gc_mod(angle - prev + FC_PI, 2.0 * FC_PI) - FC_PI;
    double rate = delta * c->fs / (double)m, fsum[3] = {0.0, 0.0, 0.0}, fsq[3] = {0.0, 0.0, 0.0};
    double nis_before = s->nis;
    int64_t k;
    int j;
    for (k = 0; k < m; ++k) {
        double th = prev + delta * (((double)k + 0.5) / (double)m), ct = cos(th), st = sin(th), fv[3];
        kernel_tick(d, s, z[0], z[1], ct, st, rate);
        fv[0] = ct * f[0] - st * f[1]; /* Rz(theta) f_b: the vehicle-frame specific force */
        fv[1] = st * f[0] + ct * f[1];
        fv[2] = f[2];
        for (j = 0; j < 3; ++j) {
            fsum[j] += fv[j];
            fsq[j] += fv[j] * fv[j];
        }
    }
    s->sums[0] += (double)m;
    s->sums[1] += pairwise_const(z[2], m);
    s->sums[2] += pairwise_const(rate, m);
    for (j = 0; j < 3; ++j) {
        s->sums[3 + j] += fsum[j];
        s->sums[6 + j] += fsq[j];
    }
    /* a held mean of m samples: its ticks' innovations count m times (IndexedGyrocompass.push_block) */
    s->nis = nis_before + (double)m * (s->nis - nis_before);
    s->ticks += m;
    s->angle = prev + delta;
    s->received += m;
}

/* vertical_rate: the vehicle-frame z rate [rad/s] that makes the levelled vertical -U sin(lat), from the
 * horizontal h (2) [rad/s] and the roll and pitch of f (3) [m/s^2] */
static double vertical_rate(const double h[2], const double f[3], double latitude)
{
    double roll, pitch, cr, sr, cp, sp, z1;
    fc_gc_level(f, &roll, &pitch);
    cr = cos(roll);
    sr = sin(roll);
    cp = cos(pitch);
    sp = sin(pitch);
    z1 = (-FC_EARTH_RATE * sin(latitude) + sp * h[0]) / cp; /* z2 = -sp w_x + cp z1 = -U sin(lat) */
    return (z1 - sr * h[1]) / cr;                            /* z1 = sr w_y + cr w_z */
}

/* indexed_alignment's heading_of: the heading of h (2) with w_z from vertical_rate and the levelling of f */
static double indexed_heading(const fc_gc_config *c, const double h[2], const double f[3])
{
    double w[3];
    w[0] = h[0];
    w[1] = h[1];
    w[2] = vertical_rate(h, f, c->latitude);
    return fc_gc_heading(c->formula, w, f, c->latitude);
}

static double wrap_diff(double a, double b) { return fc_gc_mod(a - b + FC_PI, 2.0 * FC_PI) - FC_PI; }

/* q^T P q over the 2 x 2 horizontal block of the filter covariance, in numpy's (q @ p) @ q order */
static double quad2(const fc_indexed *s, const double q[2])
{
    double v0 = q[0] * s->P[0][0] + q[1] * s->P[1][0], v1 = q[0] * s->P[0][1] + q[1] * s->P[1][1];
    return v0 * q[0] + v1 * q[1];
}

int fc_indexed_result(const fc_gc_config *c, const fc_indexed *s, fc_gc_result *r)
{
    double n = s->sums[0], h[2], f_mean[3], f_var[3], jac[2], dz[2], var, q, cr, cp;
    const double step = 1e-3 * FC_EARTH_RATE, f_step = 1e-6 * 9.8;
    int i;
    if (n < 4)
        return -1;
    memset(r, 0, sizeof(*r));
    for (i = 0; i < 3; ++i) {
        double v;
        f_mean[i] = s->sums[3 + i] / n;
        v = s->sums[6 + i] / n - f_mean[i] * f_mean[i];
        f_var[i] = (v > 0.0 ? v : 0.0) / n + c->accel_bias_sigma * c->accel_bias_sigma;
    }
    h[0] = s->x[0];
    h[1] = s->x[1];
    r->heading = indexed_heading(c, h, f_mean);
    /* central differences: h with its full 2 x 2 covariance, then each f_mean component with its variance,
     * w_z re-derived from the vertical Earth rate each time */
    for (i = 0; i < 2; ++i) {
        double up[2] = {h[0], h[1]}, dn[2] = {h[0], h[1]};
        up[i] += step;
        dn[i] -= step;
        jac[i] = wrap_diff(indexed_heading(c, up, f_mean), indexed_heading(c, dn, f_mean)) / (2.0 * step);
    }
    var = quad2(s, jac);
    var = var < 0.0 ? 0.0 : var; /* max(var, 0.0) */
    for (i = 0; i < 3; ++i) {
        double up[3], dn[3];
        if (!(f_var[i] > 0))
            continue;
        memcpy(up, f_mean, sizeof(up));
        memcpy(dn, f_mean, sizeof(dn));
        up[i] += f_step;
        dn[i] -= f_step;
        q = wrap_diff(indexed_heading(c, h, up), indexed_heading(c, h, dn)) / (2.0 * f_step);
        var += q * q * f_var[i];
    }
    r->heading_sigma = isfinite(r->heading) ? sqrt(var) : INFINITY;
    {
        double fn = sqrt(f_mean[0] * f_mean[0] + f_mean[1] * f_mean[1] + f_mean[2] * f_mean[2]);
        if (!(fn >= FC_LEVEL_F_MIN && fn <= FC_LEVEL_F_MAX))
            r->heading_sigma = INFINITY; /* the accelerometers do not see gravity */
    }
    fc_gc_level(f_mean, &r->roll, &r->pitch);
    /* the model test (indexed_alignment): the mean normalised innovation squared per component */
    r->motion_decided = n >= FC_MIN_DECISION_BLOCKS;
    r->is_static = r->motion_decided && s->nis / (2.0 * n) <= FC_INDEXED_NIS_LIMIT;
    if (r->motion_decided && !r->is_static)
        r->heading_sigma = INFINITY; /* the turning-table model does not hold: no estimate */
    r->aligned = isfinite(r->heading) && r->heading_sigma <= c->requirement && r->is_static;
    r->duration_s = n / c->fs;
    r->rate[0] = h[0];
    r->rate[1] = h[1];
    r->rate[2] = vertical_rate(h, f_mean, c->latitude);
    cr = cos(r->roll);
    cp = cos(r->pitch);
    dz[0] = sin(r->pitch) / (cr * cp);
    dz[1] = -sin(r->roll) * cp / (cr * cp);
    r->rate_sigma[0] = sqrt(s->P[0][0] < 0.0 ? 0.0 : s->P[0][0]);
    r->rate_sigma[1] = sqrt(s->P[1][1] < 0.0 ? 0.0 : s->P[1][1]);
    q = quad2(s, dz);
    r->rate_sigma[2] = sqrt(q < 0.0 ? 0.0 : q);
    return 0;
}
