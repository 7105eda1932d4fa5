/* fc_kalman: the numba kernels of fogcompass.model.kalman/_advance and kalman_weights, in C. */
#include "fc_kalman.h"

#include <math.h>
#include <string.h>

int fc_kf_config_from_noise(fc_kf_config *c, double arw, double fs, double theta, int swakf, double start_s,
                            double window_s, int q_per_sample, int use_prior)
{
    int i, p = FC_AR_ORDER;
    double q;
    double n_window = nearbyint(window_s * fs);
    memset(c, 0, sizeof(*c));
    if (!(n_window >= 2))
        return -1;
    for (i = 0; i < p; ++i)
        c->phi[i] = -pow(-theta, (double)(i + 1));
    /* default_measurement_variance and process_noise_variance */
    c->r0 = arw * arw * fs * (1.0 + theta * theta) / ((1.0 + theta) * (1.0 + theta));
    q = q_per_sample ? arw * arw * fs : arw * arw * 1.0;
    for (i = 0; i < p; ++i)
        c->qd[i] = q; /* ProcessNoise.PAPER: diag(q x p, 0) */
    c->qd[p] = 0.0;
    c->r_floor = 1e-6 * c->r0;
    c->p0_scale = 1.0;
    c->swakf = swakf;
    c->use_prior = use_prior;
    c->n_start = (int64_t)nearbyint(start_s * fs);
    c->n_window = (int64_t)n_window;
    return 0;
}

void fc_kf_reset(fc_kf_state *s, const fc_kf_config *c)
{
    double *buf = s->buf;
    memset(s, 0, sizeof(*s));
    s->buf = buf;
    if (buf)
        memset(buf, 0, sizeof(double) * (size_t)c->n_window * FC_KF_CHANNELS);
}

void fc_kf_step(const fc_kf_config *c, fc_kf_state *s, const double *z, double *filtered, double *r_hat,
                double *R_used)
{
    const int p = FC_AR_ORDER, n = FC_KF_N;
    const double *phi = c->phi, *qd = c->qd;
    double one_minus_sum_phi = 1.0, inv_w = 1.0 / (double)c->n_window;
    double g[FC_KF_N];
    int64_t k = s->step;
    int64_t pos = k % c->n_window;
    int window_on = c->swakf && k >= c->n_start && k >= c->n_window;
    int refresh = pos == c->n_window - 1;
    int i, j, ch;
    for (i = 0; i < p; ++i)
        one_minus_sum_phi -= phi[i];
    for (ch = 0; ch < FC_KF_CHANNELS; ++ch) {
        double *x = s->x[ch];
        double (*P)[FC_KF_N] = s->P[ch];
        double zk = z[ch], xp0, pp00, rh, rk, sv, inv_s, innov, e, old;
        if (k == 0) {
            for (i = 0; i < p; ++i)
                x[i] = zk;
            x[p] = zk * one_minus_sum_phi;
            for (i = 0; i < n; ++i) {
                for (j = 0; j < n; ++j)
                    P[i][j] = 0.0;
                P[i][i] = c->p0_scale * c->r0;
            }
            for (i = 0; i < n; ++i)
                g[i] = P[i][0];
            xp0 = zk;
        } else {
            double gp = P[p][p], g00, y0;
            for (j = 0; j < p; ++j)
                gp += P[p][j] * phi[j];
            g00 = gp;
            for (i = p - 1; i >= 0; --i) {
                double acc = P[i][p];
                for (j = 0; j < p; ++j)
                    acc += P[i][j] * phi[j];
                g00 += phi[i] * acc;
                if (i < p - 1)
                    g[i + 1] = acc;
            }
            g[p] = gp;
            g[0] = g00 + qd[0];
            y0 = x[p];
            for (j = 0; j < p; ++j)
                y0 += phi[j] * x[j];
            for (i = p - 1; i > 0; --i)
                x[i] = x[i - 1];
            x[0] = y0;
            xp0 = y0;
        }
        pp00 = g[0];
        if (window_on) {
            rh = s->sums[ch][0] * inv_w;
            rk = s->sums[ch][1] * inv_w - rh * rh;
            if (rk < c->r_floor)
                rk = c->r_floor;
        } else {
            rh = 0.0;
            rk = c->r0;
        }
        sv = pp00 + rk;
        inv_s = 1.0 / sv;
        innov = zk - xp0 - rh;
        for (i = 0; i < n; ++i)
            x[i] += g[i] * inv_s * innov;
        if (k == 0) {
            for (i = 0; i < n; ++i) {
                double ki = g[i] * inv_s;
                for (j = i; j < n; ++j) {
                    double v = P[i][j] - ki * g[j];
                    P[i][j] = v;
                    P[j][i] = v;
                }
            }
        } else {
            double kp = g[p] * inv_s, k0;
            P[p][p] = P[p][p] + qd[p] - kp * g[p];
            for (i = p - 1; i > 0; --i) {
                double ki = g[i] * inv_s;
                double v = P[i - 1][p] - ki * g[p];
                P[i][p] = v;
                P[p][i] = v;
                for (j = p - 1; j > i; --j) {
                    v = P[i - 1][j - 1] - ki * g[j];
                    P[i][j] = v;
                    P[j][i] = v;
                }
                P[i][i] = P[i - 1][i - 1] + qd[i] - ki * g[i];
            }
            k0 = g[0] * inv_s;
            for (j = 1; j < n; ++j) {
                double v = g[j] - k0 * g[j];
                P[0][j] = v;
                P[j][0] = v;
            }
            P[0][0] = g[0] - k0 * g[0];
        }
        e = c->use_prior ? zk - xp0 : zk - x[0];
        old = s->buf[pos * FC_KF_CHANNELS + ch];
        s->buf[pos * FC_KF_CHANNELS + ch] = e;
        s->sums[ch][0] += e - old;
        s->sums[ch][1] += e * e - old * old;
        if (refresh) {
            double s1 = 0.0, s2 = 0.0;
            int64_t t;
            for (t = 0; t < c->n_window; ++t) {
                double v = s->buf[t * FC_KF_CHANNELS + ch];
                s1 += v;
                s2 += v * v;
            }
            s->sums[ch][0] = s1;
            s->sums[ch][1] = s2;
        }
        if (filtered)
            filtered[ch] = x[0];
        if (r_hat)
            r_hat[ch] = rh;
        if (R_used)
            R_used[ch] = rk;
    }
    s->step = k + 1;
}

