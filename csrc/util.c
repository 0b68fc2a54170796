/* util.c -- status strings and OpenMP thread control. */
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
