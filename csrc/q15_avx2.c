/*
 * q15_avx2.c -- the hand-vectorised AVX2 path of the int16 kernels (x86-64;
 * see q15_internal.h for when it is compiled and q15.c for the dispatch).
 *
 * Every function here gives the bits of the portable C of q15.c: the
 * arithmetic is exact integer, so only the order of exact additions differs.
 * Two identities make the 16-bit multiplies exact:
 *   - phase: pmaddwd of (H[k,d], H[k+1,d]) with (s[k], s[k+1]) is the sum of
 *     two products mod 2^32 (its one overflow, 2 (-2^15)^2 = 2^31, wraps to
 *     the right residue), and every addition is mod 2^32;
 *   - actor / critic: with |cos_q|, |sin_q| <= 32767 (or a row checked to hold
 *     no -32768) a pair sum p of two products satisfies |p| < 2^31 (pmaddwd is
 *     exact). Pair sums are accumulated as hi = sum (p >> 16) (arithmetic) and
 *     sum p (mod 2^32) per lane; then sum (p & 0xFFFF) = sum p - 2^16 hi
 *     (mod 2^32), which is exact while a lane adds fewer than 2^16 terms
 *     (<= 2 Q15_VBLOCK / 8 here), and the total is 2^16 hi + lo in int64.
 * The functions are compiled for AVX2 by attribute, so the rest of the
 * library needs no -mavx2; callers check hdpg_q15_simd_level() first.
 */
#include <string.h>
#include "q15_internal.h"

#if Q15_AVX2
#include <immintrin.h>
#define Q15_TARGET __attribute__((target("avx2")))

/* cos_q of 8 phases from packed entries e (T | dt << 16) and fractions f:
 * floor((T 2^16 + dt f + 2^15) / 2^16) = T + rsr(dt f, 16). T 2^16 + dt f lies
 * between T[i] 2^16 and T[i+1] 2^16, so with the 2^15 it stays below 2^31. */
Q15_TARGET
static inline __m256i q15_interp8_avx2(__m256i e, __m256i f)
{
    const __m256i x = _mm256_add_epi32(_mm256_slli_epi32(e, 16),
                                       _mm256_mullo_epi32(_mm256_srai_epi32(e, 16), f));
    return _mm256_srai_epi32(_mm256_add_epi32(x, _mm256_set1_epi32(1 << 15)), 16);
}

/* Sum of the 8 int32 lanes (|lanes| small: see the fold bounds). */
Q15_TARGET
static inline int32_t q15_hsum8_avx2(__m256i v)
{
    __m128i x = _mm_add_epi32(_mm256_castsi256_si128(v), _mm256_extracti128_si256(v, 1));
    x = _mm_add_epi32(x, _mm_shuffle_epi32(x, 0x4E));
    x = _mm_add_epi32(x, _mm_shuffle_epi32(x, 0xB1));
    return _mm_cvtsi128_si32(x);
}

/* 2^16 sum(hi) + sum(lo) with lo = sum - (hi << 16) per lane (see above). */
Q15_TARGET
static inline int64_t q15_fold_avx2(__m256i hi, __m256i sum)
{
    const __m256i lo = _mm256_sub_epi32(sum, _mm256_slli_epi32(hi, 16));
    return (int64_t)q15_hsum8_avx2(hi) * 65536 + (int64_t)q15_hsum8_avx2(lo);
}

/* Phases of the 16 columns [d, d + 16) as two vectors of 8: lo holds columns
 * d + {0..3, 8..11}, hi d + {4..7, 12..15} (the lane order of unpack; the
 * packs in the caller restores the natural order). */
