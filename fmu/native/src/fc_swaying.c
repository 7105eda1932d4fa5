/* fc_swaying: fogcompass.model.strapdown and fogcompass.model.moving_base in C (see fc_swaying.h). */
#include "fc_swaying.h"

#include <math.h>
#include <string.h>

#include "fc_earth.h"

#define FC_PI 3.14159265358979323846

/* --- increments (strapdown._increments_kernel, one sample at a time) ---------------------------- */
void fc_inc_init(fc_inc *s)
{
    memset(s, 0, sizeof(*s));
    fc_inc_begin(s);
}

void fc_inc_begin(fc_inc *s)
{
    s->acc[0] = 1.0;
    s->acc[1] = s->acc[2] = s->acc[3] = 0.0;
    s->acc[4] = s->acc[5] = s->acc[6] = 0.0;
}

void fc_inc_sample(fc_inc *s, const double gyro[3], const double accel[3], double dt)
{
    double q0 = s->acc[0], q1 = s->acc[1], q2 = s->acc[2], q3 = s->acc[3];
    double *c = s->carry;
    int have = c[0] != 0.0;
    double pax = c[1], pay = c[2], paz = c[3], pvx = c[4], pvy = c[5], pvz = c[6];
    double ax = gyro[0] * dt, ay = gyro[1] * dt, az = gyro[2] * dt;
    double dvx = accel[0] * dt, dvy = accel[1] * dt, dvz = accel[2] * dt;
    double ux = dvx + 0.5 * (ay * dvz - az * dvy);
    double uy = dvy + 0.5 * (az * dvx - ax * dvz);
    double uz = dvz + 0.5 * (ax * dvy - ay * dvx);
    double px = ax, py = ay, pz = az;
    double r00, r01, r02, r10, r11, r12, r20, r21, r22, ang, sn, cs, d0, d1, d2, d3, n0, n1, n2, n3, nrm;
    if (have) {
        ux += ((pay * dvz - paz * dvy) + (pvy * az - pvz * ay)) / 12.0;
        uy += ((paz * dvx - pax * dvz) + (pvz * ax - pvx * az)) / 12.0;
        uz += ((pax * dvy - pay * dvx) + (pvx * ay - pvy * ax)) / 12.0;
        px += (pay * az - paz * ay) / 12.0;
        py += (paz * ax - pax * az) / 12.0;
        pz += (pax * ay - pay * ax) / 12.0;
    }
    r00 = q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3;
    r01 = 2.0 * (q1 * q2 - q0 * q3);
    r02 = 2.0 * (q1 * q3 + q0 * q2);
    r10 = 2.0 * (q1 * q2 + q0 * q3);
    r11 = q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3;
    r12 = 2.0 * (q2 * q3 - q0 * q1);
    r20 = 2.0 * (q1 * q3 - q0 * q2);
    r21 = 2.0 * (q2 * q3 + q0 * q1);
    r22 = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3;
    s->acc[4] += r00 * ux + r01 * uy + r02 * uz;
    s->acc[5] += r10 * ux + r11 * uy + r12 * uz;
    s->acc[6] += r20 * ux + r21 * uy + r22 * uz;
    ang = sqrt(px * px + py * py + pz * pz);
    if (ang > 1e-12) {
        sn = sin(0.5 * ang) / ang;
        cs = cos(0.5 * ang);
    } else {
        sn = 0.5 - ang * ang / 48.0;
        cs = 1.0 - ang * ang / 8.0;
    }
    d0 = cs;
    d1 = sn * px;
    d2 = sn * py;
    d3 = sn * pz;
    n0 = q0 * d0 - q1 * d1 - q2 * d2 - q3 * d3;
    n1 = q0 * d1 + q1 * d0 + q2 * d3 - q3 * d2;
    n2 = q0 * d2 - q1 * d3 + q2 * d0 + q3 * d1;
    n3 = q0 * d3 + q1 * d2 - q2 * d1 + q3 * d0;
    nrm = sqrt(n0 * n0 + n1 * n1 + n2 * n2 + n3 * n3);
    s->acc[0] = n0 / nrm;
    s->acc[1] = n1 / nrm;
    s->acc[2] = n2 / nrm;
    s->acc[3] = n3 / nrm;
    c[0] = 1.0;
    c[1] = ax;
    c[2] = ay;
    c[3] = az;
    c[4] = dvx;
    c[5] = dvy;
    c[6] = dvz;
}

