/* fc_gyrocompass: GyrocompassStream of fogcompass.model.alignment_stream, in C (see fc_gyrocompass.h). */
#include "fc_gyrocompass.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

/* FC_GC_FLUSH (below it a GLS weight-sum term is flushed to zero: the sums of fast Gauss-Markov states decay into
   subnormal floats, which are ~100x slower to compute with), FC_DIFFUSE_PRIOR_RATIO and FC_MOTION_THRESHOLD come
   from the Python model (fc_tables.h) */
#define FC_PI 3.14159265358979323846
#define MIN_MEASUREMENT_VARIANCE 1.0e-30

static const double GYRO_MOTION_FLOOR = 1e-3 * FC_DEG_PER_H;
static const double ACCEL_MOTION_FLOOR = 1e-5;

void fc_prior_from_terms(fc_prior *p, const fc_gyro_terms *g, double fs)
{
    int j;
    memset(p, 0, sizeof(*p));
    p->present = 1;
    p->theta = g->ma1_theta;
    p->white_sigma = g->arw_deg_sqrt_h * FC_DEG_PER_SQRT_H * sqrt(fs) / (1.0 + p->theta);
    p->arw = g->arw_deg_sqrt_h * FC_DEG_PER_SQRT_H;
    if (g->bias_instability_deg_h > 0) {
        for (j = 0; j < g->flicker_count; ++j) {
            p->gm_sigma[j] = g->bias_instability_deg_h * FC_DEG_PER_H * g->flicker_sigma_factors[j];
            p->gm_t[j] = g->flicker_times_s[j];
        }
        p->nlow = g->flicker_count;
    }
    p->rrw_step = g->rrw_deg_h_sqrt_h * FC_DEG_PER_H_PER_SQRT_H / sqrt(fs);
    p->turn_on_sigma = g->turn_on_bias_sigma_deg_h * FC_DEG_PER_H;
}

/* the noise inputs of the forward accumulators (GyrocompassStream._setup_forward): unit white; MA(1) with
   theta = 1 (z_k = v_k + v_{k-1}); the low-frequency terms, each Gauss-Markov component an AR(1) stationary
   from power-on, the rate random walk q^2 at sample 0 plus q^2 a sample, the run-to-run bias a constant */
static void forward_inputs(fc_gc_config *c)
{
    int j, q = 0;
    const fc_prior *pr = &c->prior;
    memset(c->fw_par, 0, sizeof(c->fw_par));
    /* par[0] alpha, [1] gamma (subdiagonal), [2] beta (fresh variance), [3] v0 (variance at step 0), [4] h */
    c->fw_nq[0] = 1;
    c->fw_par[2][0][0] = 1.0;
    c->fw_par[3][0][0] = 1.0;
    c->fw_nq[1] = 2;
    c->fw_par[2][1][0] = 1.0;
    c->fw_par[3][1][0] = 1.0;
    c->fw_par[1][1][1] = 1.0;
    c->fw_par[3][1][1] = 1.0;
    for (j = 0; j < pr->nlow; ++j, ++q) {
        double a = c->low_a[j], s2 = c->low_s2[j];
        c->fw_par[0][2][q] = a;
        c->fw_par[2][2][q] = s2 * (1.0 - a * a);
        c->fw_par[3][2][q] = s2;
    }
    if (pr->rrw_step > 0) {
        c->fw_par[0][2][q] = 1.0;
        c->fw_par[2][2][q] = pr->rrw_step * pr->rrw_step;
        c->fw_par[3][2][q] = pr->rrw_step * pr->rrw_step;
        ++q;
    }
    if (pr->turn_on_sigma > 0) {
        c->fw_par[0][2][q] = 1.0;
        c->fw_par[3][2][q] = pr->turn_on_sigma * pr->turn_on_sigma;
        ++q;
    }
    c->fw_nq[2] = q;
    c->fw_np = q > 0 ? 3 : 2;
    for (j = 0; j < c->fw_np; ++j) {
        int i;
        for (i = 0; i < c->fw_nq[j]; ++i)
            c->fw_par[4][j][i] = 1.0;
    }
    c->fw_qm = q > 2 ? q : 2;
    c->fw_m = c->fw_qm + FC_KF_N + 2;
}

