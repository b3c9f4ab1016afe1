"""Every public solver inside `jit`, with arguments captured from outside and traced,
against NumPy oracles; checkify reports out-of-range traced policies and targets."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import (
    absorbing,
    chain_of,
    oracle_mfpt,
    oracle_policy_value,
    oracle_q,
    oracle_vi,
    random_dense_mdp,
)
from jax.experimental import checkify

import mfpt_jax as mj

GAMMA = 0.9
TOL = 1e-11


@pytest.fixture(scope="module")
def case():
    rng = np.random.default_rng(3)
    P, R, terminal = random_dense_mdp(rng, 7, 3, 3)
    mdp = mj.TabularMDP.from_dense(P, R, terminal, gamma=GAMMA)
    goal = int(np.flatnonzero(terminal)[0])
    pi = rng.integers(0, 3, size=7).astype(np.int32)
    v_star = oracle_vi(P, R, terminal, GAMMA)
    return dict(P=P, R=R, terminal=terminal, mdp=mdp, goal=goal, pi=pi, v_star=v_star)


def _mu(c):
    Pc = absorbing(chain_of(c["P"], c["pi"]), c["terminal"])
    return oracle_mfpt(Pc, c["terminal"])


# name -> (f(mdp, x) with x the one array argument, x of the case, oracle)
SOLVERS = {
    "value_iteration": (
        lambda m, v0: mj.value_iteration(m, TOL, v0=v0).values,
        lambda c: np.zeros(7),
        lambda c: c["v_star"],
    ),
    "gauss_seidel": (
        lambda m, order: mj.gauss_seidel(m, order, TOL).values,
        lambda c: np.arange(7, dtype=np.int32)[::-1].copy(),
        lambda c: c["v_star"],
    ),
    "prioritized_vi": (
        lambda m, v0: mj.prioritized_vi(m, TOL, v0=v0).values,
        lambda c: np.zeros(7),
        lambda c: c["v_star"],
    ),
    "mfpt_vi": (
        lambda m, v0: mj.mfpt_vi(m, jnp.asarray(m.terminal), TOL, v0=v0).values,
        lambda c: np.zeros(7),
        lambda c: c["v_star"],
    ),
    "mfpt": (
        lambda m, pi: mj.mfpt(m, pi, jnp.asarray(m.terminal)),
        lambda c: c["pi"],
        _mu,
    ),
    "mfpt_order": (
        lambda m, mu: mj.mfpt_order(mu),
        lambda c: _mu(c),
        lambda c: np.argsort(_mu(c), kind="stable"),
    ),
    "policy_evaluation": (
        lambda m, pi: mj.policy_evaluation(m, pi),
        lambda c: c["pi"],
        lambda c: oracle_policy_value(c["P"], c["R"], c["terminal"], GAMMA, c["pi"]),
    ),
    "q_values": (
        lambda m, v: mj.q_values(m, v),
        lambda c: c["v_star"],
        lambda c: oracle_q(c["P"], c["R"], c["terminal"], GAMMA, c["v_star"]),
    ),
    "greedy": (
        lambda m, v: mj.greedy(m, v),
        lambda c: c["v_star"],
        lambda c: oracle_q(c["P"], c["R"], c["terminal"], GAMMA, c["v_star"]).argmax(1),
    ),
}


@pytest.mark.parametrize("mode", ["captured", "traced"])
@pytest.mark.parametrize("name", sorted(SOLVERS))
def test_every_public_solver_runs_inside_jit_and_matches_its_oracle(case, name, mode):
    f, arg, oracle = SOLVERS[name]
    x = jnp.asarray(arg(case))
    mdp = case["mdp"]
    if mode == "captured":  # the model and the argument are constants of the trace
        got = jax.jit(lambda: f(mdp, x))()
    else:
        got = jax.jit(f)(mdp, x)
    want = oracle(case)
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-8, atol=1e-8)


def test_a_bad_policy_captured_inside_jit_is_still_a_value_error(case):
    bad = jnp.asarray(case["pi"]).at[2].set(5)
    with pytest.raises(ValueError, match=r"policy entries must lie in \[0, 3\)"):
        jax.jit(lambda: mj.mfpt(case["mdp"], bad, case["goal"]))()
    with pytest.raises(ValueError, match=r"policy entries must lie in \[0, 3\)"):
        jax.jit(lambda: mj.policy_evaluation(case["mdp"], bad))()


def test_a_traced_bad_policy_is_not_checked_without_checkify(case):
    bad = jnp.asarray(case["pi"]).at[2].set(5)
    out = jax.jit(lambda p: mj.mfpt(case["mdp"], p, case["goal"]))(bad)
    assert out.shape == (7,)  # unspecified values, but no error


@pytest.mark.parametrize("where", ["mfpt", "policy_evaluation"])
def test_checkify_reports_an_out_of_range_traced_action(case, where):
    mdp, goal = case["mdp"], case["goal"]
    if where == "mfpt":
        fn = lambda p: mj.mfpt(mdp, p, goal, checked=True)  # noqa: E731
    else:
        fn = lambda p: mj.policy_evaluation(mdp, p, checked=True)  # noqa: E731
    f = checkify.checkify(jax.jit(fn), errors=checkify.user_checks)
    err, out = f(jnp.asarray(case["pi"]))
    err.throw()  # a good policy passes
    want = _mu(case) if where == "mfpt" else None
    if want is not None:
        np.testing.assert_allclose(np.asarray(out), want, rtol=1e-8)
    err, _ = f(jnp.asarray(case["pi"]).at[4].set(-2))
    assert err.get() is not None and "got range [-2, " in err.get()
    with pytest.raises(checkify.JaxRuntimeError, match=r"must lie in \[0, 3\)"):
        err.throw()


def test_checkify_reports_a_traced_target_outside_the_states(case):
    f = checkify.checkify(
        jax.jit(
            lambda t: mj.mfpt(case["mdp"], jnp.asarray(case["pi"]), t, checked=True)
        )
    )
    err, _ = f(jnp.int32(case["goal"]))
    err.throw()
    err, _ = f(jnp.int32(7))
    with pytest.raises(checkify.JaxRuntimeError, match=r"state index in \[0, 7\)"):
        err.throw()
    g = checkify.checkify(
        jax.jit(
            lambda t: mj.mfpt(case["mdp"], jnp.asarray(case["pi"]), t, checked=True)
        )
    )
    err, _ = g(jnp.zeros(7, bool))
    with pytest.raises(checkify.JaxRuntimeError, match="at least one state"):
        err.throw()
