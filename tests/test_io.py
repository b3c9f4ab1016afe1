"""Saving and loading results and models: bitwise round trips, safe loading."""

from __future__ import annotations

import collections
import dataclasses
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mfpt_jax as mj
from mfpt_jax import io as mio

MAP = """
S..#
.#..
...G
"""


@pytest.fixture(scope="module")
def world():
    env = mj.GridWorld.from_ascii(MAP, slip=0.1)
    return env, env.to_mdp(gamma=0.95)


def _train(world, algorithm, batch=None):
    env, mdp = world
    kw = dict(start=env.start, target=env.goal, max_iterations=3000, eval_every=500)
    cfg = mj.AgentConfig(algorithm=algorithm)
    if batch is None:
        return mj.train(jax.random.key(1), mdp, cfg, **kw)
    keys = jax.random.split(jax.random.key(1), batch)
    return mj.train_batch(keys, mdp, cfg, **kw)


def _assert_bitwise(a, b):
    """Same type, same fields, every array identical in dtype, shape and bits."""
    assert type(a) is type(b)
    for field in a._fields:
        x, y = getattr(a, field), getattr(b, field)
        if x is None or y is None:
            assert x is None and y is None, field
        elif hasattr(x, "_fields"):
            _assert_bitwise(x, y)
        else:
            x, y = np.asarray(x), np.asarray(y)
            assert x.dtype == y.dtype and x.shape == y.shape, field
            assert x.tobytes() == y.tobytes(), field


@pytest.mark.parametrize("algorithm", ["q_learning", "mfpt_q"])
def test_a_train_result_round_trips_bitwise(world, algorithm, tmp_path):
    res = _train(world, algorithm)
    path = mj.save(tmp_path / "run.npz", res)
    back = mj.load(path)
    _assert_bitwise(res, back)
    assert (back.model is None) == (algorithm == "q_learning")
    assert isinstance(back.q, jax.Array)


def test_a_batch_of_results_round_trips_bitwise(world, tmp_path):
    res = _train(world, "dyna_q", batch=3)
    back = mj.load(mj.save(tmp_path / "batch.npz", res, compress=True))
    _assert_bitwise(res, back)
    assert back.q.shape[0] == 3 and back.model.counts.shape[0] == 3


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_a_tabular_mdp_round_trips_bitwise_and_solves_the_same(dtype, tmp_path):
    rng = np.random.default_rng(0)
    P = rng.dirichlet(np.ones(5), size=(5, 3))
    R = rng.normal(size=(5, 3, 5))
    mdp = mj.TabularMDP.from_dense(P, R, terminal=np.arange(5) == 4, dtype=dtype)
    back = mj.load(mj.save(tmp_path / "mdp.npz", mdp))
    _assert_bitwise(mdp, back)
    a, b = mj.value_iteration(mdp, tol=1e-6), mj.value_iteration(back, tol=1e-6)
    assert np.asarray(a.values).tobytes() == np.asarray(b.values).tobytes()


def test_the_metadata_records_schema_versions_and_config_as_json(world, tmp_path):
    res = _train(world, "q_learning")
    cfg = mj.AgentConfig(algorithm="q_learning")
    path = mj.save(tmp_path / "run.npz", res, config=cfg)
    meta = mio.read_metadata(path)
    assert meta["schema"] == "mfpt_jax.TrainResult"
    assert meta["schema_version"] == mio.SCHEMA_VERSION
    assert meta["library_version"] == mj.__version__
    assert meta["config"] == json.loads(json.dumps(dataclasses.asdict(cfg)))
    assert meta["fields"]["model"] is None
    # the metadata is plain JSON text inside the archive
    with np.load(path, allow_pickle=False) as z:
        assert z[mio.META_KEY].dtype.kind == "U"
        assert json.loads(str(z[mio.META_KEY]))["config"]["algorithm"] == "q_learning"


def test_save_keeps_the_given_file_name_and_leaves_no_temporary_files(world, tmp_path):
    env, mdp = world
    path = mj.save(tmp_path / "model.bin", mdp)
    assert path == str(tmp_path / "model.bin")
    assert sorted(os.listdir(tmp_path)) == ["model.bin"]
    _assert_bitwise(mdp, mj.load(path))


def test_save_rejects_other_objects_and_configs_that_are_not_json(world, tmp_path):
    env, mdp = world
    with pytest.raises(TypeError, match="TrainResult or a TabularMDP"):
        mj.save(tmp_path / "x.npz", {"q": np.zeros(3)})
    with pytest.raises(TypeError, match="config must be JSON"):
        mj.save(tmp_path / "x.npz", mdp, config={"f": lambda x: x})
    with pytest.raises(TypeError, match="config must be a mapping"):
        mj.save(tmp_path / "x.npz", mdp, config=[1, 2])
    assert not os.listdir(tmp_path)


