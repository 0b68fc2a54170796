"""Synthetic float models with the magnitudes of trained ones (for ``hdpg bench``,
bench/bench_embedded.py and the tests)."""
import numpy as np


def random_model(n=17, D=1500, m=6, seed=0, bandwidth=3.0):
    """A random float model that resembles a trained one.

    H ~ N(0, 1/bandwidth^2), B ~ U(0, 2 pi); C ~ N(0, (0.5/sqrt(D))^2) so that
    |mu| ~ 0.35 like a trained policy's mean in [-1, 1]; M ~ N(0, (100 sqrt(D))^2)
    so that V ~ N(0, 100^2) (returns of MuJoCo tasks); a normaliser with mean ~ N(0,1) and
    std ~ U(0.1, 3). Returns a dict of float32 arrays plus obs_inv_std (f64).
    """
    rng = np.random.default_rng(seed)
    var = rng.uniform(0.1, 3.0, n) ** 2
    return {
        "H": (rng.standard_normal((n, D)) / bandwidth).astype(np.float32),
        "B": rng.uniform(0, 2 * np.pi, D).astype(np.float32),
        "C": (rng.standard_normal((D, m)) * 0.5 / np.sqrt(D)).astype(np.float32),
        "M_re": (rng.standard_normal(D) * 100 * np.sqrt(D)).astype(np.float32),
        "M_im": (rng.standard_normal(D) * 100 * np.sqrt(D)).astype(np.float32),
        "obs_mean": rng.standard_normal(n),
        "obs_var": var,
        "obs_inv_std": 1.0 / np.sqrt(var + 1e-8),
    }
