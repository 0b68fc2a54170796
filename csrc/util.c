/* util.c -- status strings, OpenMP thread control and the SIMD path (hdpg.h;
 * here, not in a file of its own, so that the documented firmware file lists
 * of docs/embedding.md still link). */
#include "hdpg_internal.h"

const char *hdpg_status_str(hdpg_status status)
{
    switch (status) {
    case HDPG_OK: return "ok";
    case HDPG_ERR_NULL: return "a required buffer is NULL";
    case HDPG_ERR_SIZE: return "a size is not positive or too large";
    case HDPG_ERR_VALUE: return "a value is out of its domain (sigma <= 0, an exponent, ...)";
    case HDPG_ERR_FORMAT: return "bad model format (magic, version or size)";
    case HDPG_ERR_CHECKSUM: return "model checksum mismatch";
    case HDPG_ERR_NONFINITE: return "observation holds NaN or inf";
    }
    return "unknown status";
}

int hdpg_has_openmp(void)
{
#ifdef _OPENMP
    return 1;
#else
    return 0;
#endif
}

int hdpg_get_num_threads(void)
{
#ifdef _OPENMP
    return omp_get_max_threads();
#else
    return 1;
#endif
}

hdpg_status hdpg_set_num_threads(int n)
{
    HDPG_CHECK(n >= 1, HDPG_ERR_VALUE);
#ifdef _OPENMP
    omp_set_num_threads(n);
#endif
    return HDPG_OK;
}

/* The widest path this CPU supports. */
static int simd_best(void)
{
#if HDPG_X86_PATHS
    if (__builtin_cpu_supports(HDPG_AVX512_CPU))
        return HDPG_SIMD_AVX512;
    if (__builtin_cpu_supports("avx2"))
        return HDPG_SIMD_AVX2;
#endif
    return HDPG_SIMD_DEFAULT;
}

/* -1 until the first call of hdpg_simd_get (or set): then a path. */
static int simd_path = -1;

int hdpg_simd_supported(int path)
{
    if (path == HDPG_SIMD_DEFAULT)
        return 1;
#if HDPG_X86_PATHS
    if (path == HDPG_SIMD_AVX2)
        return __builtin_cpu_supports("avx2") != 0;
    if (path == HDPG_SIMD_AVX512)
        return __builtin_cpu_supports(HDPG_AVX512_CPU) != 0;
#endif
    return 0;
}

int hdpg_simd_get(void)
{
    if (simd_path < 0)
        simd_path = simd_best();
    return simd_path;
}

hdpg_status hdpg_simd_set(int path)
{
    HDPG_CHECK(hdpg_simd_supported(path), HDPG_ERR_VALUE);
    simd_path = path;
    return HDPG_OK;
}

const char *hdpg_simd_name(int path)
{
    switch (path) {
    case HDPG_SIMD_DEFAULT: return "default";
    case HDPG_SIMD_AVX2: return "avx2";
    case HDPG_SIMD_AVX512: return "avx512";
    }
    return NULL;
}
