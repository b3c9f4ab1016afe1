"""A stand-in for `mj.train_batch`/`mj.time_train` returning real `TrainResult`s.

It makes results that are simple functions of (seed, number of states), so tests of
the sweep machinery know every value to expect without running a learner. An
optional per-call sleep makes a sweep slow enough to be killed mid-run, and an
optional log file records every call (one JSON line, appended) across processes.
"""

from __future__ import annotations

import json
import os
import time

import numpy as np

from mfpt_jax.agents import AgentConfig, TrainResult


def expected_iterations(seed: int, num_states: int) -> int:
    return 100 * num_states + 7 * seed


def make_fns(sleep: float = 0.0, calls: list | None = None, log=None):
    """(AgentConfig, train_batch, time_train) stand-ins.

    Args:
      sleep: seconds each train_batch call sleeps.
      calls: a list that gets (algorithm, S, seeds) per call.
      log: a file that gets {"pid", "algorithm", "S", "seeds"} per call, as the
        call starts.
    """

    def train_batch(keys, mdp, cfg, *, start, target, max_iterations, eval_every):
        keys = np.asarray(keys)
        seeds = keys[:, 1].astype(int)  # PRNGKey(s) == [0, s] for small s
        S, A = mdp.num_states, mdp.num_actions
        if log is not None:
            line = {"pid": os.getpid(), "algorithm": cfg.algorithm, "S": S}
            line["seeds"] = seeds.tolist()
            fd = os.open(log, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
            os.write(fd, (json.dumps(line) + "\n").encode())
            os.close(fd)
        time.sleep(sleep)
        B = len(seeds)
        n = np.array([expected_iterations(s, S) for s in seeds])
        E = 3
        if calls is not None:
            calls.append((cfg.algorithm, S, tuple(seeds)))
        fields = dict(
            q=np.zeros((B, S, A)),
            converged=n <= max_iterations,
            iterations_to_optimal=np.minimum(n, max_iterations),
            trials=n // 10,
            iterations=np.full(B, max_iterations),
            backups=np.zeros(B, int),
            plans=np.full(B, 3),
            curve_iterations=np.tile([eval_every, 2 * eval_every, -1], (B, 1)),
            curve_trials=np.tile([1, 2, -1], (B, 1)),
            curve_backups=np.zeros((B, E), int),
            curve_gap=np.tile([5.0, 0.0, np.inf], (B, 1)),
            curve_dq=np.zeros((B, E)),
            paper_iterations=np.full(B, -1),
            model=None,
        )
        # Fields added to TrainResult later are None here.
        return TrainResult(**{f: fields.get(f) for f in TrainResult._fields})

    def time_train(key, mdp, cfg, *, start, target, iterations, repeats):
        return 1e-6 * iterations

    return AgentConfig, train_batch, time_train
