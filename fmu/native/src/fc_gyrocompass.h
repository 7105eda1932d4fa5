/*
 * fc_gyrocompass: the recursive gyrocompass of fogcompass.model.alignment_stream (GyrocompassStream)
 * with the levelling, heading formulas and heading sigma of fogcompass.model.gyrocompass, in C.
 *
 * Blocks (the mean of m sensor samples) are processed as m ticks holding the mean.  Every method is
 * recursive: O(1) memory and O(1) time per sample, every sample used, no duration limit.  okf/swakf
 * carry, besides their filters, the forward accumulators of their sigma (alignment_stream's "Work and
 * memory": the covariance of [noise state xi, x_hat, S, window sum R] and, for the swakf, of the Sage
 * window's residuals, for three noise inputs, after Anderson & Moore, "Optimal Filtering" sec. 3.3),
 * and the gains of the first 2 settle_n + 1 samples for the adjoint weights of the early phase.
 */
#ifndef FC_GYROCOMPASS_H
#define FC_GYROCOMPASS_H

#include <stddef.h>
#include <stdint.h>

#include "fc_kalman.h"
#include "fc_tables.h"

/* FC_GC_INDEXED: fc_rotation.h (the stream here is unused; the config holds its prior and heading settings) */
enum { FC_GC_RAW = 0, FC_GC_OKF = 1, FC_GC_SWAKF = 2, FC_GC_BEST = 3, FC_GC_INDEXED = 4 };
enum { FC_GC_ATAN2 = 0, FC_GC_ACOS = 1 };

#define FC_GC_SEG_SLOTS 32
#define FC_GC_SEGMENTS 16
#define FC_GLS_MAX (FC_MAX_GM_AXIS + 2)
/* forward accumulators: noise inputs (white, MA(1) theta = 1, low-frequency), their states, small state */
#define FC_FW_INPUTS 3
#define FC_FW_QMAX (FC_MAX_GM_AXIS + 2)
#define FC_FW_MMAX (FC_FW_QMAX + FC_KF_N + 2)

/* a gyro noise prior at one sample rate: the low-frequency terms of fogcompass.model.covariance */
typedef struct {
    int present;
    double white_sigma, theta, arw;       /* rad/s per sample; ARW [rad/sqrt(s)] */
    int nlow;
    double gm_sigma[FC_MAX_GM_AXIS], gm_t[FC_MAX_GM_AXIS];
    double rrw_step, turn_on_sigma;
} fc_prior;

typedef struct {
    double latitude, fs, requirement, accel_bias_sigma;
    int method, formula;
    int64_t settle_n;
    int filters;      /* okf or swakf: the filters and their forward accumulators are on */
    int64_t gains_cap; /* gains kept for the early-phase adjoint: 2 settle_n + 1 [samples] */
    fc_prior prior;
    double low_a[FC_MAX_GM_AXIS], low_s2[FC_MAX_GM_AXIS];
    int has_low;
    int d;
    double gls_a[FC_GLS_MAX], gls_q[FC_GLS_MAX], gls_p0[FC_GLS_MAX], gls_r;
    fc_kf_config kf;
    int histories;    /* gain sequences: 1 (okf, shared by the axes) or 3 (swakf) */
    /* the forward accumulators' layout and noise inputs (GyrocompassStream._setup_forward) */
    int fw_np, fw_qm, fw_m; /* inputs, noise-state slots, small-state size fw_qm + FC_KF_N + 2 */
    int64_t fw_nw;          /* residual ring length: n_window (swakf), 0 (okf) */
    int64_t fw_ring_from;   /* first step whose residual enters the ring's covariances */
    int fw_nq[FC_FW_INPUTS];
    double fw_par[5][FC_FW_INPUTS][FC_FW_QMAX]; /* alpha, gamma, beta, v0, h of each input's states */
    double fw_oms, fw_inv_w;
} fc_gc_config;

