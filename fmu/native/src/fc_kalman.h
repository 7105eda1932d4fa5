/*
 * fc_kalman: the paper's OKF and SWAKF (eqs. 4-8) of fogcompass.model.kalman, one sample at a time
 * for several channels, and the filters as linear estimators (fogcompass.model.kalman_weights):
 * the gain recursion and the adjoint weights of a filtered mean.
 */
#ifndef FC_KALMAN_H
#define FC_KALMAN_H

#include <stdint.h>

#define FC_AR_ORDER 5
#define FC_KF_N (FC_AR_ORDER + 1)
#define FC_KF_CHANNELS 3

typedef struct {
    double phi[FC_AR_ORDER], qd[FC_KF_N];
    double r0, r_floor, p0_scale;
    int swakf;       /* 0: OKF, 1: SWAKF */
    int use_prior;   /* eq. 8 residual: 0 posterior, 1 prior */
    int64_t n_start, n_window;
} fc_kf_config;

typedef struct {
    int64_t step;
    double x[FC_KF_CHANNELS][FC_KF_N];
    double P[FC_KF_CHANNELS][FC_KF_N][FC_KF_N];
    double sums[FC_KF_CHANNELS][2];
    double *buf; /* residual ring, n_window x channels (row-major), owned by the caller */
} fc_kf_state;

/* FilterConfig.from_noise: AR(5) of eq. 2 from theta, R and Q from the Allan ARW [rad/sqrt(s)];
   returns 0, or -1 when window_s * fs rounds to fewer than 2 samples */
int fc_kf_config_from_noise(fc_kf_config *c, double arw, double fs, double theta, int swakf, double start_s,
                            double window_s, int q_per_sample, int use_prior);
void fc_kf_reset(fc_kf_state *s, const fc_kf_config *c);
/* one sample of every channel: z[ch] -> filtered[ch], r_hat[ch], R_used[ch] (each may be NULL) */
void fc_kf_step(const fc_kf_config *c, fc_kf_state *s, const double *z, double *filtered, double *r_hat,
                double *R_used);

/* gain_history one step at a time: p (n x n) carried, k the step index; gains_out (n) */
void fc_gain_step(const fc_kf_config *c, double p[FC_KF_N][FC_KF_N], int64_t k, double r_used, double *gains_out);
/* filtered_mean_weights: w (stop) with mean(filtered[start:stop]) = w . z[:stop]; scratch diff (stop + 1) */
void fc_filtered_mean_weights(const fc_kf_config *c, const double *gains, int64_t start, int64_t stop, double *w,
                              double *diff);

#endif