Q15_TARGET
static Q15_ALWAYS_INLINE void q15_phase16_avx2(__m256i *lo, __m256i *hi, const int16_t *s,
                                    const int16_t *H, const uint16_t *B, __m128i sh,
                                    int n, size_t D, size_t d)
{
    __m256i a0 = _mm256_setzero_si256(), a1 = _mm256_setzero_si256();
    const int16_t *h = H + d;
    int k = 0;
    for (; k + 1 < n; k += 2, h += 2 * D) {
        int32_t pair;                           /* s[k] | s[k+1] << 16 (little-endian) */
        memcpy(&pair, s + k, sizeof pair);
        const __m256i sp = _mm256_set1_epi32(pair);
        const __m256i h0 = _mm256_loadu_si256((const __m256i *)h);
        const __m256i h1 = _mm256_loadu_si256((const __m256i *)(h + D));
        a0 = _mm256_add_epi32(a0, _mm256_madd_epi16(_mm256_unpacklo_epi16(h0, h1), sp));
        a1 = _mm256_add_epi32(a1, _mm256_madd_epi16(_mm256_unpackhi_epi16(h0, h1), sp));
    }
    if (k < n) {
        const __m256i sp = _mm256_set1_epi32((int32_t)(uint16_t)s[k]);
        const __m256i h0 = _mm256_loadu_si256((const __m256i *)h);
        const __m256i z = _mm256_setzero_si256();
        a0 = _mm256_add_epi32(a0, _mm256_madd_epi16(_mm256_unpacklo_epi16(h0, z), sp));
        a1 = _mm256_add_epi32(a1, _mm256_madd_epi16(_mm256_unpackhi_epi16(h0, z), sp));
    }
    const __m256i b = _mm256_loadu_si256((const __m256i *)(B + d));
    const __m256i z = _mm256_setzero_si256();
    *lo = _mm256_add_epi32(_mm256_sll_epi32(a0, sh), _mm256_unpacklo_epi16(z, b));
    *hi = _mm256_add_epi32(_mm256_sll_epi32(a1, sh), _mm256_unpackhi_epi16(z, b));
}

/* The table entries of 4 indices, two in each 64-bit word: the low and the
 * high 32 bits of x give the low 128 bits of the result, those of y the high
 * 128 bits. Scalar loads (vmovq, vmovhpd, vinserti128), not vpgather: a
 * gather is microcoded on AMD (Zen 3: 16 elements of vpgatherdq cost about
 * twice these 16 loads and 8 vmovq / vpextrq of the index pairs) and slowed
 * on Intel by the GDS mitigation. */
Q15_TARGET
static inline __m256i q15_entries4_avx2(uint64_t x, uint64_t y)
{
    const uint64_t *tab = hdpg_q15_packed_table;
    const __m128d l = _mm_loadh_pd(_mm_castsi128_pd(_mm_loadl_epi64((const __m128i *)(tab + (uint32_t)x))),
                                   (const double *)(tab + (x >> 32)));
    const __m128d h = _mm_loadh_pd(_mm_castsi128_pd(_mm_loadl_epi64((const __m128i *)(tab + (uint32_t)y))),
                                   (const double *)(tab + (y >> 32)));
    return _mm256_inserti128_si256(_mm256_castsi128_si256(_mm_castpd_si128(l)), _mm_castpd_si128(h), 1);
}

/* The cosine's pairs (the low halves of the table's entries) of the 8
 * indices of i, as 8 int32 (the same bits: gcc and clang convert modulo 2^32). */
Q15_TARGET
static inline __m256i q15_cos_entries8_avx2(__m256i i)
{
    const uint64_t *tab = hdpg_q15_packed_table;
    const __m128i a = _mm256_castsi256_si128(i), b = _mm256_extracti128_si256(i, 1);
    const uint64_t w[4] = {(uint64_t)_mm_cvtsi128_si64(a), (uint64_t)_mm_extract_epi64(a, 1),
                           (uint64_t)_mm_cvtsi128_si64(b), (uint64_t)_mm_extract_epi64(b, 1)};
#define Q15_COS_PAIR(k) ((int)(uint32_t)tab[k])
    return _mm256_setr_epi32(Q15_COS_PAIR((uint32_t)w[0]), Q15_COS_PAIR(w[0] >> 32),
                             Q15_COS_PAIR((uint32_t)w[1]), Q15_COS_PAIR(w[1] >> 32),
                             Q15_COS_PAIR((uint32_t)w[2]), Q15_COS_PAIR(w[2] >> 32),
                             Q15_COS_PAIR((uint32_t)w[3]), Q15_COS_PAIR(w[3] >> 32));
#undef Q15_COS_PAIR
}

/* cos_q (and sin_q) of the 16 phases (lo, hi), as 16 int16 in the order
 * lo[0..3], hi[0..3], lo[4..7], hi[4..7] (the column order for the lanes of
 * q15_phase16_avx2). With the sine, each 64-bit entry (cos pair | sin pair
 * << 32, see q15_internal.h) gives both interpolations of its phase: the
 * entries of lanes 0 1 | 4 5 meet the fractions of unpacklo (f0 f0 f1 f1 |
 * f4 f4 f5 f5), those of lanes 2 3 | 6 7 unpackhi's, so the interpolated
 * vectors hold (cos, sin) int32 pairs; packs makes them int16 pairs, the byte
 * shuffle splits each 128-bit lane into 4 cos and 4 sin, and the 64-bit
 * unpacks put the quarters in order. */