int fc_gc_config_init(fc_gc_config *c, double latitude, double fs, int method, int formula, double requirement,
                      double settling_s, double swakf_window_s, const fc_prior *prior, char *why, int why_len)
{
    int j;
    memset(c, 0, sizeof(*c));
    c->latitude = latitude;
    c->fs = fs;
    c->method = method;
    c->formula = formula;
    c->requirement = requirement;
    c->settle_n = (int64_t)nearbyint(settling_s * fs);
    if (prior && prior->present)
        c->prior = *prior;
    for (j = 0; j < c->prior.nlow; ++j) {
        c->low_a[j] = exp(-1.0 / (fs * c->prior.gm_t[j]));
        c->low_s2[j] = c->prior.gm_sigma[j] * c->prior.gm_sigma[j];
    }
    c->has_low = c->prior.nlow > 0 || c->prior.rrw_step > 0 || c->prior.turn_on_sigma > 0;
    if (method == FC_GC_BEST) {
        /* gls_design: state [mu, g_1 .. g_M, r] */
        double ws = c->prior.present ? c->prior.white_sigma : 1.0, th = c->prior.present ? c->prior.theta : 0.0;
        double r = ws * ws * ((1.0 + th) * (1.0 + th)), gm2 = 0.0;
        int d = 1;
        if (r < MIN_MEASUREMENT_VARIANCE)
            r = MIN_MEASUREMENT_VARIANCE;
        for (j = 0; j < c->prior.nlow; ++j)
            gm2 += c->prior.gm_sigma[j] * c->prior.gm_sigma[j];
        c->gls_a[0] = 1.0;
        c->gls_q[0] = 0.0;
        c->gls_p0[0] = FC_DIFFUSE_PRIOR_RATIO * (r > gm2 ? r : gm2);
        for (j = 0; j < c->prior.nlow; ++j) {
            double s = c->prior.gm_sigma[j], a = exp(-1.0 / (fs * c->prior.gm_t[j]));
            c->gls_a[d] = a;
            c->gls_q[d] = s * s * (1.0 - a * a);
            c->gls_p0[d] = s * s;
            ++d;
        }
        if (c->prior.rrw_step > 0) {
            c->gls_a[d] = 1.0;
            c->gls_q[d] = c->prior.rrw_step * c->prior.rrw_step;
            c->gls_p0[d] = 0.0;
            ++d;
        }
        c->d = d;
        c->gls_r = r;
    } else {
        c->d = 1;
        c->gls_a[0] = 1.0;
        c->gls_p0[0] = 1.0;
        c->gls_r = 1.0;
    }
    if (method == FC_GC_OKF || method == FC_GC_SWAKF) {
        double arw = c->prior.arw > 1e-30 ? c->prior.arw : 1e-30, ring, need, nw, m;
        int64_t k_on;
        if (fc_kf_config_from_noise(&c->kf, arw, fs, c->prior.theta, method == FC_GC_SWAKF, settling_s, swakf_window_s,
                                    0, 0) != 0) {
            snprintf(why, (size_t)why_len, "swakf_window_s = %g s is less than 2 samples at sample_rate_hz = %g",
                     swakf_window_s, fs);
            return -1;
        }
        c->filters = 1;
        c->histories = method == FC_GC_OKF ? 1 : 3;
        c->gains_cap = 2 * c->settle_n + 1;
        forward_inputs(c);
        c->fw_nw = method == FC_GC_SWAKF ? c->kf.n_window : 0;
        k_on = c->kf.n_start > c->kf.n_window ? c->kf.n_start : c->kf.n_window;
        c->fw_ring_from = k_on - c->kf.n_window;
        c->fw_oms = 1.0 - (c->kf.phi[0] + c->kf.phi[1] + c->kf.phi[2] + c->kf.phi[3] + c->kf.phi[4]);
        c->fw_inv_w = 1.0 / (double)c->kf.n_window;
        nw = (double)c->fw_nw;
        m = (double)c->fw_m;
        ring = 8.0 * c->histories * c->fw_np * nw * nw;
        if (ring > FC_MEMORY_BUDGET_BYTES) {
            snprintf(why, (size_t)why_len,
                     "swakf_window_s = %g s at sample_rate_hz = %g Hz is a window of %lld samples; the swakf sigma "
                     "needs %.0f MiB for the window's residual covariances (%d x %lld^2 x 8 bytes), more than the "
                     "%.0f MiB budget; shorten swakf_window_s",
                     swakf_window_s, fs, (long long)c->fw_nw, ring / 1048576.0, c->histories * c->fw_np,
                     (long long)c->fw_nw, FC_MEMORY_BUDGET_BYTES / 1048576.0);
            return -1;
        }
        need = ring + 8.0 * (c->histories * c->fw_np * m * (m + nw) + c->histories * (double)c->gains_cap * FC_KF_N +
                             3.0 * ((double)c->settle_n + 1.0));
        if (need > FC_MEMORY_BUDGET_BYTES) {
            snprintf(why, (size_t)why_len,
                     "settling_s = %g s at sample_rate_hz = %g Hz needs %.0f MiB for the %s accumulators (the gains of "
                     "the first 2 x settling_s), more than the %.0f MiB budget; shorten settling_s",
                     settling_s, fs, need / 1048576.0, method == FC_GC_OKF ? "okf" : "swakf",
                     FC_MEMORY_BUDGET_BYTES / 1048576.0);
            return -1;
        }
    }
    return 0;
}

double fc_gc_heap_bytes(const fc_gc_config *c)
{
    double h = (double)c->histories, np = (double)c->fw_np, m = (double)c->fw_m, nw = (double)c->fw_nw;
    if (!c->filters)
        return 0.0;
    return 8.0 * ((double)c->kf.n_window * 3.0 + h * (double)c->gains_cap * FC_KF_N +
                  ((double)c->settle_n + 1.0) * 3.0 + 2.0 * ((double)c->gains_cap + 1.0) + h * np * m * m +
                  h * np * m * nw + h * np * nw * nw + 4.0 * nw);
}

/* element counts of the stream's heap arrays */
static size_t n_gains(const fc_gc_config *c) { return (size_t)c->histories * (size_t)c->gains_cap * FC_KF_N; }
static size_t n_fw_v(const fc_gc_config *c) { return (size_t)(c->histories * c->fw_np * c->fw_m * c->fw_m); }
static size_t n_fw_c(const fc_gc_config *c)
{
    return (size_t)(c->histories * c->fw_np * c->fw_m) * (size_t)c->fw_nw;
}
static size_t n_fw_e(const fc_gc_config *c)
{
    return (size_t)(c->histories * c->fw_np) * (size_t)c->fw_nw * (size_t)c->fw_nw;
}

int fc_gc_stream_alloc(fc_gc_stream *s, const fc_gc_config *c, void *(*alloc)(void *, size_t), void *env)
{
    memset(s, 0, sizeof(*s));
    if (!c->filters)
        return 0;
    s->kf_buf = (double *)alloc(env, sizeof(double) * (size_t)c->kf.n_window * 3);
    s->gains = (double *)alloc(env, sizeof(double) * n_gains(c));
    s->prefix = (double *)alloc(env, sizeof(double) * ((size_t)c->settle_n + 1) * 3);
    s->work = (double *)alloc(env, sizeof(double) * 2 * ((size_t)c->gains_cap + 1));
    s->fw_V = (double *)alloc(env, sizeof(double) * n_fw_v(c));
    /* okf: no ring; one element keeps the pointers non-NULL */
    s->fw_C = (double *)alloc(env, sizeof(double) * (n_fw_c(c) + 1));
    s->fw_E = (double *)alloc(env, sizeof(double) * (n_fw_e(c) + 1));
    s->fw_vec = (double *)alloc(env, sizeof(double) * (4 * (size_t)c->fw_nw + 1));
    if (!s->kf_buf || !s->gains || !s->prefix || !s->work || !s->fw_V || !s->fw_C || !s->fw_E || !s->fw_vec)
        return -1;
    s->kf.buf = s->kf_buf;
    return 0;
}

