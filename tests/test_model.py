"""The learned model's functional pieces (`mfpt_jax.agents.init_model`, `observe`,
`canonical_slots`, `estimate`, `learned_mdp`) against plain NumPy counting of the
same simulated transitions."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

import mfpt_jax as mj
from mfpt_jax import agents


def _sample(mdp, n, seed):
    """n transitions (s, a, s2, r) drawn from the true model with NumPy."""
    rng = np.random.default_rng(seed)
    ns, pr, rw = (np.asarray(x) for x in (mdp.next_state, mdp.prob, mdp.reward))
    S, A, K = ns.shape
    out = []
    for _ in range(n):
        s, a = int(rng.integers(S)), int(rng.integers(A))
        k = int(rng.choice(K, p=pr[s, a]))
        out.append((s, a, int(ns[s, a, k]), float(rw[s, a, k])))
    return out


def test_counting_transitions_gives_the_empirical_model_and_untried_pairs_loop():
    env = mj.GridWorld.random((5, 5), obstacle_density=0.2, seed=3, slip=0.3)
    mdp = env.to_mdp()
    S, A, K = mdp.next_state.shape
    data = _sample(mdp, 300, seed=0)
    canon = np.asarray(agents.canonical_slots(mdp.next_state))
    ns = np.asarray(mdp.next_state)

    model = agents.init_model(mdp)
    observe = jax.jit(agents.observe)
    counts = np.zeros((S, A, K))
    rsum = np.zeros((S, A, K))
    for s, a, s2, r in data:
        k_first = int(np.flatnonzero(ns[s, a] == s2)[0])  # the first slot naming s2
        assert canon[s, a, k_first] == k_first
        model = observe(model, s, a, int(canon[s, a, k_first]), jnp.asarray(r))
        counts[s, a, k_first] += 1
        rsum[s, a, k_first] += r
    np.testing.assert_array_equal(np.asarray(model.counts), counts)
    np.testing.assert_allclose(np.asarray(model.reward_sum), rsum, rtol=1e-12)

    prob, reward, was_tried = (np.asarray(x) for x in agents.estimate(model))
    total = counts.sum(-1)
    np.testing.assert_array_equal(was_tried, total > 0)
    np.testing.assert_array_equal(np.asarray(agents.tried(model)), total > 0)
    seen = total > 0
    np.testing.assert_allclose(
        prob[seen], counts[seen] / total[seen][:, None], rtol=1e-12
    )
    hit = counts > 0
    np.testing.assert_allclose(reward[hit], rsum[hit] / counts[hit], rtol=1e-12)

    learned = agents.learned_mdp(model, mdp)
    lp, lns = np.asarray(learned.prob), np.asarray(learned.next_state)
    np.testing.assert_allclose(lp.sum(-1), 1.0, rtol=1e-12)
    untried = np.argwhere(~seen)
    assert untried.size  # 300 samples over 5x5x9 pairs leave some untried
    for s, a in untried:  # a self-loop with reward 0 in slot 0
        assert lns[s, a, 0] == s and lp[s, a, 0] == 1.0
        assert np.all(np.asarray(learned.reward)[s, a] == 0)
    np.testing.assert_array_equal(lns[seen], ns[seen])