Q15_TARGET
static Q15_ALWAYS_INLINE void q15_table16_avx2(__m256i *c, __m256i *s, __m256i lo, __m256i hi, int want_sin)
{
    const __m256i m16 = _mm256_set1_epi32(0xFFFF);
    const __m256i flo = _mm256_and_si256(_mm256_srli_epi32(lo, 32 - HDPG_Q15_LUT_BITS - HDPG_Q15_LUT_FRAC), m16);
    const __m256i fhi = _mm256_and_si256(_mm256_srli_epi32(hi, 32 - HDPG_Q15_LUT_BITS - HDPG_Q15_LUT_FRAC), m16);
    const __m256i ilo = _mm256_srli_epi32(lo, 32 - HDPG_Q15_LUT_BITS);
    const __m256i ihi = _mm256_srli_epi32(hi, 32 - HDPG_Q15_LUT_BITS);
    if (!want_sin) {
        *c = _mm256_packs_epi32(q15_interp8_avx2(q15_cos_entries8_avx2(ilo), flo),
                                q15_interp8_avx2(q15_cos_entries8_avx2(ihi), fhi));
        return;
    }
    /* the index pairs of lanes (0 1), (2 3), (4 5), (6 7) of ilo and of ihi */
    const __m128i l0 = _mm256_castsi256_si128(ilo), l1 = _mm256_extracti128_si256(ilo, 1);
    const __m128i h0 = _mm256_castsi256_si128(ihi), h1 = _mm256_extracti128_si256(ihi, 1);
    const uint64_t l01 = (uint64_t)_mm_cvtsi128_si64(l0), l23 = (uint64_t)_mm_extract_epi64(l0, 1);
    const uint64_t l45 = (uint64_t)_mm_cvtsi128_si64(l1), l67 = (uint64_t)_mm_extract_epi64(l1, 1);
    const uint64_t h01 = (uint64_t)_mm_cvtsi128_si64(h0), h23 = (uint64_t)_mm_extract_epi64(h0, 1);
    const uint64_t h45 = (uint64_t)_mm_cvtsi128_si64(h1), h67 = (uint64_t)_mm_extract_epi64(h1, 1);
    const __m256i rA = q15_interp8_avx2(q15_entries4_avx2(l01, l45), _mm256_unpacklo_epi32(flo, flo));
    const __m256i rB = q15_interp8_avx2(q15_entries4_avx2(l23, l67), _mm256_unpackhi_epi32(flo, flo));
    const __m256i rC = q15_interp8_avx2(q15_entries4_avx2(h01, h45), _mm256_unpacklo_epi32(fhi, fhi));
    const __m256i rD = q15_interp8_avx2(q15_entries4_avx2(h23, h67), _mm256_unpackhi_epi32(fhi, fhi));
    const __m256i split = _mm256_setr_epi8(0, 1, 4, 5, 8, 9, 12, 13, 2, 3, 6, 7, 10, 11, 14, 15,
                                           0, 1, 4, 5, 8, 9, 12, 13, 2, 3, 6, 7, 10, 11, 14, 15);
    /* x: cos, sin of lo[0..3] | cos, sin of lo[4..7] (4 int16 each); y: of hi */
    const __m256i x = _mm256_shuffle_epi8(_mm256_packs_epi32(rA, rB), split);
    const __m256i y = _mm256_shuffle_epi8(_mm256_packs_epi32(rC, rD), split);
    *c = _mm256_unpacklo_epi64(x, y);
    *s = _mm256_unpackhi_epi64(x, y);
}

/* sum_d x[d] w[d] over len (a multiple of 16, <= Q15_VBLOCK) columns, exact,
 * for |x[d]| <= 32767. */
Q15_TARGET
static inline int64_t q15_dot_cos_avx2(const int16_t *x, const int16_t *w, int len)
{
    __m256i hi = _mm256_setzero_si256(), sum = _mm256_setzero_si256();
    for (int d = 0; d < len; d += 16) {
        const __m256i pr = _mm256_madd_epi16(_mm256_load_si256((const __m256i *)(x + d)),
                                             _mm256_loadu_si256((const __m256i *)(w + d)));
        hi = _mm256_add_epi32(hi, _mm256_srai_epi32(pr, 16));
        sum = _mm256_add_epi32(sum, pr);
    }
    return q15_fold_avx2(hi, sum);
}

