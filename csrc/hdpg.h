/*
 * hdpg.h -- C99 kernels of HDPG, hyperdimensional policy-based RL.
 *
 * The math follows docs/algorithm.md ("The contract"). Symbols:
 *   n  observation size      m  action size
 *   D  hypervector dimension N  samples in a batch
 *   S  observations (N x n)  H  base hypervectors (n x D)  B  bias (D)
 *   P = S.H + B  (N x D)     X = cos P  (actor encoding)
 *   Z = e^{iP} = (cos P, sin P)  (critic encoding)
 *   C  actor model: m model hypervectors C_1..C_m of D (the paper's C),
 *      stored as Ct (m x D), i.e. C^T row-major; a D x m NumPy array in
 *      Fortran order has exactly this layout.
 *   M = M_re + i M_im  critic model (D)
 *
 * Conventions (MuJoCo / CMSIS style), shared with hdpg_q15.h:
 *   - every array is dense, row-major (C order), float32 unless named *_q15;
 *   - outputs come first (a model updated in place counts as an output),
 *     then inputs, then scalar parameters, sizes last;
 *   - the caller allocates every buffer; no kernel allocates, prints or exits;
 *   - every kernel returns an hdpg_status; HDPG_OK is 0.
 *   - OpenMP (when compiled with it) splits work over samples or over
 *     dimensions, never over a reduction, so results do not depend on the
 *     number of threads.
 */
#ifndef HDPG_H
#define HDPG_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define HDPG_VERSION_MAJOR 0
#define HDPG_VERSION_MINOR 1

/* Largest action size m a kernel accepts (actor_grad keeps m sums on the stack). */
#ifndef HDPG_MAX_ACT /* a board's build may set it smaller (its stack holds m-sized arrays) */
#define HDPG_MAX_ACT 256
#endif

typedef enum {
    HDPG_OK = 0,
    HDPG_ERR_NULL = 1,      /* a required pointer is NULL */
    HDPG_ERR_SIZE = 2,      /* a size is <= 0 (or too large) */
    HDPG_ERR_VALUE = 3,     /* a parameter is out of its domain (e.g. sigma <= 0) */
    HDPG_ERR_FORMAT = 4,    /* a model blob has a bad magic / version / size */
    HDPG_ERR_CHECKSUM = 5,  /* a model blob's payload checksum does not match */
    HDPG_ERR_NONFINITE = 6  /* an input (an observation) holds NaN or inf */
} hdpg_status;

/* A short, static, human-readable message for a status code. */
const char *hdpg_status_str(hdpg_status status);

/* Nonzero when the library was compiled with OpenMP. */
int hdpg_has_openmp(void);

/* Threads OpenMP kernels will use (1 without OpenMP). */
int hdpg_get_num_threads(void);

/* Set the number of OpenMP threads (no-op without OpenMP). n >= 1. */
hdpg_status hdpg_set_num_threads(int n);

/* ---- SIMD paths ----------------------------------------------------------
 * The float32 kernels are compiled once per path (x86-64 gcc: SSE2, AVX2 and
 * AVX-512F; elsewhere only HDPG_SIMD_DEFAULT) and every path gives the same
 * bits: the same products, added in the same order, no contraction into FMA.
 * The library starts on the widest path this CPU supports; hdpg_simd_set
 * forces another (to bench or test one machine's paths). It also gates the
 * int16 kernels' AVX2 path (hdpg_q15_simd_level). Not thread-safe: set the
 * path before kernels run. */
typedef enum {
    HDPG_SIMD_DEFAULT = 0,  /* plain C vectorised for the base ISA (SSE2 on x86-64) */
    HDPG_SIMD_AVX2 = 1,     /* x86-64 AVX2 (256-bit; FMA is never used) */
    HDPG_SIMD_AVX512 = 2    /* x86-64 AVX-512F (512-bit) */
} hdpg_simd;
#define HDPG_SIMD_COUNT 3

/* Nonzero when this build and this CPU can run `path`. */
int hdpg_simd_supported(int path);

/* The path the kernels run now. */
int hdpg_simd_get(void);

/* Run `path` from now on; HDPG_ERR_VALUE (and no change) when it is not
 * supported here. */
hdpg_status hdpg_simd_set(int path);

/* "default", "avx2", "avx512" (NULL for a value that is not a path). */
const char *hdpg_simd_name(int path);

/* ---- float32 kernels ---------------------------------------------------- */

/* P[i,d] = sum_k S[i,k] H[k,d] + B[d].  P: N x D. */
hdpg_status hdpg_project_f32(float *P, const float *S, const float *H,
                             const float *B, int N, int n, int D);

/* cos_P[i,d] = cos(P[i,d]), sin_P[i,d] = sin(P[i,d]) with P = S.H + B,
 * fused (P is never stored).  |error| <= 3e-7 + float32 rounding of P. */
hdpg_status hdpg_encode_f32(float *cos_P, float *sin_P, const float *S,
                            const float *H, const float *B,
                            int N, int n, int D);

/* cos and sin of an array: c[i] = cos(x[i]), s[i] = sin(x[i]), len values.
 * Branch-free, vectorisable; |error| <= 3e-7 for |x| < 1e4. */
hdpg_status hdpg_sincos_f32(float *c, float *s, const float *x, int len);

