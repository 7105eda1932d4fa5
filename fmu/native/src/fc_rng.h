/*
 * fc_rng: the counter-based generator of fogcompass.model.rng, in C.
 *
 * Philox4x64-10 keyed by (seed, FC_KEY_TAG); the normal deviate of stream s at index k
 * in domain d is made from word s % 4 of the block at counter (k, s / 4, d, 0) by a
 * 256-layer ziggurat; rejected words are followed by words of the blocks
 * (k, s, d + 2, 1), (k, s, d + 2, 2), ...  The ziggurat tables are generated from the
 * Python module (fc_tables.h), so both implementations use the same bits.
 */
#ifndef FC_RNG_H
#define FC_RNG_H

#include <stdint.h>

#define FC_RNG_SAMPLE 0u
#define FC_RNG_POWER_ON 1u

typedef struct { uint64_t k0, k1; } fc_key;

fc_key fc_rng_key(uint64_t seed);
void fc_philox4x64(const uint64_t ctr[4], fc_key key, uint64_t out[4]);
/* deviates of the streams s_lo .. s_hi - 1 at index k of domain d into out[0 .. s_hi - s_lo - 1] */
void fc_rng_normals(fc_key key, uint32_t domain, uint64_t k, int s_lo, int s_hi, double *out);

#endif