/* sum_d c[d] u[d] + s[d] v[d], the same way (two pair sums per lane and step);
 * len a multiple of 16, <= Q15_VBLOCK. Unaligned loads: the act path's aligned
 * stack blocks and the batch kernels' rows share it (an unaligned load of
 * aligned data costs the same). */
Q15_TARGET
static inline int64_t q15_dot2u_avx2(const int16_t *c, const int16_t *u, const int16_t *s,
                              const int16_t *v, int len)
{
    __m256i hi = _mm256_setzero_si256(), sum = _mm256_setzero_si256();
    for (int d = 0; d < len; d += 16) {
        const __m256i p0 = _mm256_madd_epi16(_mm256_loadu_si256((const __m256i *)(c + d)),
                                             _mm256_loadu_si256((const __m256i *)(u + d)));
        const __m256i p1 = _mm256_madd_epi16(_mm256_loadu_si256((const __m256i *)(s + d)),
                                             _mm256_loadu_si256((const __m256i *)(v + d)));
        hi = _mm256_add_epi32(hi, _mm256_add_epi32(_mm256_srai_epi32(p0, 16),
                                                    _mm256_srai_epi32(p1, 16)));
        sum = _mm256_add_epi32(sum, _mm256_add_epi32(p0, p1));
    }
    return q15_fold_avx2(hi, sum);
}

/* The act path of one row (D >= 16, every column) into acc; want_sin and enc
 * are constants in each caller (one loop each), enc implies want_sin. The
 * D & 15 tail columns are the last lanes of one more group of 16, the columns
 * [D - 16, D): its loads stay inside the rows, its first 16 - (D & 15) lanes
 * are columns done already (their encodings are stored again, the same
 * values), and the mask zeroes their cos_q and sin_q before the dots, so that
 * they add nothing. */