void fc_inc_result(const fc_inc *s, double out[6])
{
    double q0 = s->acc[0], q1 = s->acc[1], q2 = s->acc[2], q3 = s->acc[3], sv, f;
    if (q0 < 0.0) {
        q0 = -q0;
        q1 = -q1;
        q2 = -q2;
        q3 = -q3;
    }
    sv = sqrt(q1 * q1 + q2 * q2 + q3 * q3);
    f = sv > 1e-300 ? 2.0 * atan2(sv, q0) / sv : 2.0;
    out[0] = f * q1;
    out[1] = f * q2;
    out[2] = f * q3;
    out[3] = s->acc[4];
    out[4] = s->acc[5];
    out[5] = s->acc[6];
}

/* --- the swaying gyrocompass ---------------------------------------------------------------- */
void fc_sw_config_init(fc_sw_config *c, const fc_gyro_terms gyro[3], const fc_accel_terms accel[3], double latitude,
                       double fs, double requirement, double position_sigma_m, double turn_on_deg_h)
{
    int ax, i, gmax = 0;
    memset(c, 0, sizeof(*c));
    c->latitude = latitude;
    c->fs = fs;
    c->gravity = fc_normal_gravity(latitude, 0.0);
    c->requirement = requirement;
    c->epoch_n = (int64_t)llround(FC_SW_EPOCH_S * fs);
    if (c->epoch_n < 1)
        c->epoch_n = 1;
    for (ax = 0; ax < 3; ++ax) {
        int cnt = gyro[ax].bias_instability_deg_h > 0 ? gyro[ax].flicker_count : 0;
        if (cnt > gmax)
            gmax = cnt;
    }
    c->gs = gmax + 1;
    c->n = FC_SW_IB + 3 * c->gs + 3;
    for (ax = 0; ax < 3; ++ax) {
        const fc_gyro_terms *g = &gyro[ax];
        double theta = g->ma1_theta, white = g->arw_deg_sqrt_h * FC_DEG_PER_SQRT_H * sqrt(fs) / (1.0 + theta);
        double rrw = g->rrw_deg_h_sqrt_h * FC_DEG_PER_H_PER_SQRT_H / sqrt(fs), wd;
        if (g->bias_instability_deg_h > 0) {
            for (i = 0; i < g->flicker_count; ++i) {
                double sg = g->bias_instability_deg_h * FC_DEG_PER_H * g->flicker_sigma_factors[i];
                c->dec[ax][i] = exp(-1.0 / (fs * g->flicker_times_s[i]));
                c->var[ax][i] = sg * sg;
                c->bias_p0[ax][i] = sg * sg;
            }
        }
        c->dec[ax][c->gs - 1] = 1.0;
        c->rwq[ax][c->gs - 1] = rrw * rrw;
        {
            double to = (turn_on_deg_h >= 0 ? turn_on_deg_h : g->turn_on_bias_sigma_deg_h) * FC_DEG_PER_H;
            c->bias_p0[ax][c->gs - 1] = to * to;
        }
        wd = white * (1.0 + theta) / sqrt(fs);
        c->gw[ax] = wd * wd;
        c->aw[ax] = (accel[ax].vrw_m_s_sqrt_h / 60.0) * (accel[ax].vrw_m_s_sqrt_h / 60.0);
        c->accel_bias_var[ax] = accel[ax].bias_m_s2 * accel[ax].bias_m_s2 + accel[ax].bias_sigma_m_s2 * accel[ax].bias_sigma_m_s2;
    }
    c->position_var = position_sigma_m * position_sigma_m;
    c->velocity_var = FC_SW_VELOCITY_SIGMA * FC_SW_VELOCITY_SIGMA;
}

void fc_sw_reset(const fc_sw_config *c, fc_sw_stream *s)
{
    int i, ax, g, gs = c->gs;
    memset(s, 0, sizeof(*s));
    s->nav[0] = 1.0;
    for (i = 0; i < 6; ++i)
        s->P[i][i] = FC_SW_M_PRIOR_VAR;
    for (i = 0; i < 3; ++i) {
        s->P[FC_SW_IV + i][FC_SW_IV + i] = c->velocity_var;
        s->P[FC_SW_IS + i][FC_SW_IS + i] = c->position_var / (FC_SW_W0 * FC_SW_W0);
        s->P[FC_SW_IS + 3 + i][FC_SW_IS + 3 + i] = c->position_var;
        s->P[FC_SW_IP + i][FC_SW_IP + i] = c->position_var;
        s->P[FC_SW_IP + i][FC_SW_IS + 3 + i] = s->P[FC_SW_IS + 3 + i][FC_SW_IP + i] = -c->position_var;
    }
    for (ax = 0; ax < 3; ++ax) {
        for (g = 0; g < gs; ++g) {
            int k = FC_SW_IB + ax * gs + g;
            s->P[k][k] = c->bias_p0[ax][g];
        }
        s->P[FC_SW_IB + 3 * gs + ax][FC_SW_IB + 3 * gs + ax] = c->accel_bias_var[ax];
    }
}