/* mu[i,j] = sum_d X[i,d] Ct[j,d]   (mu = X.C).  mu: N x m. */
hdpg_status hdpg_actor_mean_f32(float *mu, const float *X, const float *Ct,
                                int N, int D, int m);

/* V[i] = (sum_d cos_P[i,d] M_re[d] + sin_P[i,d] M_im[d]) / D.  V: N. */
hdpg_status hdpg_critic_value_f32(float *V, const float *cos_P,
                                  const float *sin_P, const float *M_re,
                                  const float *M_im, int N, int D);

/* Paper eq. 6, sample by sample, i = 0..count-1, on row r = rows[i]
 * (r = i when rows is NULL, and then count is ignored: all N rows):
 *   delta = targets[r] - V(r)   (V with the model as updated so far)
 *   M_re += beta * delta * cos_P[r,:];  M_im += beta * delta * sin_P[r,:]
 * M_re, M_im (D) are updated in place. rows lets a caller shuffle the visiting
 * order per epoch without copying rows; count >= 1 (HDPG_ERR_SIZE) and every
 * index must be in [0, N) (HDPG_ERR_VALUE otherwise, before anything is
 * written). Serial over samples by definition; vectorised over D. The int16
 * twin hdpg_critic_update_q15 takes its arguments in the same order. */
hdpg_status hdpg_critic_update_f32(float *M_re, float *M_im,
                                   const float *cos_P, const float *sin_P,
                                   const float *targets, const int64_t *rows,
                                   float beta, int N, int D, int count);

/* Re-encoding twins of the two above, for a batch kept as observations: row r's
 * (cos P, sin P) is computed from S[r] (N x n, the normalised observations)
 * with H (n x D) and B (D) where it is read, into enc (2 D floats, the
 * caller's), as hdpg_encode_f32 and hdpg_act_f32 compute it; so the results are
 * the encoded kernels' on the encoded batch, bit for bit. Memory O(D), time
 * one encoding per row read. Arguments otherwise as above. */
hdpg_status hdpg_critic_update_enc_f32(float *M_re, float *M_im, float *enc, const float *S,
                                       const float *H, const float *B, const float *targets,
                                       const int64_t *rows, float beta, int N, int n, int D,
                                       int count);
hdpg_status hdpg_critic_value_enc_f32(float *V, float *enc, const float *S, const float *H,
                                      const float *B, const float *M_re, const float *M_im,
                                      int N, int n, int D);

/* Clipped policy loss and its analytic gradient w.r.t. C (docs/algorithm.md):
 *   mu = X.C;  logp_t = sum_j -(a_tj-mu_tj)^2/(2 sigma_j^2) - log sigma_j - log(2 pi)/2
 *   r_t = exp(logp_t - logp_old_t)
 *   l_t = min(r_t A_t, clip(r_t, 1-eps, 1+eps) A_t);  loss = -(1/N) sum_t l_t
 *   active_t = !((A_t > 0 && r_t > 1+eps) || (A_t < 0 && r_t < 1-eps))
 *   G_tj = active_t A_t r_t (a_tj - mu_tj) / sigma_j^2
 *   grad = dL/dC = -(1/N) X^T G, written transposed: gradT (m x D)
 *   grad_log_sigma_j = dL/dlog sigma_j
 *                    = -(1/N) sum_t active_t A_t r_t ((a_tj-mu_tj)^2/sigma_j^2 - 1)
 * The sums run over the T samples t = rows[0..count-1] of the N rows of X,
 * actions, logp_old and adv (all N rows, T = N, when rows is NULL): a
 * minibatch without copying. Indices must be in [0, N) (HDPG_ERR_VALUE).
 * Outputs: gradT (m x D) and loss are required; logp_new (T) and
 * grad_log_sigma (m) are optional (NULL to skip). scratch must hold
 * hdpg_actor_grad_scratch_f32(T, m) floats. sigma_j > 0, clip_eps >= 0.
 * Parallel over D for the gradient and over samples for G; every sum over
 * samples runs in sample order, so the result does not depend on threads. */
int hdpg_actor_grad_scratch_f32(int N, int m);
hdpg_status hdpg_actor_grad_f32(float *gradT, double *loss, float *logp_new,
                                float *grad_log_sigma, float *scratch,
                                const float *X, const float *actions,
                                const float *logp_old, const float *adv,
                                const float *Ct, const float *sigma,
                                const int64_t *rows, int count,
                                float clip_eps, int N, int D, int m);

/* The per-step act path, fused, for K observations (K = 1 for one env):
 *   s = clip((obs - obs_mean) * obs_inv_std, -obs_clip, obs_clip)   (K x n)
 *   P = s.H + B;  cos_P, sin_P (K x D);  mu = cos_P.C (K x m, C as Ct);
 *   V = (cos_P.M_re + sin_P.M_im)/D (K).
 * obs is float64 (what simulators produce); every other array is float32.
 * All outputs are written (the trainer keeps s, cos_P, sin_P in its rollout
 * buffer). HDPG_ERR_NONFINITE if obs holds NaN or inf (checked before
 * anything is written). */
hdpg_status hdpg_act_f32(float *mu, float *V, float *s, float *cos_P,
                         float *sin_P, const double *obs,
                         const float *obs_mean, const float *obs_inv_std,
                         float obs_clip, const float *H, const float *B,
                         const float *Ct, const float *M_re,
                         const float *M_im, int K, int n, int D, int m);

#ifdef __cplusplus
}
#endif

#endif /* HDPG_H */