Q15_TARGET
static Q15_ALWAYS_INLINE void q15_forward_avx2(int64_t *restrict acc, const hdpg_q15_model *p,
                                               const int16_t *restrict s_q, int critic,
                                               int16_t *restrict enc_c, int16_t *restrict enc_s,
                                               const int want_sin, const int enc)
{
    const int n = p->n, D = p->D, m = p->m, D16 = D & ~15;
    const __m128i sh = _mm_cvtsi32_si128(32 - p->s_frac - p->h_frac);
    int16_t cb[Q15_VBLOCK] __attribute__((aligned(32))), sb[Q15_VBLOCK] __attribute__((aligned(32)));
    for (int d0 = 0; d0 < D16; d0 += Q15_VBLOCK) {
        const int len = D16 - d0 < Q15_VBLOCK ? D16 - d0 : Q15_VBLOCK;
        /* the phases of the next group are computed before the table reads of
         * this one: two independent chains in the out-of-order window */
        __m256i nlo, nhi;
        q15_phase16_avx2(&nlo, &nhi, s_q, p->H, p->B, sh, n, (size_t)D, (size_t)d0);
        for (int g = 0; g < len; g += 16) {
            __m256i lo = nlo, hi = nhi, c, s = _mm256_setzero_si256();
            if (g + 16 < len)
                q15_phase16_avx2(&nlo, &nhi, s_q, p->H, p->B, sh, n, (size_t)D, (size_t)(d0 + g + 16));
            q15_table16_avx2(&c, &s, lo, hi, want_sin);
            _mm256_store_si256((__m256i *)(cb + g), c);
            if (want_sin)
                _mm256_store_si256((__m256i *)(sb + g), s);
            if (enc) {
                _mm256_storeu_si256((__m256i *)(enc_c + d0 + g), c);
                _mm256_storeu_si256((__m256i *)(enc_s + d0 + g), s);
            }
        }
        for (int j = 0; j < m; j++)
            acc[j] += q15_dot_cos_avx2(cb, p->Ct + (size_t)j * D + d0, len);
        if (critic)
            acc[m] += q15_dot2u_avx2(cb, p->M_re + d0, sb, p->M_im + d0, len);
    }
    if (D16 < D) {
        const size_t d = (size_t)D - 16;
        __m256i lo, hi, c, s = _mm256_setzero_si256();
        q15_phase16_avx2(&lo, &hi, s_q, p->H, p->B, sh, n, (size_t)D, d);
        q15_table16_avx2(&c, &s, lo, hi, want_sin);
        if (enc) {
            _mm256_storeu_si256((__m256i *)(enc_c + d), c);
            _mm256_storeu_si256((__m256i *)(enc_s + d), s);
        }
        const __m256i lane = _mm256_setr_epi16(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
        const __m256i keep = _mm256_cmpgt_epi16(lane, _mm256_set1_epi16((int16_t)(D16 - (int)d - 1)));
        _mm256_store_si256((__m256i *)cb, _mm256_and_si256(c, keep));
        _mm256_store_si256((__m256i *)sb, _mm256_and_si256(s, keep));
        for (int j = 0; j < m; j++)
            acc[j] += q15_dot_cos_avx2(cb, p->Ct + (size_t)j * D + d, 16);
        if (critic)
            acc[m] += q15_dot2u_avx2(cb, p->M_re + d, sb, p->M_im + d, 16);
    }
}

/* With enc_c (and enc_s) not NULL, the row's encodings cos_q, sin_q are
 * written there too (sin_q computed even without the critic). */
Q15_TARGET
void hdpg_q15_avx2_forward(int64_t *restrict acc, const hdpg_q15_model *p,
                           const int16_t *restrict s_q, int critic,
                           int16_t *restrict enc_c, int16_t *restrict enc_s)
{
    if (enc_c)
        q15_forward_avx2(acc, p, s_q, critic, enc_c, enc_s, 1, 1);
    else if (critic)
        q15_forward_avx2(acc, p, s_q, 1, NULL, NULL, 1, 0);
    else
        q15_forward_avx2(acc, p, s_q, 0, NULL, NULL, 0, 0);
}

/* ---- batch helpers: columns [0, len & ~15) of one row ------------------------- */

Q15_TARGET
void hdpg_q15_avx2_project_row(uint32_t *th, const int16_t *s, const int16_t *H,
                               const uint16_t *B, int sh, int n, int D)
{
    const __m128i shv = _mm_cvtsi32_si128(sh);
    for (int d = 0; d + 16 <= D; d += 16) {
        __m256i lo, hi;
        q15_phase16_avx2(&lo, &hi, s, H, B, shv, n, (size_t)D, (size_t)d);
        _mm256_storeu_si256((__m256i *)(th + d), _mm256_permute2x128_si256(lo, hi, 0x20));
        _mm256_storeu_si256((__m256i *)(th + d + 8), _mm256_permute2x128_si256(lo, hi, 0x31));
    }
}

Q15_TARGET
void hdpg_q15_avx2_encode_row(int16_t *c, int16_t *sn, const int16_t *s, const int16_t *H,
                              const uint16_t *B, int sh, int n, int D)
{
    const __m128i shv = _mm_cvtsi32_si128(sh);
    for (int d = 0; d + 16 <= D; d += 16) {
        __m256i lo, hi, cv, sv;
        q15_phase16_avx2(&lo, &hi, s, H, B, shv, n, (size_t)D, (size_t)d);
        q15_table16_avx2(&cv, &sv, lo, hi, 1);
        _mm256_storeu_si256((__m256i *)(c + d), cv);
        _mm256_storeu_si256((__m256i *)(sn + d), sv);
    }
}

/* The packs interleaves 128-bit halves, which the 64-bit permute puts back. */
Q15_TARGET
void hdpg_q15_avx2_sincos(int16_t *c, int16_t *s, const uint32_t *th, int len)
{
    for (int d = 0; d + 16 <= len; d += 16) {
        __m256i cv, sv;
        q15_table16_avx2(&cv, &sv, _mm256_loadu_si256((const __m256i *)(th + d)),
                         _mm256_loadu_si256((const __m256i *)(th + d + 8)), 1);
        _mm256_storeu_si256((__m256i *)(c + d), _mm256_permute4x64_epi64(cv, 0xD8));
        _mm256_storeu_si256((__m256i *)(s + d), _mm256_permute4x64_epi64(sv, 0xD8));
    }
}

Q15_TARGET
int hdpg_q15_avx2_has_min16(const int16_t *x, int len)
{
    const __m256i mn = _mm256_set1_epi16(INT16_MIN);
    __m256i any = _mm256_setzero_si256();
    int d = 0;
    for (; d + 16 <= len; d += 16)
        any = _mm256_or_si256(any, _mm256_cmpeq_epi16(_mm256_loadu_si256((const __m256i *)(x + d)), mn));
    int r = !_mm256_testz_si256(any, any);
    for (; d < len; d++)
        r |= x[d] == INT16_MIN;
    return r;
}

/* Pair sums as in the act path, folded every Q15_VBLOCK columns. */
Q15_TARGET
int64_t hdpg_q15_avx2_dot(const int16_t *x, const int16_t *w, int len)
{
    int64_t acc = 0;
    for (int d0 = 0; d0 + 16 <= len; d0 += Q15_VBLOCK) {
        const int end = (len & ~15) - d0 < Q15_VBLOCK ? (len & ~15) : d0 + Q15_VBLOCK;
        __m256i hi = _mm256_setzero_si256(), sum = _mm256_setzero_si256();
        for (int d = d0; d < end; d += 16) {
            const __m256i pr = _mm256_madd_epi16(_mm256_loadu_si256((const __m256i *)(x + d)),
                                                 _mm256_loadu_si256((const __m256i *)(w + d)));
            hi = _mm256_add_epi32(hi, _mm256_srai_epi32(pr, 16));
            sum = _mm256_add_epi32(sum, pr);
        }
        acc += q15_fold_avx2(hi, sum);
    }
    return acc;
}

Q15_TARGET
int64_t hdpg_q15_avx2_dot2(const int16_t *c, const int16_t *u, const int16_t *s,
                           const int16_t *v, int len)
{
    int64_t acc = 0;
    const int d16 = len & ~15;
    for (int d0 = 0; d0 < d16; d0 += Q15_VBLOCK) {
        const int l = d16 - d0 < Q15_VBLOCK ? d16 - d0 : Q15_VBLOCK;
        acc += q15_dot2u_avx2(c + d0, u + d0, s + d0, v + d0, l);
    }
    return acc;
}

/* ---- the critic update (hdpg_critic_update_q15, q15_train.c) -------------------
 * Eight columns per vector, W in int32 lanes, cos_q / sin_q sign-extended to
 * int32 (vpmovsxwd). vpmuldq multiplies the even int32 lanes (0, 2, 4, 6) into
 * exact int64 products; the odd lanes are brought down by a 64-bit shift of
 * 32. No product needs a split or a check for -32768:
 *   - dot: c W with |c| <= 2^15, |W| <= 2^31 is |c W| <= 2^46, summed in four
 *     int64 lanes; any partial sum of the row's 2 D products is within
 *     2 D 2^46 <= 2^62 for D <= 2^15 (checked by the caller), so no lane can
 *     overflow, and the lanes and the tail add up to the exact int64 acc;
 *   - update: y = g x + 2^(us-1) (|g| <= 2^31, |x| <= 2^15: |y| < 2^47, exact
 *     in int64) and rsr(g x, us) = floor(y / 2^us) = y >> us (arithmetic).
 *     For 16 <= us <= 32 that value lies in [-2^30, 2^30] (|g x| <= 2^46), so
 *     it is its own low 32 bits: bits [us, us + 32) of y. A logical shift
 *     gives the same bits there (the two shifts differ only from bit 64 - us
 *     >= 32 up): even lanes take y >>> us, whose low half is the result, odd
 *     lanes y << (32 - us), whose high half is, and one blend makes 8 int32;
 *   - W + r with |r| <= 2^30 wraps in int32 lanes; it overflowed iff W and r
 *     share a sign the wrapped sum lacks, and then the result is INT32_MIN
 *     (W < 0) or INT32_MAX, which is (W >> 31) ^ INT32_MAX: q15_sat32 exactly.
 *     That check is a quarter of the work, and training never saturates, so
 *     the loop carries a bound B >= max_d |W[d]| (re and im): each row's
 *     |r| <= rmax = floor(|g| 2^15 / 2^us) + 1 (|rsr(y, us) - y / 2^us| <= 1/2),
 *     and while B + rmax <= INT32_MAX no column can saturate, so the row
 *     skips the check (sat32(W + r) = W + r) and B grows by rmax. When the
 *     bound is too loose it is re-measured from W; a row that may still
 *     saturate runs the check (and leaves B = 2^31).
 * The columns past D & ~7 use the int64 definitions (q15_critic_w). */

/* Sum of the 4 int64 lanes (each partial sum within the bound above). */
Q15_TARGET
static inline int64_t q15_hsum4q_avx2(__m256i v)
{
    const __m128i x = _mm_add_epi64(_mm256_castsi256_si128(v), _mm256_extracti128_si256(v, 1));
    return _mm_cvtsi128_si64(x) + _mm_extract_epi64(x, 1);
}

/* acc + x W for 8 columns: the even and the odd lanes' exact products. */
Q15_TARGET
static inline __m256i q15_mac8_avx2(__m256i acc, __m256i x, __m256i W)
{
    acc = _mm256_add_epi64(acc, _mm256_mul_epi32(x, W));
    return _mm256_add_epi64(acc, _mm256_mul_epi32(_mm256_srli_epi64(x, 32),
                                                  _mm256_srli_epi64(W, 32)));
}

/* sat32(W + rsr(g x, us)) for 8 columns (g in every lane, half = 2^(us-1) in
 * every int64 lane, sr = us, sl = 32 - us): see above; W + rsr(g x, us)
 * without the saturation when sat is 0 (a constant in each caller). */
Q15_TARGET
static inline __m256i q15_wupdate8_avx2(__m256i W, __m256i x, __m256i g, __m256i half,
                                        __m128i sr, __m128i sl, const int sat)
{
    const __m256i ye = _mm256_add_epi64(_mm256_mul_epi32(g, x), half);
    const __m256i yo = _mm256_add_epi64(_mm256_mul_epi32(g, _mm256_srli_epi64(x, 32)), half);
    const __m256i r = _mm256_blend_epi32(_mm256_srl_epi64(ye, sr), _mm256_sll_epi64(yo, sl), 0xAA);
    const __m256i sum = _mm256_add_epi32(W, r);
    if (!sat)
        return sum;
    const __m256i ov = _mm256_and_si256(_mm256_xor_si256(W, sum), _mm256_xor_si256(r, sum));
    const __m256i lim = _mm256_xor_si256(_mm256_srai_epi32(W, 31), _mm256_set1_epi32(INT32_MAX));
    return _mm256_castps_si256(_mm256_blendv_ps(_mm256_castsi256_ps(sum),
                                                _mm256_castsi256_ps(lim),
                                                _mm256_castsi256_ps(ov)));
}

Q15_TARGET
static inline __m256i q15_load8x16_avx2(const int16_t *x)
{
    return _mm256_cvtepi16_epi32(_mm_loadu_si128((const __m128i *)x));
}

/* The exact acc = sum_d c[d] W_re[d] + s[d] W_im[d] of one row. */
Q15_TARGET
static int64_t q15_critic_dot_avx2(const int16_t *c, const int16_t *s, const int32_t *W_re,
                                   const int32_t *W_im, int D)
{
    __m256i a = _mm256_setzero_si256(), b = _mm256_setzero_si256();
    int d = 0;
    for (; d + 8 <= D; d += 8) {
        a = q15_mac8_avx2(a, q15_load8x16_avx2(c + d), _mm256_loadu_si256((const __m256i *)(W_re + d)));
        b = q15_mac8_avx2(b, q15_load8x16_avx2(s + d), _mm256_loadu_si256((const __m256i *)(W_im + d)));
    }
    int64_t acc = q15_hsum4q_avx2(_mm256_add_epi64(a, b));
    for (; d < D; d++)
        acc += (int64_t)c[d] * W_re[d] + (int64_t)s[d] * W_im[d];
    return acc;
}

/* max_d |W[d]| over both halves (|INT32_MIN| = 2^31 as uint32). */
Q15_TARGET
static int64_t q15_maxabs_avx2(const int32_t *W_re, const int32_t *W_im, int D)
{
    __m256i m = _mm256_setzero_si256();
    int d = 0;
    for (; d + 8 <= D; d += 8) {
        m = _mm256_max_epu32(m, _mm256_abs_epi32(_mm256_loadu_si256((const __m256i *)(W_re + d))));
        m = _mm256_max_epu32(m, _mm256_abs_epi32(_mm256_loadu_si256((const __m256i *)(W_im + d))));
    }
    uint32_t lanes[8];
    _mm256_storeu_si256((__m256i *)lanes, m);
    int64_t B = 0;
    for (int l = 0; l < 8; l++)
        B = lanes[l] > B ? lanes[l] : B;
    for (; d < D; d++) {
        const int64_t a = W_re[d] < 0 ? -(int64_t)W_re[d] : W_re[d];
        const int64_t b = W_im[d] < 0 ? -(int64_t)W_im[d] : W_im[d];
        B = a > B ? a : B;
        B = b > B ? b : B;
    }
    return B;
}

/* The update of W by row (c, s) with g, and the exact dot of the updated W
 * with the next row (cn, sn), in one pass over the columns: the dot of row
 * r + 1 reads W after the update of row r (every column is updated before it
 * is read, so the result is that of two passes). sat: whether to saturate
 * (a constant in each call, so each gets its own loop). */
Q15_TARGET
static inline __attribute__((always_inline)) int64_t
q15_critic_step_avx2(int32_t *restrict W_re, int32_t *restrict W_im, const int16_t *c,
                     const int16_t *s, int64_t g, int us, const int16_t *cn, const int16_t *sn,
                     int D, const int sat)
{
    const __m256i gv = _mm256_set1_epi32((int32_t)g);
    const __m256i half = _mm256_set1_epi64x((int64_t)1 << (us - 1));
    const __m128i sr = _mm_cvtsi32_si128(us), sl = _mm_cvtsi32_si128(32 - us);
    __m256i a = _mm256_setzero_si256(), b = _mm256_setzero_si256();
    int d = 0;
    for (; d + 8 <= D; d += 8) {
        const __m256i wr = q15_wupdate8_avx2(_mm256_loadu_si256((const __m256i *)(W_re + d)),
                                             q15_load8x16_avx2(c + d), gv, half, sr, sl, sat);
        const __m256i wi = q15_wupdate8_avx2(_mm256_loadu_si256((const __m256i *)(W_im + d)),
                                             q15_load8x16_avx2(s + d), gv, half, sr, sl, sat);
        _mm256_storeu_si256((__m256i *)(W_re + d), wr);
        _mm256_storeu_si256((__m256i *)(W_im + d), wi);
        a = q15_mac8_avx2(a, q15_load8x16_avx2(cn + d), wr);
        b = q15_mac8_avx2(b, q15_load8x16_avx2(sn + d), wi);
    }
    int64_t acc = q15_hsum4q_avx2(_mm256_add_epi64(a, b));
    for (; d < D; d++) {
        W_re[d] = q15_critic_w(W_re[d], g, c[d], us);
        W_im[d] = q15_critic_w(W_im[d], g, s[d], us);
        acc += (int64_t)cn[d] * W_re[d] + (int64_t)sn[d] * W_im[d];
    }
    return acc;
}

/* Rows in the order of q15_train.c's portable loop; each row's acc comes
 * from the previous row's pass (the first from q15_critic_dot_avx2). The last
 * row's pass dots with itself, discarded. B: the bound on |W| (see above). */
Q15_TARGET
void hdpg_q15_avx2_critic_update(int32_t *W_re, int32_t *W_im, const int16_t *cos_q,
                                 const int16_t *sin_q, const int32_t *R_q, const int64_t *rows,
                                 int32_t step_q, int w_frac, int D, int count)
{
    const int us = 45 - w_frac;
    const size_t Dz = (size_t)D;
    size_t t = rows ? (size_t)rows[0] : 0;
    int64_t acc = q15_critic_dot_avx2(cos_q + t * Dz, sin_q + t * Dz, W_re, W_im, D);
    int64_t B = (int64_t)1 << 31;
    for (int r = 0; r < count; r++) {
        const size_t tn = r + 1 < count ? (rows ? (size_t)rows[r + 1] : (size_t)(r + 1)) : t;
        q15_prefetch_ahead(cos_q, sin_q, rows, r, count, Dz);
        const int64_t g = q15_critic_g(acc, R_q[t], step_q, w_frac);
        const int64_t rmax = (((g < 0 ? -g : g) << 15) >> us) + 1;
        if (B + rmax > INT32_MAX)
            B = q15_maxabs_avx2(W_re, W_im, D);
        const int16_t *c = cos_q + t * Dz, *s = sin_q + t * Dz;
        const int16_t *cn = cos_q + tn * Dz, *sn = sin_q + tn * Dz;
        if (B + rmax <= INT32_MAX) {
            acc = q15_critic_step_avx2(W_re, W_im, c, s, g, us, cn, sn, D, 0);
            B += rmax;
        } else {
            acc = q15_critic_step_avx2(W_re, W_im, c, s, g, us, cn, sn, D, 1);
            B = (int64_t)1 << 31;
        }
        t = tn;
    }
}

#else
/* Not an x86-64 AVX2 build: the portable C of q15.c is the only path (and ISO
 * C wants at least one declaration per translation unit). */
typedef int hdpg_q15_avx2_not_built;
#endif /* Q15_AVX2 */