static void sway_matrices(double h, double w0, double zeta, double svar, double out[2][2][2])
{
    double a = zeta * w0, wd = w0 * sqrt(1.0 - zeta * zeta), e = exp(-a * h), c = cos(wd * h), sn = sin(wd * h);
    double f00 = e * (c + a / wd * sn), f01 = e * sn / wd, f10 = -e * w0 * w0 * sn / wd, f11 = e * (c - a / wd * sn);
    double vy = svar / (w0 * w0);
    out[0][0][0] = f00;
    out[0][0][1] = f01;
    out[0][1][0] = f10;
    out[0][1][1] = f11;
    out[1][0][0] = vy - (f00 * f00 * vy + f01 * f01 * svar);
    out[1][0][1] = -(f00 * f10 * vy + f01 * f11 * svar);
    out[1][1][0] = out[1][0][1];
    out[1][1][1] = svar - (f10 * f10 * vy + f11 * f11 * svar);
}

/* moving_base._epoch_kernel */
static void epoch(const fc_sw_config *cf, fc_sw_stream *s, double h, int64_t nsamp, const double cbar[3][3],
                  const double fbar[3], const double z[3], const double pg[3], const double sway[2][2][2])
{
    int n = cf->n, gs = cf->gs, ia = FC_SW_IB + 3 * gs, i, j, k, r_, ax, g, rr, c, sc;
    double fx[3][3], fb[3][3], h2 = h * h, h3 = h2 * h, h4, h5, d[FC_SW_NMAX], xn[FC_SW_ND];
    double w[3][3], wa[3][3], fw[3][3], fwf[3][3];
    double (*F)[FC_SW_NMAX] = s->F, (*T)[FC_SW_NMAX] = s->T, (*P)[FC_SW_NMAX] = s->P, *x = s->x;
    double e0, e1, e2, d0, d1, d2, nb0, nb1, nb2, xbar[FC_SW_NMAX], gbar[3], sd[3][3], se[3][3], hrow[FC_SW_NMAX],
        ph[FC_SW_NMAX];
    memset(fx, 0, sizeof(fx));
    fx[0][1] = -fbar[2];
    fx[0][2] = fbar[1];
    fx[1][0] = fbar[2];
    fx[1][2] = -fbar[0];
    fx[2][0] = -fbar[1];
    fx[2][1] = fbar[0];
    for (i = 0; i < 3; ++i)
        for (j = 0; j < 3; ++j) {
            double acc = 0.0;
            for (k = 0; k < 3; ++k)
                acc -= fx[i][k] * cbar[k][j];
            fb[i][j] = acc;
        }
    for (i = 0; i < FC_SW_ND; ++i)
        for (c = 0; c < n; ++c)
            F[i][c] = 0.0;
    for (r_ = 0; r_ < 3; ++r_) {
        F[9 + r_][FC_SW_IS + r_] = sway[0][0][0];
        F[9 + r_][FC_SW_IS + 3 + r_] = sway[0][0][1];
        F[12 + r_][FC_SW_IS + r_] = sway[0][1][0];
        F[12 + r_][FC_SW_IS + 3 + r_] = sway[0][1][1];
        F[r_][FC_SW_IPHI + r_] = 1.0;
        F[3 + r_][FC_SW_IV + r_] = 1.0;
        F[6 + r_][FC_SW_IP + r_] = 1.0;
        F[6 + r_][FC_SW_IV + r_] = h;
        for (c = 0; c < 3; ++c) {
            F[3 + r_][FC_SW_IPHI + c] = fx[r_][c] * h;
            F[6 + r_][FC_SW_IPHI + c] = fx[r_][c] * 0.5 * h2;
            F[3 + r_][ia + c] = cbar[r_][c] * h;
            F[6 + r_][ia + c] = cbar[r_][c] * 0.5 * h2;
        }
        for (ax = 0; ax < 3; ++ax)
            for (g = 0; g < gs; ++g) {
                int col = FC_SW_IB + ax * gs + g;
                F[r_][col] = -cbar[r_][ax] * h;
                F[3 + r_][col] = fb[r_][ax] * 0.5 * h2;
                F[6 + r_][col] = fb[r_][ax] * h3 / 6.0;
            }
    }
    for (i = 0; i < n; ++i)
        d[i] = 1.0;
    for (ax = 0; ax < 3; ++ax)
        for (g = 0; g < gs; ++g)
            d[FC_SW_IB + ax * gs + g] = pow(cf->dec[ax][g], (double)nsamp);
    for (rr = 0; rr < n; ++rr) {
        if (rr >= FC_SW_IPHI && rr < FC_SW_IB) {
            int fi = rr - FC_SW_IPHI;
            for (c = 0; c < n; ++c) {
                double acc = 0.0;
                for (k = 0; k < n; ++k) {
                    double fk = F[fi][k];
                    if (fk != 0.0)
                        acc += fk * P[k][c];
                }
                T[rr][c] = acc;
            }
        } else {
            for (c = 0; c < n; ++c)
                T[rr][c] = d[rr] * P[rr][c];
        }
    }
    for (rr = 0; rr < n; ++rr)
        for (sc = 0; sc < n; ++sc) {
            if (sc >= FC_SW_IPHI && sc < FC_SW_IB) {
                int fi = sc - FC_SW_IPHI;
                double acc = 0.0;
                for (k = 0; k < n; ++k) {
                    double fk = F[fi][k];
                    if (fk != 0.0)
                        acc += T[rr][k] * fk;
                }
                P[rr][sc] = acc;
            } else {
                P[rr][sc] = T[rr][sc] * d[sc];
            }
        }
    for (i = 0; i < FC_SW_ND; ++i) {
        double acc = 0.0;
        for (k = 0; k < n; ++k)
            acc += F[i][k] * x[k];
        xn[i] = acc;
    }
    for (i = 0; i < n; ++i)
        if (!(i >= FC_SW_IPHI && i < FC_SW_IB))
            x[i] *= d[i];
    for (i = 0; i < FC_SW_ND; ++i)
        x[FC_SW_IPHI + i] = xn[i];
    for (i = 0; i < 3; ++i)
        for (j = 0; j < 3; ++j) {
            double a1 = 0.0, a2 = 0.0;
            for (k = 0; k < 3; ++k) {
                a1 += cbar[i][k] * cf->gw[k] * cbar[j][k];
                a2 += cbar[i][k] * cf->aw[k] * cbar[j][k];
            }
            w[i][j] = a1;
            wa[i][j] = a2;
        }
    for (i = 0; i < 3; ++i)
        for (j = 0; j < 3; ++j) {
            double acc = 0.0;
            for (k = 0; k < 3; ++k)
                acc += fx[i][k] * w[k][j];
            fw[i][j] = acc;
        }
    for (i = 0; i < 3; ++i)
        for (j = 0; j < 3; ++j) {
            double acc = 0.0;
            for (k = 0; k < 3; ++k)
                acc += fw[i][k] * fx[j][k];
            fwf[i][j] = acc;
        }
    h4 = h2 * h2;
    h5 = h4 * h;
    for (i = 0; i < 3; ++i)
        for (j = 0; j < 3; ++j) {
            double qpp = w[i][j] * h, qvp = fw[i][j] * 0.5 * h2, qvv = fwf[i][j] * h3 / 3.0 + wa[i][j] * h;
            double qxp = fw[i][j] * h3 / 6.0, qxv = fwf[i][j] * h4 / 8.0 + wa[i][j] * 0.5 * h2;
            double qxx = fwf[i][j] * h5 / 20.0 + wa[i][j] * h3 / 3.0;
            P[FC_SW_IPHI + i][FC_SW_IPHI + j] += qpp;
            P[FC_SW_IV + i][FC_SW_IPHI + j] += qvp;
            P[FC_SW_IPHI + j][FC_SW_IV + i] += qvp;
            P[FC_SW_IV + i][FC_SW_IV + j] += qvv;
            P[FC_SW_IP + i][FC_SW_IPHI + j] += qxp;
            P[FC_SW_IPHI + j][FC_SW_IP + i] += qxp;
            P[FC_SW_IP + i][FC_SW_IV + j] += qxv;
            P[FC_SW_IV + j][FC_SW_IP + i] += qxv;
            P[FC_SW_IP + i][FC_SW_IP + j] += qxx;
        }
    for (i = 0; i < 3; ++i) {
        P[FC_SW_IS + i][FC_SW_IS + i] += sway[1][0][0];
        P[FC_SW_IS + i][FC_SW_IS + 3 + i] += sway[1][0][1];
        P[FC_SW_IS + 3 + i][FC_SW_IS + i] += sway[1][1][0];
        P[FC_SW_IS + 3 + i][FC_SW_IS + 3 + i] += sway[1][1][1];
    }
    for (ax = 0; ax < 3; ++ax)
        for (g = 0; g < gs; ++g) {
            int kk = FC_SW_IB + ax * gs + g;
            double a_n = pow(cf->dec[ax][g], (double)nsamp);
            P[kk][kk] += cf->var[ax][g] * (1.0 - a_n * a_n) + cf->rwq[ax][g] * (double)nsamp;
        }
    /* measurement: z_i = N_i pg_N + E_i pg_E + D_i pg_D + P_i + sway_i, N = E x D linearised */
    e0 = x[0];
    e1 = x[1];
    e2 = x[2];
    d0 = x[3];
    d1 = x[4];
    d2 = x[5];
    nb0 = e1 * d2 - e2 * d1;
    nb1 = e2 * d0 - e0 * d2;
    nb2 = e0 * d1 - e1 * d0;
    memcpy(xbar, x, sizeof(double) * (size_t)n);
    gbar[0] = nb0 * pg[0] + e0 * pg[1] + d0 * pg[2] + x[FC_SW_IP] + x[FC_SW_IS + 3];
    gbar[1] = nb1 * pg[0] + e1 * pg[1] + d1 * pg[2] + x[FC_SW_IP + 1] + x[FC_SW_IS + 4];
    gbar[2] = nb2 * pg[0] + e2 * pg[1] + d2 * pg[2] + x[FC_SW_IP + 2] + x[FC_SW_IS + 5];
    memset(sd, 0, sizeof(sd));
    memset(se, 0, sizeof(se));
    sd[0][1] = -d2;
    sd[0][2] = d1;
    sd[1][0] = d2;
    sd[1][2] = -d0;
    sd[2][0] = -d1;
    sd[2][1] = d0;
    se[0][1] = -e2;
    se[0][2] = e1;
    se[1][0] = e2;
    se[1][2] = -e0;
    se[2][0] = -e1;
    se[2][1] = e0;
    for (i = 0; i < 3; ++i) {
        double sv = FC_SW_MEASUREMENT_SIGMA * FC_SW_MEASUREMENT_SIGMA, pred = gbar[i], nu;
        for (c = 0; c < n; ++c)
            hrow[c] = 0.0;
        for (j = 0; j < 3; ++j) {
            hrow[j] = -sd[i][j] * pg[0];
            hrow[3 + j] = se[i][j] * pg[0];
        }
        hrow[i] += pg[1];
        hrow[3 + i] += pg[2];
        hrow[FC_SW_IP + i] = 1.0;
        hrow[FC_SW_IS + 3 + i] = 1.0;
        for (rr = 0; rr < n; ++rr) {
            double acc = 0.0;
            for (c = 0; c < FC_SW_IB; ++c) {
                double hc = hrow[c];
                if (hc != 0.0)
                    acc += P[rr][c] * hc;
            }
            ph[rr] = acc;
        }
        for (c = 0; c < FC_SW_IB; ++c) {
            sv += hrow[c] * ph[c];
            pred += hrow[c] * (x[c] - xbar[c]);
        }
        nu = z[i] - pred;
        s->nis[0] += nu * nu / sv;
        s->nis[1] += 1.0;
        for (rr = 0; rr < n; ++rr)
            x[rr] += ph[rr] * nu / sv;
        for (rr = 0; rr < n; ++rr) {
            double kr = ph[rr] / sv;
            for (c = 0; c < n; ++c)
                P[rr][c] -= kr * ph[c];
        }
        for (rr = 0; rr < n; ++rr)
            for (c = rr + 1; c < n; ++c) {
                double m_ = 0.5 * (P[rr][c] + P[c][rr]);
                P[rr][c] = m_;
                P[c][rr] = m_;
            }
    }
}