def _rewrite_metadata(src, dst, **changes):
    with np.load(src, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays[mio.META_KEY]))
    meta.update(changes)
    arrays[mio.META_KEY] = np.array(json.dumps(meta))
    np.savez(dst, **arrays)
    return dst


def test_a_file_of_another_schema_or_version_is_refused_clearly(world, tmp_path):
    env, mdp = world
    good = mj.save(tmp_path / "good.npz", mdp)
    other = _rewrite_metadata(good, tmp_path / "other.npz", schema="someone.Else")
    with pytest.raises(ValueError, match="schema 'someone.Else'"):
        mj.load(other)
    newer = _rewrite_metadata(good, tmp_path / "newer.npz", schema_version=99)
    with pytest.raises(ValueError, match="version 99.*upgrade mfpt-jax"):
        mj.load(newer)
    with pytest.raises(ValueError, match="version 0"):
        mj.load(_rewrite_metadata(good, tmp_path / "old.npz", schema_version=0))


def test_files_that_are_not_archives_of_the_library_are_refused(tmp_path):
    np.savez(tmp_path / "plain.npz", q=np.zeros(3))
    with pytest.raises(ValueError, match="not an mfpt-jax archive"):
        mj.load(tmp_path / "plain.npz")
    (tmp_path / "text.npz").write_text("hello")
    with pytest.raises(ValueError, match="not an mfpt-jax .npz archive"):
        mj.load(tmp_path / "text.npz")
    np.save(tmp_path / "bare.npy", np.zeros(3))
    with pytest.raises(ValueError, match="bare array"):
        mj.load(tmp_path / "bare.npy")
    with pytest.raises(FileNotFoundError):
        mj.load(tmp_path / "missing.npz")


class _Trap:
    """Unpickling this would create a file: proof that code ran."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (open, (self.path, "w"))


def test_loading_never_unpickles_code_from_the_file(world, tmp_path):
    env, mdp = world
    good = mj.save(tmp_path / "good.npz", mdp)
    with np.load(good, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    marker = tmp_path / "code_ran"
    arrays["prob"] = np.array([_Trap(str(marker))], dtype=object)
    np.savez(tmp_path / "evil.npz", **arrays)  # numpy pickles the object array
    with pytest.raises(ValueError):
        mj.load(tmp_path / "evil.npz")
    assert not marker.exists()


def test_a_field_the_file_lacks_takes_the_current_default_or_is_refused(
    world, tmp_path, monkeypatch
):
    res = _train(world, "mfpt_q")
    path = mj.save(tmp_path / "run.npz", res)

    # a later TrainResult with one more field: a default fills it in
    Newer = collections.namedtuple(
        "TrainResult", [*res._fields, "plan_order"], defaults=("mfpt",)
    )
    monkeypatch.setitem(mio.SCHEMAS, "mfpt_jax.TrainResult", Newer)
    back = mj.load(path)
    assert type(back) is Newer and back.plan_order == "mfpt"
    np.testing.assert_array_equal(np.asarray(back.q), np.asarray(res.q))

    # without a default the file cannot be read, and the error says why
    Strict = collections.namedtuple("TrainResult", [*res._fields, "extra"])
    monkeypatch.setitem(mio.SCHEMAS, "mfpt_jax.TrainResult", Strict)
    with pytest.raises(ValueError, match="lacks field 'extra'"):
        mj.load(path)

    # a field the current type dropped is refused, not silently lost
    Fewer = collections.namedtuple("TrainResult", res._fields[1:])
    monkeypatch.setitem(mio.SCHEMAS, "mfpt_jax.TrainResult", Fewer)
    with pytest.raises(ValueError, match=r"fields \['q'\]"):
        mj.load(path)


def test_64_bit_arrays_need_64_bit_jax_or_as_numpy(tmp_path):
    mdp = mj.TabularMDP.from_dense(np.ones((2, 1, 2)) / 2, np.zeros((2, 1)))
    assert mdp.dtype == jnp.float64
    path = mj.save(tmp_path / "mdp64.npz", mdp)
    jax.config.update("jax_enable_x64", False)
    try:
        with pytest.raises(ValueError, match="enable 64-bit JAX"):
            mj.load(path)
        back = mj.load(path, as_numpy=True)
    finally:
        jax.config.update("jax_enable_x64", True)
    assert isinstance(back.prob, np.ndarray) and back.prob.dtype == np.float64
    assert back.prob.tobytes() == np.asarray(mdp.prob).tobytes()
