/* simd.c -- which SIMD path the float32 kernels run (see hdpg.h, "SIMD paths"). */
#include "hdpg_internal.h"

/* The widest path this CPU supports. */
static int simd_best(void)
{
#if HDPG_X86_PATHS
    if (__builtin_cpu_supports("avx512f"))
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
        return __builtin_cpu_supports("avx512f") != 0;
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