/* moving_base._blocks_kernel for one block */
void fc_sw_push_block(const fc_sw_config *cf, fc_sw_stream *s, const double dth[3], const double dvs[3], int64_t m)
{
    double *nav = s->nav, hb = (double)m / cf->fs;
    double q0 = nav[0], q1 = nav[1], q2 = nav[2], q3 = nav[3];
    double c00 = q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3, c01 = 2.0 * (q1 * q2 - q0 * q3), c02 = 2.0 * (q1 * q3 + q0 * q2);
    double c10 = 2.0 * (q1 * q2 + q0 * q3), c11 = q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3, c12 = 2.0 * (q2 * q3 - q0 * q1);
    double c20 = 2.0 * (q1 * q3 - q0 * q2), c21 = 2.0 * (q2 * q3 + q0 * q1), c22 = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3;
    double ux = dvs[0], uy = dvs[1], uz = dvs[2], vx, vy, vz, px, py, pz, ang, sn, cs, d0, d1, d2, d3, n0, n1, n2, n3,
        nrm, hh;
    double e00, e01, e02, e10, e11, e12, e20, e21, e22;
    vx = nav[4] + c00 * ux + c01 * uy + c02 * uz;
    vy = nav[5] + c10 * ux + c11 * uy + c12 * uz;
    vz = nav[6] + c20 * ux + c21 * uy + c22 * uz;
    nav[7] += 0.5 * (nav[4] + vx) * hb;
    nav[8] += 0.5 * (nav[5] + vy) * hb;
    nav[9] += 0.5 * (nav[6] + vz) * hb;
    nav[4] = vx;
    nav[5] = vy;
    nav[6] = vz;
    px = dth[0];
    py = dth[1];
    pz = dth[2];
    ang = sqrt(px * px + py * py + pz * pz);
    if (ang > 1e-12) {
        sn = sin(0.5 * ang) / ang;
        cs = cos(0.5 * ang);
    } else {
        sn = 0.5 - ang * ang / 48.0;
        cs = 1.0 - ang * ang / 8.0;
    }
    d0 = cs;
    d1 = sn * px;
    d2 = sn * py;
    d3 = sn * pz;
    n0 = q0 * d0 - q1 * d1 - q2 * d2 - q3 * d3;
    n1 = q0 * d1 + q1 * d0 + q2 * d3 - q3 * d2;
    n2 = q0 * d2 - q1 * d3 + q2 * d0 + q3 * d1;
    n3 = q0 * d3 + q1 * d2 - q2 * d1 + q3 * d0;
    nrm = sqrt(n0 * n0 + n1 * n1 + n2 * n2 + n3 * n3);
    q0 = n0 / nrm;
    q1 = n1 / nrm;
    q2 = n2 / nrm;
    q3 = n3 / nrm;
    nav[0] = q0;
    nav[1] = q1;
    nav[2] = q2;
    nav[3] = q3;
    e00 = q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3;
    e01 = 2.0 * (q1 * q2 - q0 * q3);
    e02 = 2.0 * (q1 * q3 + q0 * q2);
    e10 = 2.0 * (q1 * q2 + q0 * q3);
    e11 = q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3;
    e12 = 2.0 * (q2 * q3 - q0 * q1);
    e20 = 2.0 * (q1 * q3 - q0 * q2);
    e21 = 2.0 * (q2 * q3 + q0 * q1);
    e22 = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3;
    hh = 0.5 * hb;
    nav[10] += (c00 + e00) * hh;
    nav[11] += (c01 + e01) * hh;
    nav[12] += (c02 + e02) * hh;
    nav[13] += (c10 + e10) * hh;
    nav[14] += (c11 + e11) * hh;
    nav[15] += (c12 + e12) * hh;
    nav[16] += (c20 + e20) * hh;
    nav[17] += (c21 + e21) * hh;
    nav[18] += (c22 + e22) * hh;
    s->ic[0] += m;
    s->ic[1] += m;
    if (s->ic[1] >= cf->epoch_n) {
        int64_t ne = s->ic[1];
        double he = (double)ne / cf->fs, cbar[3][3], fbar[3], z[3], pg[3], sway[2][2][2], t, u0, u2z, xx, uu, sh,
            i_cos, xs, i_sin, i_one, ud;
        int i, j;
        for (i = 0; i < 3; ++i) {
            for (j = 0; j < 3; ++j)
                cbar[i][j] = nav[10 + 3 * i + j] / he;
            fbar[i] = (nav[4 + i] - nav[19 + i]) / he;
            z[i] = nav[7 + i];
        }
        t = (double)s->ic[0] / cf->fs;
        u0 = cos(cf->latitude);
        u2z = -sin(cf->latitude);
        xx = FC_EARTH_RATE * t;
        uu = FC_EARTH_RATE * FC_EARTH_RATE;
        sh = sin(0.5 * xx);
        i_cos = 2.0 * sh * sh / uu;
        if (fabs(xx) < 0.01) {
            double x2 = xx * xx;
            xs = xx * x2 / 6.0 * (1.0 - x2 / 20.0 * (1.0 - x2 / 42.0 * (1.0 - x2 / 72.0)));
        } else {
            xs = xx - sin(xx);
        }
        i_sin = xs / uu;
        i_one = 0.5 * t * t - i_cos;
        ud = -cf->gravity * u2z;
        pg[0] = i_one * u0 * ud;
        pg[1] = i_sin * cf->gravity * u0;
        pg[2] = i_cos * -cf->gravity + i_one * u2z * ud;
        sway_matrices(he, FC_SW_W0, FC_SW_DAMPING, cf->position_var, sway);
        epoch(cf, s, he, ne, (const double(*)[3])cbar, fbar, z, pg, (const double(*)[2][2])sway);
        nav[22] = sqrt(fbar[0] * fbar[0] + fbar[1] * fbar[1] + fbar[2] * fbar[2]);
        for (i = 0; i < 9; ++i)
            nav[10 + i] = 0.0;
        for (i = 0; i < 3; ++i)
            nav[19 + i] = nav[4 + i];
        s->ic[1] = 0;
        s->ic[2] += 1;
    }
}