void fc_gc_stream_free(fc_gc_stream *s, void (*release)(void *, void *), void *env)
{
    double **arrays[8];
    int i;
    arrays[0] = &s->kf_buf;
    arrays[1] = &s->gains;
    arrays[2] = &s->prefix;
    arrays[3] = &s->work;
    arrays[4] = &s->fw_V;
    arrays[5] = &s->fw_C;
    arrays[6] = &s->fw_E;
    arrays[7] = &s->fw_vec;
    for (i = 0; i < 8; ++i) {
        if (*arrays[i])
            release(env, *arrays[i]);
        *arrays[i] = NULL;
    }
    s->kf.buf = NULL;
}

void fc_gc_stream_reset(fc_gc_stream *s, const fc_gc_config *c)
{
    double *kf_buf = s->kf_buf, *gains = s->gains, *prefix = s->prefix, *work = s->work;
    double *fw_V = s->fw_V, *fw_C = s->fw_C, *fw_E = s->fw_E, *fw_vec = s->fw_vec;
    int i;
    memset(s, 0, sizeof(*s));
    s->kf_buf = kf_buf;
    s->gains = gains;
    s->prefix = prefix;
    s->work = work;
    s->fw_V = fw_V;
    s->fw_C = fw_C;
    s->fw_E = fw_E;
    s->fw_vec = fw_vec;
    s->kf.buf = kf_buf;
    s->seg_l = 1;
    for (i = 0; i < c->d; ++i)
        s->P[i][i] = c->gls_p0[i];
    if (c->filters) {
        memset(kf_buf, 0, sizeof(double) * (size_t)c->kf.n_window * 3);
        memset(prefix, 0, sizeof(double) * ((size_t)c->settle_n + 1) * 3);
        memset(gains, 0, sizeof(double) * n_gains(c));
        memset(fw_V, 0, sizeof(double) * n_fw_v(c));
        memset(fw_C, 0, sizeof(double) * (n_fw_c(c) + 1));
        memset(fw_E, 0, sizeof(double) * (n_fw_e(c) + 1));
    }
}

/* --- forward accumulators of the okf/swakf sigma (alignment_stream._cov_apply, _cov_step) ----------------- */
/* For given gains the filter is linear in z; the error variance of S = sum_{k >= settle_n} x_hat_k[0] for a
   noise input is propagated forward as the error covariance of a filter with given gains is (Anderson & Moore,
   "Optimal Filtering", sec. 3.3), over the augmented state [xi, x_hat, S, R] plus, for the swakf, the Sage
   window's residuals (a ring indexed by k mod W).  Inputs: unit white (a = Var(S) / L^2), MA(1) with theta = 1
   (2 a + 2 b), the low-frequency model (c); the same numbers as the adjoint weights of the whole record.  O(1)
   memory and time per sample; the same operations in the same order as the Python kernels. */
/* one filter step on a covariance vector y (fw_m): Cov(small, u) -> Cov(small', u); yold = Cov(e_old, u);
   returns Cov(e_new, u).  Small state [xi (fw_qm), x_hat (FC_KF_N), S, R]. */
static double cov_apply(const fc_gc_config *c, double *y, double yold, int64_t k, const double *kg, int won,
                        int ring_on, double g, int nq, const double *hv)
{
    const int p = FC_AR_ORDER, ix = c->fw_qm, isx = ix + p + 1;
    double hz = 0.0, e;
    int i;
    for (i = 0; i < nq; ++i)
        hz += hv[i] * y[i];
    if (k == 0) {
        /* x_0 = z_0 [1 .. 1, 1 - sum(phi)]: no prediction, zero innovation and residual */
        for (i = 0; i < p; ++i)
            y[ix + i] = hz;
        y[ix + p] = hz * c->fw_oms;
        e = 0.0;
    } else {
        double fx = y[ix + p], inn;
        for (i = 0; i < p; ++i)
            fx += c->kf.phi[i] * y[ix + i];
        inn = hz - fx;
        if (won)
            inn -= c->fw_inv_w * y[isx + 1];
        y[ix + p] += kg[p] * inn;
        for (i = p - 1; i > 0; --i)
            y[ix + i] = y[ix + i - 1] + kg[i] * inn;
        y[ix] = fx + kg[0] * inn;
        e = c->kf.use_prior ? hz - fx : hz - y[ix];
    }
    y[isx] += g * y[ix];
    if (ring_on)
        y[isx + 1] += e - yold;
    return e;
}

/* advance the covariance of noise input pi of history h by step k with gains kg:
   V (m x m) small state, C (m x W) small state vs the residual ring, E (W x W): E[s][j] = Cov(e in slot s, e_j)
   for every e_j newer than the one in slot s (written by columns, read by rows) */