typedef struct {
    int64_t n, received, blocks, seg_l, seg_k, seg_fill, diffs;
    double gy[8][3], sh[3], acc[4][3], mo[3][6], seg[6][FC_GC_SEG_SLOTS], part[6];
    double qf[2][FC_MAX_GM_AXIS];
    double P[FC_GLS_MAX][FC_GLS_MAX], M[FC_GLS_MAX][FC_GLS_MAX], N[FC_GLS_MAX][FC_GLS_MAX];
    double y[FC_GLS_MAX], kprev[FC_GLS_MAX], x[3][FC_GLS_MAX];
    /* okf / swakf */
    fc_kf_state kf;
    double pg[FC_KF_CHANNELS][FC_KF_N][FC_KF_N]; /* gain recursions' covariances */
    double ftotal[3];
    double *kf_buf;  /* n_window x 3 */
    double *gains;   /* histories x gains_cap x FC_KF_N */
    double *prefix;  /* (settle_n + 1) x 3 */
    double *work;    /* 2 x (gains_cap + 1): weights and the adjoint's difference array */
    double *fw_V;    /* histories x fw_np x fw_m x fw_m */
    double *fw_C;    /* histories x fw_np x fw_m x fw_nw */
    double *fw_E;    /* histories x fw_np x fw_nw x fw_nw */
    double *fw_vec;  /* 4 x fw_nw scratch */
    double fw_T[FC_FW_MMAX][FC_FW_MMAX + 1], fw_y[FC_FW_MMAX + 1], fw_te[FC_FW_MMAX + 1], fw_ce[FC_FW_MMAX + 1];
    double fw_co[FC_FW_MMAX + 1]; /* scratch of the forward step */
} fc_gc_stream;

typedef struct {
    double heading, heading_sigma, roll, pitch, duration_s;
    double rate[3], rate_sigma[3];
    int aligned, is_static, motion_decided; /* is_static: decided and no motion (0 while undecided) */
    double gyro_ratio, accel_ratio;
} fc_gc_result;

/* the prior of a profile's x gyro at fs (NoiseCovariance.from_gyro_noise) */
void fc_prior_from_terms(fc_prior *prior, const fc_gyro_terms *g, double fs);
/* 0 or -1 (the message says why: a filter window below 2 samples, or okf/swakf accumulators beyond
   FC_MEMORY_BUDGET_BYTES -- the swakf's grow with the square of its window) */
int fc_gc_config_init(fc_gc_config *c, double latitude, double fs, int method, int formula, double requirement,
                      double settling_s, double swakf_window_s, const fc_prior *prior, char *why, int why_len);
/* bytes of the heap arrays the stream needs */
double fc_gc_heap_bytes(const fc_gc_config *c);
/* allocation through the caller's functions; returns 0 or -1 (out of memory) */
int fc_gc_stream_alloc(fc_gc_stream *s, const fc_gc_config *c, void *(*alloc)(void *, size_t), void *env);
void fc_gc_stream_free(fc_gc_stream *s, void (*release)(void *, void *), void *env);
void fc_gc_stream_reset(fc_gc_stream *s, const fc_gc_config *c);
/* add the mean of m >= 1 samples: gyro [rad/s], accel [m/s^2] */
void fc_gc_push_block(const fc_gc_config *c, fc_gc_stream *s, const double z[3], const double f[3], int64_t m);
/* 0, or -1 before 4 samples */
int fc_gc_result_get(const fc_gc_config *c, fc_gc_stream *s, fc_gc_result *r);

/* fogcompass.model.gyrocompass: level (roll, pitch [rad] of the mean specific force f [m/s^2]), _heading
   (formula FC_GC_ATAN2 | FC_GC_ACOS of the mean rate w [rad/s], [0, 2 pi)) and _heading_sigma (the variances
   w_var, f_var of the six means through the heading formula [rad]) */
void fc_gc_level(const double f[3], double *roll, double *pitch);
double fc_gc_heading(int formula, const double w[3], const double f[3], double latitude);
double fc_gc_heading_sigma(int formula, const double w[3], const double f[3], double latitude, const double w_var[3],
                           const double f_var[3]);
/* Python's float x % m (the sign of m) */
double fc_gc_mod(double x, double m);

#endif
