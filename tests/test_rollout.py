"""Returns and advantages (the learner's hdpg_gae, csrc/returns.c) against hand-computed
values (docs/algorithm.md, "The contract")."""
import numpy as np
import pytest

from hdpg import _learn


def compute_returns(r, v, term, trunc, tv, last, gamma, lam):
    """hdpg_gae on (T, K) arrays; V is float32 in the rollout buffer, so it is here."""
    r = np.ascontiguousarray(r, np.float64)
    T, K = r.shape
    return _learn.gae(r, np.ascontiguousarray(np.asarray(v).reshape(T, K), np.float32),
                      np.ascontiguousarray(term, bool), np.ascontiguousarray(trunc, bool),
                      np.ascontiguousarray(tv, np.float64), np.ascontiguousarray(last, np.float64),
                      gamma, lam)


def col(x, dtype=np.float64):
    return np.asarray(x, dtype).reshape(-1, 1)


def run(r, v, term, trunc, tv, last, gamma, lam):
    R, A = compute_returns(col(r), col(v), col(term, bool), col(trunc, bool), col(tv),
                           np.array([last], np.float64), gamma, lam)
    return R[:, 0], A[:, 0]


def test_batch_end_inside_episode_bootstraps_with_last_value():
    # γ = 0.9, r = 1 each step, V = 0, V(S_last) = 10: every R_t = 1 + 0.9·10 = 10.
    R, A = run([1, 1, 1], [0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0], 10.0, 0.9, 1.0)
    np.testing.assert_allclose(R, [10.0, 10.0, 10.0])
    np.testing.assert_allclose(A, R)


def test_termination_adds_nothing():
    # γ = 0.5; episode 1 = steps 0-1 terminates at 1, episode 2 = steps 2-3 runs into the
    # batch end with V(S_last) = 10.
    R, A = run([1, 1, 1, 1], [0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0],
               10.0, 0.5, 1.0)
    np.testing.assert_allclose(R, [1.5, 1.0, 4.0, 6.0])


def test_truncation_bootstraps_with_the_final_observation_value():
    # Same, but step 1 is a time-limit truncation with V(final obs) = 4:
    # R_1 = 1 + 0.5·4 = 3, R_0 = 1 + 0.5·3 = 2.5; the next episode is unaffected.
    R, A = run([1, 1, 1, 1], [0, 0, 0, 0], [0, 0, 0, 0], [0, 1, 0, 0], [0, 4, 0, 0],
               10.0, 0.5, 1.0)
    np.testing.assert_allclose(R, [2.5, 3.0, 4.0, 6.0])


def test_advantage_is_return_minus_value_at_lambda_one():
    v = [0.5, -1.0, 2.0]
    R, A = run([1, 2, 3], v, [0, 0, 1], [0, 0, 0], [0, 0, 0], 99.0, 0.9, 1.0)
    # terminated at the last step: R_2 = 3, R_1 = 2 + 0.9·3 = 4.7, R_0 = 1 + 0.9·4.7 = 5.23
    np.testing.assert_allclose(R, [5.23, 4.7, 3.0])
    np.testing.assert_allclose(A, np.array([5.23, 4.7, 3.0]) - v)


def test_gae_by_hand():
    # V = 0, r = 1, V_last = 0, γ = λ = 0.5: δ = [1, 1], A_1 = 1, A_0 = 1 + 0.25·1.
    R, A = run([1, 1], [0, 0], [0, 0], [0, 0], [0, 0], 0.0, 0.5, 0.5)
    np.testing.assert_allclose(A, [1.25, 1.0])
    np.testing.assert_allclose(R, A)
    # V = [1, 2], r = 0, V_last = 4, γ = 0.5: δ_1 = 0.5·4 - 2 = 0, δ_0 = 0.5·2 - 1 = 0.
    R, A = run([0, 0], [1, 2], [0, 0], [0, 0], [0, 0], 4.0, 0.5, 0.5)
    np.testing.assert_allclose(A, [0.0, 0.0])
    np.testing.assert_allclose(R, [1.0, 2.0])


def test_gae_recursion_is_cut_at_episode_ends():
    # A truncation at step 0 with V(final) = 2: δ_0 = 1 + 0.5·2 - 0 = 2 and A_0 must not
    # include step 1's advantage.
    R, A = run([1, 5], [0, 0], [0, 0], [1, 0], [2, 0], 0.0, 0.5, 0.9)
    np.testing.assert_allclose(A, [2.0, 5.0])


def _reference(r, v, term, trunc, tv, last, gamma, lam):
    """An independent O(T²) reference: λ-return as the weighted sum of n-step returns
    inside each episode segment (λ = 1: the discounted return plus bootstrap)."""
    T = len(r)
    R = np.zeros(T)
    for t in range(T):
        # find the end of the segment
        end = t
        while end < T - 1 and not (term[end] or trunc[end]):
            end += 1
        if term[end]:
            boot = 0.0
        elif trunc[end]:
            boot = tv[end]
        else:
            boot = last
        next_v = [v[k + 1] if k < end else boot for k in range(t, end + 1)]
        # GAE: A_t = Σ_k (γλ)^(k-t) δ_k over the segment
        A = sum((gamma * lam) ** (k - t) * (r[k] + gamma * next_v[k - t] - v[k])
                for k in range(t, end + 1))
        R[t] = A + v[t]
    return R


@pytest.mark.parametrize("lam", [1.0, 0.95, 0.0])
def test_against_reference_random(lam):
    rng = np.random.default_rng(1)
    T = 60
    r = rng.standard_normal(T)
    v = rng.standard_normal(T).astype(np.float32).astype(np.float64)  # V is float32
    term = rng.random(T) < 0.08
    trunc = (rng.random(T) < 0.08) & ~term
    tv = rng.standard_normal(T) * trunc
    R, A = run(r, v, term, trunc, tv, 0.7, 0.97, lam)
    np.testing.assert_allclose(R, _reference(r, v, term, trunc, tv, 0.7, 0.97, lam), rtol=1e-10,
                               atol=1e-10)
    np.testing.assert_allclose(A, R - v, atol=1e-12)


def test_columns_are_independent_envs():
    # Two envs side by side = each alone.
    rng = np.random.default_rng(2)
    T = 30
    r = rng.standard_normal((T, 2))
    v = rng.standard_normal((T, 2))
    term = rng.random((T, 2)) < 0.1
    trunc = (rng.random((T, 2)) < 0.1) & ~term
    tv = rng.standard_normal((T, 2))
    last = np.array([0.3, -2.0])
    R, A = compute_returns(r, v, term, trunc, tv, last, 0.99, 0.95)
    for k in range(2):
        Rk, Ak = compute_returns(r[:, k:k + 1], v[:, k:k + 1], term[:, k:k + 1],
                                 trunc[:, k:k + 1], tv[:, k:k + 1], last[k:k + 1], 0.99, 0.95)
        np.testing.assert_array_equal(R[:, k], Rk[:, 0])
        np.testing.assert_array_equal(A[:, k], Ak[:, 0])