static void cov_step(const fc_gc_config *c, fc_gc_stream *s, int h, int pi, int64_t k, const double *kg, int won,
                     int ring_on, double g, int64_t slot)
{
    const int m = c->fw_m, p = FC_AR_ORDER, ix = c->fw_qm, isx = ix + p + 1, ir = isx + 1, nq = c->fw_nq[pi];
    const int64_t nw = c->fw_nw;
    const double *al = c->fw_par[0][pi], *ga = c->fw_par[1][pi], *be = c->fw_par[2][pi], *v0 = c->fw_par[3][pi];
    const double *hv = c->fw_par[4][pi];
    /* distinct heap arrays, never aliased */
    double *restrict V = s->fw_V + (size_t)((h * c->fw_np + pi) * m * m);
    double *restrict C = s->fw_C + (size_t)((h * c->fw_np + pi) * m) * (size_t)nw;
    double *restrict E = s->fw_E + (size_t)(h * c->fw_np + pi) * (size_t)nw * (size_t)nw;
    double *y = s->fw_y, *te = s->fw_te, *ce = s->fw_ce, *co = s->fw_co;
    double eoo, var_e;
    int i, r;
    int64_t j;
#define FW_V(a, b) V[(a) * m + (b)]
#define FW_C(a, b) C[(size_t)(a) * (size_t)nw + (size_t)(b)]
#define FW_E(a, b) E[(size_t)(a) * (size_t)nw + (size_t)(b)]
    if (k == 0) {
        for (i = 0; i < nq; ++i)
            FW_V(i, i) = v0[i];
    } else {
        /* the noise state: xi_k = A xi_{k-1} + eta_k, A = diag(al) + subdiagonal ga */
        for (r = 0; r < m; ++r) {
            for (i = nq - 1; i > 0; --i)
                FW_V(i, r) = al[i] * FW_V(i, r) + ga[i] * FW_V(i - 1, r);
            FW_V(0, r) = al[0] * FW_V(0, r);
        }
        for (r = 0; r < m; ++r) {
            for (i = nq - 1; i > 0; --i)
                FW_V(r, i) = al[i] * FW_V(r, i) + ga[i] * FW_V(r, i - 1);
            FW_V(r, 0) = al[0] * FW_V(r, 0);
        }
        for (i = 0; i < nq; ++i)
            FW_V(i, i) += be[i];
    }
    /* co: Cov(small, e_old) with xi advanced (the ring's other slots are advanced below) */
    for (r = 0; r < m; ++r)
        co[r] = ring_on ? FW_C(r, slot) : 0.0;
    if (ring_on && k > 0) {
        for (i = nq - 1; i > 0; --i)
            co[i] = al[i] * co[i] + ga[i] * co[i - 1];
        co[0] = al[0] * co[0];
    }
    /* small block: V' = L_aug V_aug L_aug^T, V_aug the covariance of [small, e_old] */
    eoo = ring_on ? FW_E(slot, slot) : 0.0;
    for (i = 0; i < m; ++i) {
        for (r = 0; r < m; ++r)
            y[r] = FW_V(r, i);
        te[i] = cov_apply(c, y, co[i], k, kg, won, ring_on, g, nq, hv);
        for (r = 0; r < m; ++r)
            s->fw_T[r][i] = y[r];
    }
    for (r = 0; r < m; ++r)
        y[r] = co[r];
    cov_apply(c, y, eoo, k, kg, won, ring_on, g, nq, hv);
    for (r = 0; r < m; ++r)
        s->fw_T[r][m] = y[r];
    for (r = 0; r < m; ++r) {
        for (i = 0; i < m; ++i)
            y[i] = s->fw_T[r][i];
        ce[r] = cov_apply(c, y, s->fw_T[r][m], k, kg, won, ring_on, g, nq, hv);
        for (i = 0; i < m; ++i)
            FW_V(r, i) = y[i];
    }
    for (r = 0; r < m; ++r)
        for (i = r + 1; i < m; ++i) {
            double v = 0.5 * (FW_V(r, i) + FW_V(i, r));
            FW_V(r, i) = v;
            FW_V(i, r) = v;
        }
    if (!ring_on)
        return;
    var_e = cov_apply(c, te, 0.0, k, kg, won, ring_on, g, nq, hv);
    {
        /* the ring: every column through the same map, the leaving residual's covariances from row `slot`,
           the new residual's written into column `slot` (column `slot` itself is overwritten at the end) */
        double *restrict fx = s->fw_vec, *restrict hz = s->fw_vec + nw, *restrict inn = s->fw_vec + 2 * nw;
        double *restrict ee = s->fw_vec + 3 * nw;
        if (k > 0) {
            for (i = nq - 1; i > 0; --i) {
                double ai = al[i], gi = ga[i];
                for (j = 0; j < nw; ++j)
                    FW_C(i, j) = ai * FW_C(i, j) + gi * FW_C(i - 1, j);
            }
            for (j = 0; j < nw; ++j)
                FW_C(0, j) = al[0] * FW_C(0, j);
        }
        for (j = 0; j < nw; ++j)
            fx[j] = FW_C(ix + p, j);
        for (i = 0; i < p; ++i) {
            double ph = c->kf.phi[i];
            for (j = 0; j < nw; ++j)
                fx[j] += ph * FW_C(ix + i, j);
        }
        for (j = 0; j < nw; ++j)
            hz[j] = 0.0;
        for (i = 0; i < nq; ++i) {
            double hi = hv[i];
            for (j = 0; j < nw; ++j)
                hz[j] += hi * FW_C(i, j);
        }
        if (k == 0) {
            for (i = 0; i < p; ++i)
                for (j = 0; j < nw; ++j)
                    FW_C(ix + i, j) = hz[j];
            for (j = 0; j < nw; ++j) {
                FW_C(ix + p, j) = hz[j] * c->fw_oms;
                ee[j] = 0.0;
            }
        } else {
            double kp = kg[p], k0 = kg[0];
            for (j = 0; j < nw; ++j)
                inn[j] = hz[j] - fx[j];
            if (won)
                for (j = 0; j < nw; ++j)
                    inn[j] -= c->fw_inv_w * FW_C(ir, j);
            for (j = 0; j < nw; ++j)
                FW_C(ix + p, j) += kp * inn[j];
            for (i = p - 1; i > 0; --i) {
                double ki = kg[i];
                for (j = 0; j < nw; ++j)
                    FW_C(ix + i, j) = FW_C(ix + i - 1, j) + ki * inn[j];
            }
            for (j = 0; j < nw; ++j)
                FW_C(ix, j) = fx[j] + k0 * inn[j];
            if (c->kf.use_prior)
                for (j = 0; j < nw; ++j)
                    ee[j] = hz[j] - fx[j];
            else
                for (j = 0; j < nw; ++j)
                    ee[j] = hz[j] - FW_C(ix, j);
        }
        for (j = 0; j < nw; ++j)
            FW_C(isx, j) += g * FW_C(ix, j);
        for (j = 0; j < nw; ++j)
            FW_C(ir, j) += ee[j] - FW_E(slot, j);
        for (j = 0; j < nw; ++j)
            FW_E(j, slot) = ee[j];
        FW_E(slot, slot) = var_e;
        for (r = 0; r < m; ++r)
            FW_C(r, slot) = ce[r];
    }
#undef FW_V
#undef FW_C
#undef FW_E
}

