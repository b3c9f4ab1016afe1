"""TabularMDP: dense round trips, backups, greedy policies, exact policy evaluation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import (
    oracle_policy_value,
    oracle_q,
    oracle_vi,
    random_dense_mdp,
)

import mfpt_jax as mj

S, A = 7, 3  # one shape for the whole module: one compile per function


@pytest.fixture(scope="module")
def model():
    rng = np.random.default_rng(0)
    return random_dense_mdp(rng, S, A, max_succ=3, n_terminal=2)


def test_from_dense_keeps_every_nonzero_and_to_dense_gives_p_and_r_back(model):
    P, R, terminal = model
    mdp = mj.TabularMDP.from_dense(P, R, terminal=terminal, gamma=0.9)
    assert mdp.next_state.shape == (S, A, 3)
    assert mdp.next_state.dtype == jnp.int32
    assert mdp.prob.dtype == jnp.float64
    P2, R2 = mdp.to_dense()
    np.testing.assert_allclose(P2, P, rtol=0, atol=1e-15)
    np.testing.assert_allclose(R2, R, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(mdp.terminal, terminal)
    assert float(mdp.gamma) == pytest.approx(0.9)


def test_from_dense_with_expected_rewards_broadcasts_them_over_successors(model):
    P, _, terminal = model
    Rsa = np.arange(S * A, dtype=float).reshape(S, A) - 5.0
    mdp = mj.TabularMDP.from_dense(P, Rsa, terminal=terminal, gamma=0.9)
    P2, R2 = mdp.to_dense()
    np.testing.assert_allclose(P2, P, atol=1e-15)
    np.testing.assert_allclose(R2, np.where(P > 0, Rsa[..., None], 0.0), atol=1e-15)
    # expected reward of each pair is R[s, a] again
    np.testing.assert_allclose(np.sum(mdp.prob * mdp.reward, -1), Rsa, atol=1e-14)


def test_to_dense_sums_duplicate_successors():
    # two slots point at the same state: the dense model adds their probabilities and
    # keeps the probability-weighted mean reward
    mdp = mj.TabularMDP.from_successors(
        next_state=np.array([[[1, 1, 0]], [[1, 1, 1]]]),
        prob=np.array([[[0.25, 0.5, 0.25]], [[1.0, 0.0, 0.0]]]),
        reward=np.array([[[4.0, 1.0, 3.0]], [[0.0, 0.0, 0.0]]]),
        terminal=np.array([False, True]),
        gamma=0.5,
    )
    P, R = mdp.to_dense()
    np.testing.assert_allclose(P[0, 0], [0.25, 0.75])
    np.testing.assert_allclose(R[0, 0], [3.0, (0.25 * 4 + 0.5 * 1) / 0.75])


def test_from_dense_keeps_float32_and_casts_on_request(model):
    P, R, terminal = model
    m32 = mj.TabularMDP.from_dense(P.astype(np.float32), R, terminal=terminal)
    assert m32.prob.dtype == jnp.float32 and m32.reward.dtype == jnp.float32
    m64 = mj.TabularMDP.from_dense(P, R, terminal=terminal, dtype=jnp.float32)
    assert m64.prob.dtype == jnp.float32 and m64.gamma.dtype == jnp.float32


def test_q_values_and_bellman_backup_match_numpy(model):
    P, R, terminal = model
    mdp = mj.TabularMDP.from_dense(P, R, terminal=terminal, gamma=0.9)
    V = np.random.default_rng(1).normal(size=S)
    Q = oracle_q(P, R, terminal, 0.9, V)
    np.testing.assert_allclose(mj.q_values(mdp, jnp.asarray(V)), Q, atol=1e-13)
    np.testing.assert_allclose(
        mj.bellman_backup(mdp, jnp.asarray(V)), Q.max(1), atol=1e-13
    )


def test_greedy_takes_the_argmax_and_breaks_ties_toward_the_lowest_action():
    # every action of state 0 leads to state 1; rewards tie for actions 1 and 2
    ns = np.array([[[1], [1], [1]], [[1], [1], [1]]])
    rew = np.array([[[0.0], [2.0], [2.0]], [[0.0], [0.0], [0.0]]])
    mdp = mj.TabularMDP.from_successors(
        ns, np.ones((2, 3, 1)), rew, terminal=np.array([False, True]), gamma=0.9
    )
    pol = mj.greedy(mdp, jnp.zeros(2))
    assert pol.dtype == jnp.int32
    assert pol.tolist() == [1, 0]


def test_policy_chain_selects_the_rows_of_the_policy(model):
    P, R, terminal = model
    mdp = mj.TabularMDP.from_dense(P, R, terminal=terminal, gamma=0.9)
    pol = np.array([0, 1, 2, 0, 1, 2, 0])
    nxt, prob, rew = mj.policy_chain(mdp, jnp.asarray(pol))
    dense = np.zeros((S, S))
    np.add.at(dense, (np.arange(S)[:, None], np.asarray(nxt)), np.asarray(prob))
    np.testing.assert_allclose(dense, P[np.arange(S), pol], atol=1e-15)
    np.testing.assert_allclose(
        np.sum(prob * rew, -1),
        np.einsum("st,st->s", P[np.arange(S), pol], R[np.arange(S), pol]),
        atol=1e-14,
    )


@pytest.mark.parametrize("method", ["dense", "jacobi"])
def test_policy_evaluation_matches_a_numpy_linear_solve(model, method):
    P, R, terminal = model
    mdp = mj.TabularMDP.from_dense(P, R, terminal=terminal, gamma=0.9)
    rng = np.random.default_rng(2)
    for _ in range(3):
        pol = rng.integers(0, A, size=S)
        v = mj.policy_evaluation(mdp, jnp.asarray(pol, jnp.int32), method=method)
        want = oracle_policy_value(P, R, terminal, 0.9, pol)
        np.testing.assert_allclose(v, want, rtol=1e-9, atol=1e-9)
        assert v[terminal].tolist() == [0.0] * terminal.sum()


def test_policy_evaluation_of_the_greedy_policy_of_v_star_is_v_star(model):
    P, R, terminal = model
    mdp = mj.TabularMDP.from_dense(P, R, terminal=terminal, gamma=0.9)
    vstar = oracle_vi(P, R, terminal, 0.9)
    pol = mj.greedy(mdp, jnp.asarray(vstar))
    np.testing.assert_allclose(mj.policy_evaluation(mdp, pol), vstar, atol=1e-10)


def test_undiscounted_evaluation_is_minus_inf_where_the_policy_never_terminates():
    # 0 -> 1 -> 2 (terminal), 3 loops forever paying -1, 4 -> {2, 3}
    P = np.zeros((5, 1, 5))
    P[0, 0, 1] = P[1, 0, 2] = P[2, 0, 2] = P[3, 0, 3] = 1.0
    P[4, 0, [2, 3]] = 0.5
    R = -np.ones((5, 1))
    mdp = mj.TabularMDP.from_dense(P, R, terminal=np.arange(5) == 2, gamma=1.0)
    pol = jnp.zeros(5, jnp.int32)
    for method in ("dense", "jacobi"):
        v = np.asarray(mj.policy_evaluation(mdp, pol, method=method))
        assert v.tolist() == [-2.0, -1.0, 0.0, -np.inf, -np.inf]


def test_policy_evaluation_vmaps_over_policies(model):
    P, R, terminal = model
    mdp = mj.TabularMDP.from_dense(P, R, terminal=terminal, gamma=0.9)
    pols = np.random.default_rng(3).integers(0, A, size=(4, S)).astype(np.int32)
    got = jax.vmap(lambda p: mj.policy_evaluation(mdp, p))(jnp.asarray(pols))
    for p, g in zip(pols, got, strict=True):
        np.testing.assert_allclose(
            g, oracle_policy_value(P, R, terminal, 0.9, p), atol=1e-10
        )


# ----------------------------------------------------------------------------------
# gamma = 1: finite, +inf or -inf by the rewards that go on forever

LOOPS = 11  # one shape for the hand-made chains below


def loops_chain():
    """Hand-made chain (one action) and its values at gamma = 1, worked out by hand.

    0: zero-reward self-loop (never ends)      -> 0
    1: self-loop paying -1                     -> -inf
    2: self-loop paying +1                     -> +inf
    3: pays 3, then 0 or the terminal 4        -> 3 (finite, then a zero loop)
    5: to 1 or 2 (mean reward per step 0)      -> -inf (a zero mean counts as -inf)
    6 <-> 7 paying +2 and -1 (mean +1/2)       -> +inf
    8 <-> 9 paying +1 and -1 (mean 0)          -> -inf
    10: to 2 or the terminal                   -> +inf
    """
    S = LOOPS
    P = np.zeros((S, 1, S))
    R = np.zeros((S, 1))
    P[0, 0, 0] = P[1, 0, 1] = P[2, 0, 2] = P[4, 0, 4] = 1.0
    R[1], R[2] = -1.0, 1.0
    P[3, 0, [0, 4]] = 0.5
    R[3] = 3.0
    P[5, 0, [1, 2]] = 0.5
    P[6, 0, 7] = P[7, 0, 6] = P[8, 0, 9] = P[9, 0, 8] = 1.0
    R[6], R[7], R[8], R[9] = 2.0, -1.0, 1.0, -1.0
    P[10, 0, [2, 4]] = 0.5
    inf = np.inf
    want = [0.0, -inf, inf, 3.0, 0.0, -inf, inf, inf, -inf, -inf, inf]
    return P, R, np.arange(S) == 4, want


@pytest.mark.parametrize("method", ["dense", "jacobi"])
def test_undiscounted_evaluation_is_zero_on_zero_loops_and_signed_inf_elsewhere(method):
    P, R, terminal, want = loops_chain()
    mdp = mj.TabularMDP.from_dense(P, R, terminal=terminal, gamma=1.0)
    v = mj.policy_evaluation(mdp, jnp.zeros(LOOPS, jnp.int32), method=method)
    assert np.asarray(v).tolist() == want


def oracle_undiscounted(Pc, b, terminal):
    """V at gamma = 1 from the chain's recurrent classes (SciPy strongly connected
    components), their stationary distributions and absorption probabilities,
    with the rule of `policy_evaluation`: finite where every class the state can
    enter pays 0; else the sign of the rewards of those classes if they have one
    sign, else the sign of the mean reward per step (0 counting as -inf).

    Returns (V [S], bool [S] where the mean reward per step decided)."""
    from scipy.sparse.csgraph import connected_components

    S = len(b)
    Pc = Pc.copy()
    Pc[terminal] = 0.0
    Pc[terminal, np.flatnonzero(terminal)] = 1.0
    b = np.where(terminal, 0.0, b)
    n, label = connected_components(Pc > 0, directed=True, connection="strong")
    closed = [c for c in range(n) if np.all(label[np.nonzero(Pc[label == c])[1]] == c)]
    trans = ~np.isin(label, closed)
    H = np.zeros((S, len(closed)))  # absorption probabilities into each class
    gains, signs = [], []
    for j, c in enumerate(closed):
        m = label == c
        k = m.sum()
        # stationary distribution of the class: pi (P - I) = 0, sum pi = 1
        M = np.vstack([(Pc[np.ix_(m, m)] - np.eye(k)).T, np.ones(k)])
        pi = np.linalg.lstsq(M, np.r_[np.zeros(k), 1.0], rcond=None)[0]
        gains.append(pi @ b[m])
        signs.append({int(np.sign(x)) for x in b[m] if x != 0})
        H[m, j] = 1.0
        if trans.any():
            A = np.eye(trans.sum()) - Pc[np.ix_(trans, trans)]
            H[trans, j] = np.linalg.solve(A, Pc[np.ix_(trans, m)].sum(1))
    V = np.zeros(S)
    mixed = np.zeros(S, bool)
    if trans.any():
        A = np.eye(trans.sum()) - Pc[np.ix_(trans, trans)]
        V[trans] = np.linalg.solve(A, b[trans])  # used only where all classes pay 0
    for s in range(S):
        enter = [j for j in range(len(closed)) if H[s, j] > 1e-12 and signs[j]]
        if not enter:
            continue
        sgn = set().union(*(signs[j] for j in enter))
        if len(sgn) == 1:
            V[s] = sgn.pop() * np.inf
        else:
            mixed[s] = True
            g = sum(H[s, j] * gains[j] for j in enter)
            V[s] = np.inf if g > 1e-9 else -np.inf
    return V, mixed


@pytest.mark.parametrize("method", ["dense", "jacobi"])
def test_undiscounted_evaluation_of_random_chains_matches_a_recurrent_class_oracle(
    method,
):
    S, K = 9, 3
    rng = np.random.default_rng(5)
    checked = {"finite": 0, "+inf": 0, "-inf": 0, "by the mean": 0}
    for _ in range(40):
        nxt = rng.integers(0, S, size=(S, 1, K))
        w = rng.uniform(0.5, 1.0, size=(S, 1, K)) * (rng.random((S, 1, K)) < 0.7)
        w[:, :, 0] += 0.5  # at least one successor
        prob = w / w.sum(-1, keepdims=True)
        rew = rng.choice([0.0, 0.0, 0.0, 1.0, -1.0, 2.5, -2.5], size=(S, 1))
        terminal = rng.random(S) < 0.2
        mdp = mj.TabularMDP.from_successors(nxt, prob, rew, terminal, gamma=1.0)
        Pc = np.zeros((S, S))
        np.add.at(Pc, (np.arange(S)[:, None], nxt[:, 0]), prob[:, 0])
        want, mixed = oracle_undiscounted(Pc, rew[:, 0], terminal)
        v = np.asarray(
            mj.policy_evaluation(mdp, jnp.zeros(S, jnp.int32), method=method)
        )
        np.testing.assert_allclose(v, want, rtol=1e-9, atol=1e-9)
        assert not np.isnan(v).any()
        checked["finite"] += np.isfinite(want).sum()
        checked["+inf"] += np.isposinf(want).sum()
        checked["-inf"] += np.isneginf(want).sum()
        checked["by the mean"] += mixed.sum()
    assert min(checked.values()) >= 10, checked  # every kind of value was seen
