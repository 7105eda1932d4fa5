/* fc_rng: Philox4x64-10 and the ziggurat of fogcompass.model.rng (see fc_rng.h). */
#include "fc_rng.h"

#include <math.h>

#include "fc_tables.h"

#define FC_M0 UINT64_C(0xD2E7470EE14C6C93)
#define FC_M1 UINT64_C(0xCA5A826395121157)
#define FC_W0 UINT64_C(0x9E3779B97F4A7C15)
#define FC_W1 UINT64_C(0xBB67AE8584CAA73B)
#define FC_TWO_M53 (1.0 / 9007199254740992.0)

static inline uint64_t mulhilo(uint64_t a, uint64_t b, uint64_t *lo)
{
#ifdef __SIZEOF_INT128__
    __extension__ typedef unsigned __int128 u128;
    u128 p = (u128)a * b;
    *lo = (uint64_t)p;
    return (uint64_t)(p >> 64);
#else
    uint64_t a0 = a & 0xFFFFFFFFu, a1 = a >> 32, b0 = b & 0xFFFFFFFFu, b1 = b >> 32;
    uint64_t t = a1 * b0 + ((a0 * b0) >> 32);
    uint64_t w1 = (t & 0xFFFFFFFFu) + a0 * b1;
    *lo = a * b;
    return a1 * b1 + (t >> 32) + (w1 >> 32);
#endif
}

fc_key fc_rng_key(uint64_t seed)
{
    fc_key k;
    k.k0 = seed;
    k.k1 = FC_KEY_TAG;
    return k;
}

void fc_philox4x64(const uint64_t ctr[4], fc_key key, uint64_t out[4])
{
    uint64_t c0 = ctr[0], c1 = ctr[1], c2 = ctr[2], c3 = ctr[3];
    uint64_t k0 = key.k0, k1 = key.k1;
    int r;
    for (r = 0; r < 10; ++r) {
        uint64_t lo0, lo1, hi0, hi1;
        if (r > 0) {
            k0 += FC_W0;
            k1 += FC_W1;
        }
        hi0 = mulhilo(FC_M0, c0, &lo0);
        hi1 = mulhilo(FC_M1, c2, &lo1);
        c0 = hi1 ^ c1 ^ k0;
        c1 = lo1;
        c2 = hi0 ^ c3 ^ k1;
        c3 = lo0;
    }
    out[0] = c0;
    out[1] = c1;
    out[2] = c2;
    out[3] = c3;
}

/* the retry words of one deviate: blocks (k, s, d + 2, attempt), attempt = 1, 2, ... */
typedef struct {
    fc_key key;
    uint64_t k, s, d, attempt;
    uint64_t words[4];
    int used;
} retry_stream;

static uint64_t next_word(retry_stream *rs)
{
    if (rs->used == 4) {
        uint64_t ctr[4];
        rs->attempt += 1;
        ctr[0] = rs->k;
        ctr[1] = rs->s;
        ctr[2] = rs->d + 2;
        ctr[3] = rs->attempt;
        fc_philox4x64(ctr, rs->key, rs->words);
        rs->used = 0;
    }
    return rs->words[rs->used++];
}

#if defined(__GNUC__)
__attribute__((noinline, cold))
#endif
static double normal_slow(uint64_t w, fc_key key, uint64_t k, uint64_t s, uint64_t d)
{
    retry_stream rs;
    rs.key = key;
    rs.k = k;
    rs.s = s;
    rs.d = d;
    rs.attempt = 0;
    rs.used = 4;
    for (;;) {
        int i = (int)(w & 0xFFu);
        int negative = (int)((w >> 8) & 1u);
        double x = (double)(w >> 11) * FC_TWO_M53 * fc_zig_x[i];
        uint64_t u;
        if (x < fc_zig_x[i + 1])
            return negative ? -x : x;
        u = next_word(&rs);
        if (i == 0) {
            for (;;) { /* tail beyond r (Marsaglia 1964) */
                double u1 = ((double)(u >> 11) + 1.0) * FC_TWO_M53;
                double u2 = ((double)(next_word(&rs) >> 11) + 1.0) * FC_TWO_M53;
                double xx = -log(u1) / fc_zig_x[1];
                double yy = -log(u2);
                if (2.0 * yy > xx * xx) {
                    double val = fc_zig_x[1] + xx;
                    return negative ? -val : val;
                }
                u = next_word(&rs);
            }
        }
        {
            double y = fc_zig_f[i] + (double)(u >> 11) * FC_TWO_M53 * (fc_zig_f[i + 1] - fc_zig_f[i]);
            if (y < exp(-0.5 * x * x))
                return negative ? -x : x;
        }
        w = next_word(&rs);
    }
}

static inline double normal_of(uint64_t w, fc_key key, uint64_t k, uint64_t s, uint64_t d)
{
    int i = (int)(w & 0xFFu);
    double x = (double)(w >> 11) * FC_TWO_M53 * fc_zig_x[i];
    if (x < fc_zig_x[i + 1])
        return ((w >> 8) & 1u) ? -x : x;
    return normal_slow(w, key, k, s, d);
}

void fc_rng_normals(fc_key key, uint32_t domain, uint64_t k, int s_lo, int s_hi, double *out)
{
    int g, j;
    uint64_t ctr[4], words[4];
    if (s_hi <= s_lo)
        return;
    ctr[0] = k;
    ctr[2] = domain;
    ctr[3] = 0;
    for (g = s_lo >> 2; g <= (s_hi - 1) >> 2; ++g) {
        ctr[1] = (uint64_t)g;
        fc_philox4x64(ctr, key, words);
        for (j = 0; j < 4; ++j) {
            int s = 4 * g + j;
            if (s >= s_lo && s < s_hi)
                out[s - s_lo] = normal_of(words[j], key, k, (uint64_t)s, domain);
        }
    }
}