/* the filters of okf/swakf: m ticks of the held mean (GyrocompassStream._filter_block) */
static void filter_block(const fc_gc_config *c, fc_gc_stream *s, const double z[3], int64_t m)
{
    int64_t t, n0 = s->n;
    int ax, h, pi, i;
    for (t = 0; t < m; ++t) {
        double filt[3], R_used[3];
        int64_t k = n0 + t, slot = k % c->kf.n_window;
        int won = c->kf.swakf && k >= c->kf.n_start && k >= c->kf.n_window;
        int ring_on = c->kf.swakf && k >= c->fw_ring_from;
        double g = k >= c->settle_n ? 1.0 : 0.0;
        fc_kf_step(&c->kf, &s->kf, z, filt, NULL, R_used);
        if (k <= c->settle_n)
            for (ax = 0; ax < 3; ++ax)
                s->prefix[k * 3 + ax] = s->ftotal[ax];
        for (ax = 0; ax < 3; ++ax)
            s->ftotal[ax] = s->ftotal[ax] + filt[ax];
        /* the gains (kept for the early phase) and the forward accumulators (alignment_stream._forward_kernel) */
        for (h = 0; h < c->histories; ++h) {
            double kg[FC_KF_N];
            fc_gain_step(&c->kf, s->pg[h], k, c->histories == 1 ? c->kf.r0 : R_used[h], kg);
            if (k < c->gains_cap)
                for (i = 0; i < FC_KF_N; ++i)
                    s->gains[((size_t)h * (size_t)c->gains_cap + (size_t)k) * FC_KF_N + (size_t)i] = kg[i];
            for (pi = 0; pi < c->fw_np; ++pi)
                cov_step(c, s, h, pi, k, kg, won, ring_on, g, slot);
        }
    }
}