/* the companion transition of eq. 4 */
static void transition(const fc_kf_config *c, double f[FC_KF_N][FC_KF_N])
{
    int i, p = FC_AR_ORDER;
    memset(f, 0, sizeof(double) * FC_KF_N * FC_KF_N);
    for (i = 0; i < p; ++i)
        f[0][i] = c->phi[i];
    f[0][p] = 1.0;
    for (i = 1; i < p; ++i)
        f[i][i - 1] = 1.0;
    f[p][p] = 1.0;
}

void fc_gain_step(const fc_kf_config *c, double p[FC_KF_N][FC_KF_N], int64_t k, double r_used, double *gains)
{
    const int n = FC_KF_N;
    double f[FC_KF_N][FC_KF_N], tmp[FC_KF_N][FC_KF_N], s;
    int i, j, l;
    transition(c, f);
    if (k == 0) {
        for (i = 0; i < n; ++i) {
            for (j = 0; j < n; ++j)
                p[i][j] = 0.0;
            p[i][i] = c->p0_scale * c->r0;
        }
    } else {
        for (i = 0; i < n; ++i)
            for (j = 0; j < n; ++j) {
                double acc = 0.0;
                for (l = 0; l < n; ++l)
                    acc += f[i][l] * p[l][j];
                tmp[i][j] = acc;
            }
        for (i = 0; i < n; ++i) {
            for (j = 0; j < n; ++j) {
                double acc = 0.0;
                for (l = 0; l < n; ++l)
                    acc += tmp[i][l] * f[j][l];
                p[i][j] = acc;
            }
            p[i][i] += c->qd[i];
        }
    }
    s = p[0][0] + r_used;
    for (i = 0; i < n; ++i)
        gains[i] = p[i][0] / s;
    for (i = 0; i < n; ++i)
        for (j = 0; j < n; ++j)
            tmp[i][j] = p[i][j] - gains[i] * p[0][j];
    for (i = 0; i < n; ++i)
        for (j = 0; j < n; ++j)
            p[i][j] = 0.5 * (tmp[i][j] + tmp[j][i]);
}

void fc_filtered_mean_weights(const fc_kf_config *c, const double *gains, int64_t start, int64_t stop, double *w,
                              double *diff)
{
    const int n = FC_KF_N, p = FC_AR_ORDER;
    double f[FC_KF_N][FC_KF_N], xbar[FC_KF_N], xbar_prior[FC_KF_N];
    double inv_len = 1.0 / (double)(stop - start), inv_w = 1.0 / (double)c->n_window, ebar_run = 0.0;
    double one_minus_sum_phi = 1.0 - (c->phi[0] + c->phi[1] + c->phi[2] + c->phi[3] + c->phi[4]);
    int64_t k;
    int i, j;
    int posterior = !c->use_prior;
    transition(c, f);
    for (i = 0; i < n; ++i)
        xbar[i] = 0.0;
    for (k = 0; k <= stop; ++k)
        diff[k] = 0.0;
    for (k = stop - 1; k >= 0; --k) {
        const double *gk = gains + (size_t)k * FC_KF_N;
        double ebar, zbar, kx = 0.0;
        int window_on = c->swakf && k >= c->n_start && k >= c->n_window;
        if (k >= start)
            xbar[0] += inv_len;
        ebar_run += diff[k];
        ebar = ebar_run;
        zbar = ebar;
        if (posterior)
            xbar[0] -= ebar;
        for (i = 0; i < n; ++i)
            kx += gk[i] * xbar[i];
        zbar += kx;
        for (i = 0; i < n; ++i)
            xbar_prior[i] = xbar[i];
        xbar_prior[0] -= kx;
        if (!posterior)
            xbar_prior[0] -= ebar;
        if (window_on) {
            double rbar = -kx * inv_w;
            diff[k - 1] += rbar;
            if (k - c->n_window - 1 >= 0)
                diff[k - c->n_window - 1] -= rbar;
        }
        if (k >= 1) {
            for (j = 0; j < n; ++j) {
                double acc = 0.0;
                for (i = 0; i < n; ++i)
                    acc += f[i][j] * xbar_prior[i];
                xbar[j] = acc;
            }
            w[k] = zbar;
        } else {
            double acc = 0.0;
            for (i = 0; i < p; ++i)
                acc += xbar_prior[i];
            acc += xbar_prior[p] * one_minus_sum_phi;
            w[0] = zbar + acc;
        }
    }
}