static void mat3_mul(const double a[3][3], const double b[3][3], double out[3][3])
{
    int i, j, k;
    for (i = 0; i < 3; ++i)
        for (j = 0; j < 3; ++j) {
            double acc = 0.0;
            for (k = 0; k < 3; ++k)
                acc += a[i][k] * b[k][j];
            out[i][j] = acc;
        }
}

/* moving_base.heading_of and SwayingGyrocompass.result */
int fc_sw_result_get(const fc_sw_config *cf, const fc_sw_stream *s, double table_angle, fc_sw_result *r)
{
    const double *x = s->x;
    double col_e[3], col_d[3], nd, d[3], e0v[3], ne, e[3], nn[3], c0[3][3], phi[3], skew[3][3], cq[3][3], cb[3][3],
        cin[3][3], tmp[3][3], cimu[3][3], cvb[3][3], cbn[3][3], roll, pitch, heading, iroll, ipitch, ihead, h2, jpsi[3],
        j_i0[3], jv[9], var, nis, q0, q1, q2, q3, t, u[3], a, sa, ca, ux[3][3], de, ct, st;
    int i, j, k;
    memset(r, 0, sizeof(*r));
    r->epochs = s->ic[2];
    if (s->ic[2] < 1)
        return -1;
    for (i = 0; i < 3; ++i) {
        col_e[i] = x[i];
        col_d[i] = x[3 + i];
    }
    nd = sqrt(col_d[0] * col_d[0] + col_d[1] * col_d[1] + col_d[2] * col_d[2]);
    nis = s->nis[0] / s->nis[1];
    r->nis = nis;
    r->decided = s->ic[2] >= FC_MIN_DECISION_BLOCKS;
    r->valid = r->decided && nis <= FC_SW_NIS_LIMIT && s->nav[22] >= FC_LEVEL_F_MIN && s->nav[22] <= FC_LEVEL_F_MAX;
    if (!(nd > 0)) {
        r->heading_sigma = INFINITY;
        return 0;
    }
    for (i = 0; i < 3; ++i)
        d[i] = col_d[i] / nd;
    de = d[0] * col_e[0] + d[1] * col_e[1] + d[2] * col_e[2];
    for (i = 0; i < 3; ++i)
        e0v[i] = col_e[i] - de * d[i];
    ne = sqrt(e0v[0] * e0v[0] + e0v[1] * e0v[1] + e0v[2] * e0v[2]);
    if (!(ne > 1e-12 * nd)) {
        r->heading_sigma = INFINITY;
        return 0;
    }
    for (i = 0; i < 3; ++i)
        e[i] = e0v[i] / ne;
    nn[0] = e[1] * d[2] - e[2] * d[1];
    nn[1] = e[2] * d[0] - e[0] * d[2];
    nn[2] = e[0] * d[1] - e[1] * d[0];
    for (i = 0; i < 3; ++i) {
        c0[0][i] = nn[i];
        c0[1][i] = e[i];
        c0[2][i] = d[i];
        phi[i] = x[FC_SW_IPHI + i];
    }
    skew[0][0] = 1.0;
    skew[0][1] = -phi[2];
    skew[0][2] = phi[1];
    skew[1][0] = phi[2];
    skew[1][1] = 1.0;
    skew[1][2] = -phi[0];
    skew[2][0] = -phi[1];
    skew[2][1] = phi[0];
    skew[2][2] = 1.0;
    q0 = s->nav[0];
    q1 = s->nav[1];
    q2 = s->nav[2];
    q3 = s->nav[3];
    cq[0][0] = q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3;
    cq[0][1] = 2.0 * (q1 * q2 - q0 * q3);
    cq[0][2] = 2.0 * (q1 * q3 + q0 * q2);
    cq[1][0] = 2.0 * (q1 * q2 + q0 * q3);
    cq[1][1] = q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3;
    cq[1][2] = 2.0 * (q2 * q3 - q0 * q1);
    cq[2][0] = 2.0 * (q1 * q3 - q0 * q2);
    cq[2][1] = 2.0 * (q2 * q3 + q0 * q1);
    cq[2][2] = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3;
    mat3_mul((const double(*)[3])skew, (const double(*)[3])cq, cb);
    /* C_i0^n(t) = R(u, U t)^T */
    t = (double)s->ic[0] / cf->fs;
    u[0] = cos(cf->latitude);
    u[1] = 0.0;
    u[2] = -sin(cf->latitude);
    a = FC_EARTH_RATE * t;
    sa = sin(a);
    ca = cos(a);
    ux[0][0] = 0.0;
    ux[0][1] = -u[2];
    ux[0][2] = u[1];
    ux[1][0] = u[2];
    ux[1][1] = 0.0;
    ux[1][2] = -u[0];
    ux[2][0] = -u[1];
    ux[2][1] = u[0];
    ux[2][2] = 0.0;
    for (i = 0; i < 3; ++i)
        for (j = 0; j < 3; ++j)
            cin[j][i] = ca * (i == j ? 1.0 : 0.0) + sa * ux[i][j] + (1.0 - ca) * (u[i] * u[j]);
    mat3_mul((const double(*)[3])cin, (const double(*)[3])c0, tmp);
    mat3_mul((const double(*)[3])tmp, (const double(*)[3])cb, cimu);
    fc_euler_from_dcm((const double(*)[3])cimu, &iroll, &ipitch, &ihead);
    ct = cos(table_angle);
    st = sin(table_angle);
    cvb[0][0] = ct;
    cvb[0][1] = st;
    cvb[0][2] = 0.0;
    cvb[1][0] = -st;
    cvb[1][1] = ct;
    cvb[1][2] = 0.0;
    cvb[2][0] = 0.0;
    cvb[2][1] = 0.0;
    cvb[2][2] = 1.0;
    mat3_mul((const double(*)[3])cimu, (const double(*)[3])cvb, cbn);
    fc_euler_from_dcm((const double(*)[3])cbn, &roll, &pitch, &heading);
    h2 = cbn[0][0] * cbn[0][0] + cbn[1][0] * cbn[1][0];
    jpsi[0] = cbn[0][0] * cbn[2][0] / h2;
    jpsi[1] = cbn[1][0] * cbn[2][0] / h2;
    jpsi[2] = -1.0;
    for (j = 0; j < 3; ++j) {
        double acc = 0.0;
        for (k = 0; k < 3; ++k)
            acc += jpsi[k] * cin[k][j];
        j_i0[j] = acc;
    }
    for (i = 0; i < 3; ++i) {
        jv[3 + i] = (j_i0[0] * -e[i] + j_i0[1] * nn[i]) / nd;
        jv[i] = j_i0[2] * -nn[i] / ne;
    }
    for (j = 0; j < 3; ++j) {
        double acc = 0.0;
        for (k = 0; k < 3; ++k)
            acc += j_i0[k] * c0[k][j];
        jv[6 + j] = -acc;
    }
    var = 0.0;
    for (i = 0; i < 9; ++i) {
        double acc = 0.0;
        for (j = 0; j < 9; ++j)
            acc += s->P[i][j] * jv[j];
        var += jv[i] * acc;
    }
    r->heading = fmod(heading, 2.0 * FC_PI);
    r->pitch = ipitch;
    r->roll = iroll;
    r->heading_sigma = var > 0 ? sqrt(var) : 0.0;
    if (!r->valid)
        r->heading_sigma = INFINITY;
    r->aligned = r->valid && r->heading_sigma <= cf->requirement;
    (void)ihead;
    return 0;
}