void fc_gc_push_block(const fc_gc_config *c, fc_gc_stream *s, const double z[3], const double f[3], int64_t m)
{
    double fm, m2, v6[6];
    int64_t tick;
    int ax, cc, i, j, d = c->d;
    s->received += m;
    if (c->filters)
        filter_block(c, s, z, m);
    fm = (double)m;
    m2 = fm * fm;
    s->blocks += 1;
    if (s->blocks == 1)
        for (ax = 0; ax < 3; ++ax) {
            s->gy[0][ax] = z[ax];
            s->acc[0][ax] = f[ax];
        }
    for (ax = 0; ax < 3; ++ax) {
        double xv = z[ax] - s->gy[0][ax], yv = f[ax] - s->acc[0][ax];
        s->gy[1][ax] += fm * xv;
        s->gy[2][ax] += m2 * xv * xv;
        s->gy[3][ax] += m2 * xv;
        if (s->blocks > 1) {
            double mm = s->sh[2] * fm;
            s->gy[4][ax] += mm * s->gy[6][ax] * xv;
            s->gy[5][ax] += mm * (s->gy[6][ax] + xv);
        }
        s->gy[6][ax] = xv;
        s->gy[7][ax] += fm * z[ax];
        s->acc[1][ax] += fm * yv;
        s->acc[2][ax] += fm * yv * yv;
        s->acc[3][ax] += fm * f[ax];
    }
    s->sh[0] += m2;
    for (cc = 0; cc < 6; ++cc)
        v6[cc] = cc < 3 ? z[cc] : f[cc - 3];
    if (s->blocks > 1) {
        double norm = sqrt(1.0 / fm + 1.0 / s->sh[2]);
        s->sh[1] += s->sh[2] * fm;
        for (cc = 0; cc < 6; ++cc) {
            double u = (v6[cc] - s->mo[0][cc]) / norm;
            s->mo[1][cc] += u;
            s->mo[2][cc] += u * u;
        }
        s->diffs += 1;
    }
    for (cc = 0; cc < 6; ++cc)
        s->mo[0][cc] = v6[cc];
    s->sh[2] = fm;
    for (tick = 0; tick < m; ++tick) {
        for (cc = 0; cc < 6; ++cc)
            s->part[cc] += v6[cc];
        s->seg_fill += 1;
        if (s->seg_fill == s->seg_l) {
            for (cc = 0; cc < 6; ++cc) {
                s->seg[cc][s->seg_k] = s->part[cc];
                s->part[cc] = 0.0;
            }
            s->seg_k += 1;
            s->seg_fill = 0;
            if (s->seg_k == FC_GC_SEG_SLOTS) {
                for (cc = 0; cc < 6; ++cc)
                    for (i = 0; i < FC_GC_SEG_SLOTS / 2; ++i)
                        s->seg[cc][i] = s->seg[cc][2 * i] + s->seg[cc][2 * i + 1];
                s->seg_k = FC_GC_SEG_SLOTS / 2;
                s->seg_l *= 2;
            }
        }
        for (j = 0; j < c->prior.nlow; ++j) {
            s->qf[1][j] += 1.0 + 2.0 * c->low_a[j] * s->qf[0][j];
            s->qf[0][j] = c->low_a[j] * s->qf[0][j] + 1.0;
        }
        if (c->method == FC_GC_BEST) {
            double kk[FC_GLS_MAX], rs[FC_GLS_MAX], g[FC_GLS_MAX], sv = c->gls_r, inv, tot;
            int mat;
            for (i = 0; i < d; ++i) {
                for (j = 0; j < d; ++j)
                    s->P[i][j] *= c->gls_a[i] * c->gls_a[j];
                s->P[i][i] += c->gls_q[i];
            }
            for (i = 0; i < d; ++i) {
                double acc = 0.0;
                for (j = 0; j < d; ++j)
                    acc += s->P[i][j];
                kk[i] = acc;
                sv += acc;
            }
            inv = 1.0 / sv;
            for (i = 0; i < d; ++i)
                for (j = i; j < d; ++j) {
                    double v = s->P[i][j] - kk[i] * kk[j] * inv;
                    s->P[i][j] = v;
                    s->P[j][i] = v;
                }
            for (i = 0; i < d; ++i)
                kk[i] = kk[i] * inv;
            for (ax = 0; ax < 3; ++ax) {
                double pred = 0.0, innov;
                for (i = 0; i < d; ++i) {
                    s->x[ax][i] *= c->gls_a[i];
                    pred += s->x[ax][i];
                }
                innov = z[ax] - pred;
                for (i = 0; i < d; ++i)
                    s->x[ax][i] += kk[i] * innov;
            }
            tot = 0.0;
            for (i = 0; i < d; ++i) {
                s->y[i] *= c->gls_a[i];
                tot += s->y[i];
            }
            for (i = 0; i < d; ++i) {
                s->y[i] += kk[i] * (1.0 - tot);
                if (fabs(s->y[i]) < FC_GC_FLUSH) /* as alignment_stream.FLUSH: no subnormals (slow) */
                    s->y[i] = 0.0;
            }
            tot = 0.0;
            for (i = 0; i < d; ++i) {
                g[i] = c->gls_a[i] * s->kprev[i];
                tot += g[i];
            }
            for (i = 0; i < d; ++i)
                g[i] -= kk[i] * tot;
            for (mat = 0; mat < 2; ++mat) {
                double (*X)[FC_GLS_MAX] = mat == 0 ? s->M : s->N;
                double stot = 0.0;
                for (i = 0; i < d; ++i) {
                    double r = 0.0;
                    for (j = 0; j < d; ++j) {
                        X[i][j] *= c->gls_a[i] * c->gls_a[j];
                        r += X[i][j];
                    }
                    rs[i] = r;
                    stot += r;
                }
                for (i = 0; i < d; ++i) {
                    double ki = kk[i], ci = rs[i];
                    for (j = i; j < d; ++j) {
                        double kj = kk[j];
                        double v = X[i][j] - ki * rs[j] - ci * kj + stot * ki * kj;
                        if (mat == 0)
                            v += ki * kj;
                        else if (s->n > 0)
                            v += 0.5 * (ki * g[j] + g[i] * kj);
                        X[i][j] = v;
                        X[j][i] = v;
                    }
                }
            }
            for (i = 0; i < d; ++i)
                s->kprev[i] = kk[i];
        }
        s->n += 1;
    }
}

/* --- levelling, heading formulas, sigma (fogcompass.model.gyrocompass) -------------------------- */
static double py_mod(double x, double m)
{
    double r = fmod(x, m);
    if (r != 0.0 && ((m < 0) != (r < 0)))
        r += m;
    return r;
}

static void level(const double f[3], double *roll, double *pitch)
{
    *roll = atan2(-f[1], -f[2]);
    *pitch = atan2(f[0], hypot(f[1], f[2]));
}

static void levelled(const double w[3], double roll, double pitch, double *x2, double *y1)
{
    double cr = cos(roll), sr = sin(roll), cp = cos(pitch), sp = sin(pitch);
    double z1;
    *y1 = cr * w[1] - sr * w[2];
    z1 = sr * w[1] + cr * w[2];
    *x2 = cp * w[0] + sp * z1;
}

static double heading_of(int formula, const double w[3], const double f[3], double latitude)
{
    double roll, pitch, x, y;
    level(f, &roll, &pitch);
    levelled(w, roll, pitch, &x, &y);
    if (formula == FC_GC_ATAN2)
        return py_mod(atan2(-y, x), 2.0 * FC_PI);
    {
        double arg = (w[0] - FC_EARTH_RATE * sin(pitch) * sin(latitude)) /
                     (FC_EARTH_RATE * cos(pitch) * cos(latitude));
        double psi = acos(arg > 1.0 ? 1.0 : (arg < -1.0 ? -1.0 : arg));
        double h = -y >= 0 ? psi : 2.0 * FC_PI - psi;
        return py_mod(h, 2.0 * FC_PI);
    }
}

static double wrap_pi(double a)
{
    return py_mod(a + FC_PI, 2.0 * FC_PI) - FC_PI;
}

static double heading_sigma(int formula, const double w[3], const double f[3], double latitude,
                            const double w_var[3], const double f_var[3])
{
    double base = heading_of(formula, w, f, latitude), total = 0.0, fn = sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]);
    int pass, i;
    if (!(fn >= FC_LEVEL_F_MIN && fn <= FC_LEVEL_F_MAX))
        return INFINITY; /* the accelerometers do not see gravity: no levelling, no estimate */
    for (pass = 0; pass < 2; ++pass) {
        const double *vec = pass == 0 ? w : f, *var = pass == 0 ? w_var : f_var;
        double step = pass == 0 ? 1e-3 * FC_EARTH_RATE : 1e-6 * 9.8;
        for (i = 0; i < 3; ++i) {
            double up[3], dn[3], dd, q;
            if (var[i] <= 0)
                continue;
            memcpy(up, vec, sizeof(up));
            memcpy(dn, vec, sizeof(dn));
            up[i] += step;
            dn[i] -= step;
            if (pass == 0)
                dd = wrap_pi(heading_of(formula, up, f, latitude) - heading_of(formula, dn, f, latitude));
            else
                dd = wrap_pi(heading_of(formula, w, up, latitude) - heading_of(formula, w, dn, latitude));
            q = dd / (2.0 * step);
            total += q * q * var[i];
        }
    }
    if (!isfinite(base))
        return INFINITY;
    return sqrt(total);
}

