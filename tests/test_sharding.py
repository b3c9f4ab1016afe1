"""Seeds split over several JAX devices (`train_batch(devices=...)`, sweeps).

The device count of a process is fixed when JAX starts, so the multi-device
checks run in a child process started with two host CPU devices
(`XLA_FLAGS=--xla_force_host_platform_device_count=2`).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import jax
import pytest

import mfpt_jax as mj
from mfpt_jax import agents

# every test here shares a second Python process with two CPU devices
pytestmark = pytest.mark.slow

_CHILD = textwrap.dedent(
    """
    import json, os, tempfile
    import jax, numpy as np
    import mfpt_jax as mj
    from mfpt_jax import agents, experiments as ex

    assert jax.device_count() == 2, jax.devices()
    env = mj.GridWorld.random((6, 6), 0.2, seed=0)
    mdp = env.to_mdp()
    out = {"devices": jax.device_count()}
    for alg in ("q_learning", "mfpt_dyna"):
        cfg = agents.AgentConfig(algorithm=alg)
        kw = dict(target=env.goal, max_iterations=40_000, eval_every=500)
        for B in (3, 4):  # odd: padded to the device count; even: split evenly
            keys = jax.random.split(jax.random.key(B), B)
            res = agents.train_batch(keys, mdp, cfg, **kw)
            one = [agents.train(k, mdp, cfg, **kw) for k in keys]
            out[f"{alg}_{B}_same"] = all(
                np.array_equal(np.asarray(res.q[i]), np.asarray(r.q))
                and int(res.iterations_to_optimal[i]) == int(r.iterations_to_optimal)
                for i, r in enumerate(one)
            )
            out[f"{alg}_{B}_shape"] = list(res.q.shape)
            if B == 4:
                out[f"{alg}_4_devices"] = len(res.q.sharding.device_set)
            local = agents.train_batch(keys, mdp, cfg, devices=jax.devices()[:1], **kw)
            out[f"{alg}_{B}_one_device_same"] = bool(
                np.array_equal(np.asarray(local.q), np.asarray(res.q))
            )
    # The progress bar over both devices: the padding seed reports nothing.
    import tqdm

    class Bar:
        made = []

        def __init__(self, total=None, **kw):
            self.total, self.n, self.points = total, 0, []
            Bar.made.append(self)

        def set_postfix(self, refresh=True, **kw):
            self.points.append(kw["iterations"])

        def update(self, n):
            self.n += n

        def close(self):
            pass

    tqdm.tqdm = Bar
    keys = jax.random.split(jax.random.key(3), 3)
    kw = dict(target=env.goal, max_iterations=2000, eval_every=500)
    cfg = agents.AgentConfig(algorithm="q_learning")
    plain = agents.train_batch(keys, mdp, cfg, **kw)
    shown = agents.train_batch(keys, mdp, cfg, progress=True, **kw)
    out["progress_same"] = all(
        np.array_equal(np.asarray(a), np.asarray(b))
        for a, b in zip(jax.tree_util.tree_leaves(plain),
                        jax.tree_util.tree_leaves(shown))
    )
    stops = [int(i) if c else 2000
             for i, c in zip(plain.iterations_to_optimal, plain.converged)]
    want = sum(1 + -(-s // 500) for s in stops)  # 0, then one per chunk of 500
    out["progress_points"] = [len(Bar.made[0].points), want]
    out["progress_bar"] = [Bar.made[0].total, Bar.made[0].n]
    out["time_train"] = agents.time_train(
        jax.random.split(jax.random.key(0), 3), mdp, agents.AgentConfig(),
        iterations=1000, target=env.goal, repeats=1,
    )
    with tempfile.TemporaryDirectory() as d:
        cells = ex.grid(["mfpt_q"], [ex.random_grid((6, 6))], seeds=range(3),
                        max_iterations=40_000, eval_every=500, timing_repeats=0)
        rows = ex.run_sweep(cells, os.path.join(d, "r.jsonl"), progress=False)
    out["sweep"] = sorted((r["seed"], r["iterations_to_optimal"]) for r in rows)
    genv, gmdp = ex.make_mdp(ex.random_grid((6, 6)))
    ref = agents.train_batch(
        jax.numpy.stack([jax.random.PRNGKey(s) for s in range(3)]), gmdp,
        agents.AgentConfig(algorithm="mfpt_q"), start=genv.start, target=genv.goal,
        max_iterations=40_000, eval_every=500, devices=jax.devices()[:1],
    )
    out["sweep_ref"] = [int(i) for i in ref.iterations_to_optimal]
    print(json.dumps(out))
    """
)


@pytest.fixture(scope="module")
def two_devices():
    env = dict(os.environ)
    env["XLA_FLAGS"] = (
        env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2"
    ).strip()
    env["JAX_PLATFORMS"] = "cpu"
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("alg", ["q_learning", "mfpt_dyna"])
@pytest.mark.parametrize("B", [3, 4])
def test_seeds_split_over_two_devices_equal_single_runs_bitwise(two_devices, alg, B):
    assert two_devices["devices"] == 2
    assert two_devices[f"{alg}_{B}_same"]
    assert two_devices[f"{alg}_{B}_one_device_same"]
    assert two_devices[f"{alg}_{B}_shape"][0] == B  # padding dropped


@pytest.mark.parametrize("alg", ["q_learning", "mfpt_dyna"])
def test_an_even_batch_lives_on_both_devices(two_devices, alg):
    assert two_devices[f"{alg}_4_devices"] == 2


def test_the_progress_bar_counts_each_seed_once_over_two_devices(two_devices):
    assert two_devices["progress_same"]
    got, want = two_devices["progress_points"]
    assert got == want
    assert two_devices["progress_bar"] == [3 * 2000, 3 * 2000]


def test_sweeps_and_timing_run_on_two_devices(two_devices):
    assert two_devices["time_train"] > 0
    assert [s for s, _ in two_devices["sweep"]] == [0, 1, 2]
    # The same cell on one device gives the same iterations.
    assert [it for _, it in two_devices["sweep"]] == two_devices["sweep_ref"]


@pytest.mark.parametrize(
    "devices, err",
    [
        ([], TypeError),
        (["cpu"], TypeError),
        (3, TypeError),
    ],
)
def test_bad_devices_are_refused_by_name(devices, err):
    env = mj.GridWorld.random((4, 4), 0.0, seed=0)
    with pytest.raises(err, match="devices"):
        agents.train_batch(
            jax.random.split(jax.random.key(0), 2),
            env.to_mdp(),
            agents.AgentConfig(),
            target=env.goal,
            devices=devices,
        )


def test_bad_key_batches_are_refused_by_name():
    env = mj.GridWorld.random((4, 4), 0.0, seed=0)
    with pytest.raises(ValueError, match="keys"):
        agents.train_batch(
            jax.random.key(0), env.to_mdp(), agents.AgentConfig(), target=env.goal
        )
