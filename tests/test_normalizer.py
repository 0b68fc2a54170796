"""hdpg/normalizer.py: the running statistics."""
import numpy as np

from hdpg import kernels

kernels.set_num_threads(1)


def test_normalizer_matches_numpy():
    from hdpg.normalizer import RunningNormalizer
    rng = np.random.default_rng(0)
    data = rng.standard_normal((1000, 4)) * [1, 10, 0.1, 3] + [5, -2, 0, 1]
    nz = RunningNormalizer(4)
    for chunk in np.array_split(data, 7):
        nz.update(chunk)
    np.testing.assert_allclose(nz.mean, data.mean(0), rtol=1e-12)
    np.testing.assert_allclose(nz.var, data.var(0), rtol=1e-10)
    assert nz.count == 1000