void fc_gc_level(const double f[3], double *roll, double *pitch) { level(f, roll, pitch); }

double fc_gc_heading(int formula, const double w[3], const double f[3], double latitude)
{
    return heading_of(formula, w, f, latitude);
}

double fc_gc_heading_sigma(int formula, const double w[3], const double f[3], double latitude, const double w_var[3],
                           const double f_var[3])
{
    return heading_sigma(formula, w, f, latitude, w_var, f_var);
}

double fc_gc_mod(double x, double m) { return py_mod(x, m); }

/* white_from_moments */
#define THETA_LIMIT_NUM (2.0 * 0.49)
static void white_from_moments(double s2, double s11, int64_t n, int64_t blocks, double *s_e, double *theta_out)
{
    double limit = THETA_LIMIT_NUM / (1.0 + sqrt(1.0 - 4.0 * 0.49 * 0.49));
    double rho, kappa, theta;
    if (!(s2 > 0) || n < 3) {
        *s_e = 0.0;
        *theta_out = 0.0;
        return;
    }
    rho = s11 / s2;
    kappa = (double)blocks / (double)n;
    if (rho == 0.0) {
        theta = 0.0;
    } else {
        double beta = 2.0 - 2.0 * kappa - kappa / rho, disc = beta * beta - 4.0;
        if (disc < 0.0)
            theta = copysign(limit, rho);
        else
            theta = -2.0 / (beta + copysign(sqrt(disc), beta));
        if (theta > limit)
            theta = limit;
        if (theta < -limit)
            theta = -limit;
    }
    *theta_out = theta;
    *s_e = sqrt(s2 / ((1.0 + theta) * (1.0 + theta) * (double)n - 2.0 * theta * (double)blocks));
}

/* (a, b, c) of the estimator of axis ax: variance s_e^2 ((1 + t^2) a + 2 t b) + c */
static double rate_terms(const fc_gc_config *c, fc_gc_stream *s, int ax, double *a, double *b, double *cc)
{
    double n = (double)s->n;
    const fc_prior *pr = &c->prior;
    if (c->method == FC_GC_RAW) {
        double low = 0.0;
        int j;
        if (c->has_low) {
            double dot = 0.0;
            for (j = 0; j < pr->nlow; ++j)
                dot += c->low_s2[j] * s->qf[1][j];
            low = dot / (n * n);
            low += pr->rrw_step * pr->rrw_step * (n + 1.0) * (2.0 * n + 1.0) / (6.0 * n);
            low += pr->turn_on_sigma * pr->turn_on_sigma;
        }
        *a = 1.0 / n;
        *b = (n - 1.0) / (n * n);
        *cc = low;
        return s->gy[7][ax] / n;
    }
    if (c->method == FC_GC_BEST) {
        *a = s->M[0][0];
        *b = s->N[0][0];
        *cc = 0.0;
        if (c->has_low) {
            double w_sum = s->y[0];
            *cc = s->P[0][0] - c->gls_r * *a - (1.0 - w_sum) * (1.0 - w_sum) * c->gls_p0[0];
            *cc += pr->turn_on_sigma * pr->turn_on_sigma * w_sum * w_sum;
        }
        return s->x[ax][0];
    }
    {
        int64_t nn = s->n, start = nn > 2 * c->settle_n ? c->settle_n : nn / 2, k;
        double before = start > 0 ? s->prefix[start * 3 + ax] : 0.0;
        double rate = (s->ftotal[ax] - before) / (double)(nn - start);
        int h = c->histories == 1 ? 0 : ax;
        const double *gains = s->gains + (size_t)h * (size_t)c->gains_cap * FC_KF_N;
        double *w = s->work, *diff = s->work + (c->gains_cap + 1);
        double sa = 0.0, sb = 0.0, total = 0.0;
        int j;
        if (nn > 2 * c->settle_n) {
            /* the forward accumulators: Var(S) of S = sum_{k >= settle_n} x_hat_k[0] for each noise input */
            const int m = c->fw_m, isx = c->fw_qm + FC_KF_N;
            const double *V = s->fw_V + (size_t)(h * c->fw_np * m * m);
            double length = (double)(nn - start), length2 = length * length;
            double v0 = V[isx * m + isx], v1 = V[(size_t)(m * m) + (size_t)(isx * m + isx)];
            *a = v0 / length2;
            *b = (0.5 * v1 - v0) / length2;
            *cc = c->fw_np > 2 ? V[(size_t)(2 * m * m) + (size_t)(isx * m + isx)] / length2 : 0.0;
            return rate;
        }
        /* the averaging start moves with n: exact weights by the adjoint over the kept gains */
        fc_filtered_mean_weights(&c->kf, gains, start, nn, w, diff);
        for (k = 0; k < nn; ++k)
            sa += w[k] * w[k];
        for (k = 1; k < nn; ++k)
            sb += w[k] * w[k - 1];
        /* quadratic_form(w, cov_low): Gauss-Markov, rate random walk, run-to-run bias */
        for (j = 0; j < pr->nlow; ++j) {
            double u = 0.0, acc = 0.0, aj = c->low_a[j];
            for (k = 0; k < nn; ++k) {
                u = w[k] + aj * u;
                acc += w[k] * (2.0 * u - w[k]);
            }
            total += c->low_s2[j] * acc;
        }
        if (pr->rrw_step > 0) {
            double tail = 0.0, acc = 0.0;
            for (k = nn - 1; k >= 0; --k) {
                tail += w[k];
                acc += tail * tail;
            }
            total += pr->rrw_step * pr->rrw_step * acc;
        }
        if (pr->turn_on_sigma > 0) {
            double sum = 0.0;
            for (k = 0; k < nn; ++k)
                sum += w[k];
            total += (pr->turn_on_sigma * pr->turn_on_sigma) * (sum * sum);
        }
        *a = sa;
        *b = sb;
        *cc = total;
        return rate;
    }
}

