"""Dense models in and out: to_dense with the terminal mask and dtype, pymdptoolbox's
(P [A, S, S], R [S, A]) form, and from_dense(layout="ASS")."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mfpt_jax as mj


def _hand_mdp(dtype=jnp.float64):
    """Three states, two actions, state 2 terminal, written out by hand.

    The terminal state's stored rows move away with reward 5: the library never
    backs them up, so pymdptoolbox must see an absorbing, rewardless state.
    """
    next_state = np.array(
        [
            [[0, 1], [1, 2]],  # s0: a0 stays or moves to s1; a1 to s1 or s2
            [[2, 0], [1, 1]],  # s1: a0 to s2 or back to s0; a1 stays (two slots)
            [[0, 0], [1, 1]],  # s2 (terminal): rows the library ignores
        ]
    )
    prob = np.array(
        [[[0.5, 0.5], [0.75, 0.25]], [[0.9, 0.1], [0.5, 0.5]], [[1, 0], [1, 0]]]
    )
    reward = np.array(
        [
            [[-1.0, -2.0], [-1.0, 10.0]],
            [[10.0, -1.0], [-3.0, -5.0]],
            [[5.0, 5.0], [5.0, 5.0]],
        ]
    )
    terminal = np.array([False, False, True])
    mdp = mj.TabularMDP.from_successors(
        next_state, prob, reward, terminal, gamma=0.9, dtype=dtype
    )
    # the same model written densely by hand: P[a, s, s'], R[s, a]
    P = np.zeros((2, 3, 3))
    P[0, 0] = [0.5, 0.5, 0.0]
    P[1, 0] = [0.0, 0.75, 0.25]
    P[0, 1] = [0.1, 0.0, 0.9]
    P[1, 1] = [0.0, 1.0, 0.0]
    P[:, 2] = [0.0, 0.0, 1.0]  # terminal: absorbing
    R = np.array(
        [
            [0.5 * -1 + 0.5 * -2, 0.75 * -1 + 0.25 * 10],
            [0.9 * 10 + 0.1 * -1, 0.5 * -3 + 0.5 * -5],
            [0.0, 0.0],  # terminal: no reward
        ]
    )
    return mdp, P, R, terminal


def _numpy_vi(P, R, gamma, tol=1e-13):
    """Plain value iteration on the toolbox form: V = max_a R[:, a] + gamma P[a] V."""
    V = np.zeros(P.shape[1])
    for _ in range(100_000):
        Q = R + gamma * np.einsum("ast,t->sa", P, V)
        new = Q.max(1)
        if np.max(np.abs(new - V)) <= tol:
            return new, Q.argmax(1)
        V = new
    raise RuntimeError("no convergence")


def test_to_mdptoolbox_gives_the_hand_written_absorbing_form():
    mdp, P, R, _ = _hand_mdp()
    P2, R2 = mj.to_mdptoolbox(mdp)
    assert P2.shape == (2, 3, 3) and R2.shape == (3, 2)
    assert P2.dtype == np.float64 and R2.dtype == np.float64
    np.testing.assert_allclose(P2, P, rtol=0, atol=1e-15)
    np.testing.assert_allclose(R2, R, rtol=0, atol=1e-14)


def test_to_mdptoolbox_rows_sum_to_one_for_a_float32_model():
    mdp, P, _, _ = _hand_mdp(jnp.float32)
    P2, _ = mj.to_mdptoolbox(mdp)
    assert np.max(np.abs(P2.sum(-1) - 1)) <= 4 * np.finfo(np.float64).eps
    np.testing.assert_allclose(P2, P, atol=1e-7)


def test_values_of_the_toolbox_form_match_the_library_solver():
    rng = np.random.default_rng(3)
    S, A = 7, 3
    Pd = rng.dirichlet(np.ones(S) * 0.3, size=(S, A))
    Rd = rng.normal(size=(S, A, S))
    terminal = np.zeros(S, bool)
    terminal[[2, 5]] = True
    mdp = mj.TabularMDP.from_dense(Pd, Rd, terminal=terminal, gamma=0.9)
    P, R = mj.to_mdptoolbox(mdp)
    V, policy = _numpy_vi(P, R, 0.9)
    sol = mj.value_iteration(mdp, tol=1e-12)
    np.testing.assert_allclose(np.asarray(sol.values), V, atol=1e-9)
    np.testing.assert_array_equal(V[terminal], 0.0)
    live = ~terminal
    np.testing.assert_array_equal(np.asarray(sol.policy)[live], policy[live])


def test_from_dense_reads_the_toolbox_layout_back_to_the_same_model():
    mdp, P, R, terminal = _hand_mdp()
    back = mj.TabularMDP.from_dense(P, R, terminal=terminal, gamma=0.9, layout="ASS")
    assert back.num_states == 3 and back.num_actions == 2
    v = np.array([1.0, -2.0, 0.0])
    np.testing.assert_allclose(
        np.asarray(mj.q_values(back, v)), np.asarray(mj.q_values(mdp, v)), atol=1e-14
    )
    # a 3D reward in the same layout: R[a, s, s'] (rewards of each transition)
    R3 = np.broadcast_to(np.array([[1.0, 2.0, 3.0]]), (2, 3, 3))
    m3 = mj.TabularMDP.from_dense(P, R3, terminal=terminal, layout="ASS")
    q = np.asarray(mj.q_values(m3, np.zeros(3)))
    np.testing.assert_allclose(q[:2], np.einsum("ast,t->sa", P, [1.0, 2.0, 3.0])[:2])


def test_from_dense_rejects_an_unknown_layout_or_a_shape_that_does_not_fit():
    P = np.ones((2, 3, 3)) / 3  # [A=2, S=3, S=3]
    with pytest.raises(ValueError, match="layout must be one of"):
        mj.TabularMDP.from_dense(P, np.zeros((3, 2)), layout="SSA")
    with pytest.raises(ValueError, match=r"P must have shape \[S, A, S\]"):
        mj.TabularMDP.from_dense(P, np.zeros((3, 2)))
    with pytest.raises(ValueError, match=r"P must have shape \[A, S, S\]"):
        mj.TabularMDP.from_dense(np.ones((3, 2, 3)) / 3, np.zeros((3, 2)), layout="ASS")
    with pytest.raises(ValueError, match=r"R must have shape \[S, A\] or \[A, S, S\]"):
        mj.TabularMDP.from_dense(P, np.zeros((3, 2, 3)), layout="ASS")


def test_to_dense_keeps_the_terminal_mask_and_gives_float64_on_request():
    mdp32, P, R, terminal = _hand_mdp(jnp.float32)
    Pd, Rd, term = mdp32.to_dense(jnp.float64, with_terminal=True)
    assert Pd.dtype == jnp.float64 and Rd.dtype == jnp.float64
    np.testing.assert_array_equal(np.asarray(term), terminal)
    # non-terminal rows equal the hand-written P (as [S, A, S]); widened exactly
    np.testing.assert_array_equal(
        np.asarray(Pd)[:2], np.asarray(P.transpose(1, 0, 2), np.float32)[:2]
    )
    # the default keeps the two-array form and the model's dtype
    P2, R2 = mdp32.to_dense()
    assert P2.dtype == jnp.float32 and R2.dtype == jnp.float32
    # the round trip through the mask rebuilds the same model
    back = mj.TabularMDP.from_dense(*mdp32.to_dense(with_terminal=True), gamma=0.9)
    np.testing.assert_array_equal(np.asarray(back.terminal), terminal)
    v = np.array([0.5, 1.5, 0.0], np.float32)
    np.testing.assert_allclose(
        np.asarray(mj.q_values(back, v)), np.asarray(mj.q_values(mdp32, v)), rtol=1e-6
    )


def test_to_dense_refuses_float64_under_32_bit_jax_and_non_float_dtypes():
    mdp, *_ = _hand_mdp(jnp.float32)
    with pytest.raises(TypeError, match="dtype must be a float dtype"):
        mdp.to_dense(jnp.int32)
    jax.config.update("jax_enable_x64", False)
    try:
        with pytest.raises(ValueError, match="float64 needs 64-bit JAX"):
            mdp.to_dense(np.float64)
    finally:
        jax.config.update("jax_enable_x64", True)


def test_pymdptoolbox_value_iteration_agrees_where_it_is_installed():
    toolbox = pytest.importorskip("mdptoolbox.mdp")
    rng = np.random.default_rng(5)
    S, A = 12, 4
    Pd = rng.dirichlet(np.ones(S) * 0.2, size=(S, A))
    Rd = rng.normal(size=(S, A))
    terminal = np.arange(S) == 0
    mdp = mj.TabularMDP.from_dense(Pd, Rd, terminal=terminal, gamma=0.9)
    P, R = mj.to_mdptoolbox(mdp)
    vi = toolbox.ValueIteration(P, R, 0.9, epsilon=1e-10, max_iter=100_000)
    vi.run()
    sol = mj.value_iteration(mdp, tol=1e-12)
    # the toolbox stops at an epsilon-optimal V (span criterion): close, not equal
    np.testing.assert_allclose(np.asarray(sol.values), np.array(vi.V), atol=1e-8)
    np.testing.assert_array_equal(np.asarray(sol.policy)[1:], np.array(vi.policy)[1:])