/* 1 static, 0 motion, -1 undecided (too few samples or block means: GyrocompassStream._static) */
static int is_static(const fc_gc_config *c, const fc_gc_stream *s, double *g_ratio, double *a_ratio)
{
    double allowance = 0.0, ratios[2] = {0.0, 0.0}, n = (double)s->n, excess = 0.0;
    /* the prior's white level of a block difference (0: no prior): motion within the blocks inflates it */
    double white_ref = c->prior.present ? c->prior.white_sigma * (1.0 + fabs(c->prior.theta)) : 0.0;
    int cc, j;
    *g_ratio = *a_ratio = 0.0;
    if (s->n < 2 * FC_GC_SEGMENTS || s->diffs + 1 < FC_MIN_DECISION_BLOCKS)
        return -1;
    if (white_ref <= 0.0 && s->diffs + 1 < s->n)
        return -1; /* blocks of several samples and no prior: motion within them cannot be tested */
    if (c->prior.nlow > 0 || c->prior.rrw_step != 0) {
        double ss = 0.0;
        for (j = 0; j < c->prior.nlow; ++j)
            ss += c->prior.gm_sigma[j] * c->prior.gm_sigma[j];
        allowance = sqrt(ss + c->prior.rrw_step * c->prior.rrw_step * n);
    }
    for (cc = 0; cc < 6; ++cc) {
        double mean = 0.0, var = 0.0, scatter, mu, noise2, floor_, pred;
        int gyro = cc < 3;
        for (j = 0; j < s->seg_k; ++j)
            mean += s->seg[cc][j] / (double)s->seg_l;
        mean /= (double)s->seg_k;
        for (j = 0; j < s->seg_k; ++j) {
            double dd = s->seg[cc][j] / (double)s->seg_l - mean;
            var += dd * dd;
        }
        scatter = sqrt(var / (double)s->seg_k);
        mu = s->mo[1][cc] / (double)s->diffs;
        noise2 = s->mo[2][cc] / (double)s->diffs - mu * mu;
        if (noise2 < 0)
            noise2 = 0.0;
        floor_ = gyro ? GYRO_MOTION_FLOOR : ACCEL_MOTION_FLOOR;
        pred = sqrt(noise2 / (double)s->seg_l + (gyro ? allowance * allowance : 0.0) + floor_ * floor_);
        if (scatter / pred > ratios[gyro ? 0 : 1])
            ratios[gyro ? 0 : 1] = scatter / pred;
        if (gyro && white_ref > 0.0 && sqrt(noise2) / white_ref > excess)
            excess = sqrt(noise2) / white_ref;
    }
    *g_ratio = ratios[0];
    *a_ratio = ratios[1];
    return (ratios[0] > ratios[1] ? ratios[0] : ratios[1]) <= FC_MOTION_THRESHOLD && excess <= FC_MOTION_NOISE_EXCESS;
}

int fc_gc_result_get(const fc_gc_config *c, fc_gc_stream *s, fc_gc_result *r)
{
    double n = (double)s->n, f_mean[3], f_var[3], rate_var[3];
    int ax, settled;
    if (s->n < 4)
        return -1;
    for (ax = 0; ax < 3; ++ax) {
        double v = s->acc[2][ax] - s->acc[1][ax] * s->acc[1][ax] / n;
        f_mean[ax] = s->acc[3][ax] / n;
        f_var[ax] = (v > 0.0 ? v : 0.0) / (double)s->blocks / n + c->accel_bias_sigma * c->accel_bias_sigma;
    }
    for (ax = 0; ax < 3; ++ax) {
        double mean = s->gy[1][ax] / n, s_e, th, a, b, cc;
        double s2 = s->gy[2][ax] - 2.0 * mean * s->gy[3][ax] + mean * mean * s->sh[0];
        double s11 = s->gy[4][ax] - mean * s->gy[5][ax] + mean * mean * s->sh[1];
        white_from_moments(s2, s11, s->n, s->blocks, &s_e, &th);
        r->rate[ax] = rate_terms(c, s, ax, &a, &b, &cc);
        rate_var[ax] = s_e * s_e * ((1.0 + th * th) * a + 2.0 * th * b) + cc;
        r->rate_sigma[ax] = sqrt(rate_var[ax]);
    }
    level(f_mean, &r->roll, &r->pitch);
    r->heading = heading_of(c->formula, r->rate, f_mean, c->latitude);
    r->heading_sigma = heading_sigma(c->formula, r->rate, f_mean, c->latitude, rate_var, f_var);
    if (s->blocks < FC_MIN_DECISION_BLOCKS)
        r->heading_sigma = INFINITY; /* too few block means to estimate the white level: no sigma */
    {
        int st = is_static(c, s, &r->gyro_ratio, &r->accel_ratio);
        r->motion_decided = st >= 0;
        r->is_static = st == 1;
        if (st == 0)
            r->heading_sigma = INFINITY; /* the static model does not hold: no estimate */
    }
    settled = (c->method == FC_GC_OKF || c->method == FC_GC_SWAKF) ? s->n > 2 * c->settle_n : 1;
    r->aligned = r->heading_sigma <= c->requirement && settled && r->is_static && isfinite(r->heading);
    r->duration_s = n / c->fs;
    return 0;
}
