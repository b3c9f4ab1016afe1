"""What `mfpt-jax` writes besides its results file: the summary table, the standard
figures of a results file, and the demo's maps of one learned policy."""

from __future__ import annotations

import os

from mfpt_jax._cliargs import ALGORITHMS
from mfpt_jax.experiments import tables


def format_table(summary, by=("algorithm",)) -> str:
    """Plain-text table of medians [95 % interval] per group."""
    return tables.text(summary, by)


def write_text(path, text):
    with open(path, "w", newline="") as f:
        f.write(text)


def plots(rows, out, title=""):
    """Writes the standard figures of a results file; returns their paths."""
    from mfpt_jax import experiments as ex
    from mfpt_jax import plotting as pl

    paths = []
    summary = ex.summarize(rows)
    sizes = sorted({s["num_states"] for s in summary})
    if len(sizes) > 1:
        paths.append(
            pl.save(
                pl.scaling_panels(summary, suptitle=title),
                os.path.join(out, "scaling.png"),
            )
        )
    largest = [s for s in summary if s["num_states"] == sizes[-1]]
    order = {a: i for i, a in enumerate(ALGORITHMS)}
    largest.sort(key=lambda s: order.get(s["algorithm"], 99))
    for metric, name in (
        ("iterations_to_optimal", "iterations.png"),
        ("trials", "trials.png"),
        ("compute_time_s", "compute.png"),
    ):
        if all(s.get(metric) == s.get(metric) for s in largest):  # no NaN
            paths.append(
                pl.save(
                    pl.bars(largest, metric, title=f"{title} ({sizes[-1]} states)"),
                    os.path.join(out, name),
                )
            )
    big = [r for r in rows if r["num_states"] == sizes[-1]]
    paths.append(pl.save(pl.curves(big), os.path.join(out, "curves.png")))
    return paths


def demo_maps(env, spec, rows, out):
    """Landscape and policy of one MFPT-Q agent after training."""
    import jax
    import numpy as np

    import mfpt_jax as mj
    from mfpt_jax import agents
    from mfpt_jax import experiments as ex
    from mfpt_jax import plotting as pl

    mdp = env.to_mdp(gamma=spec["gamma"])
    r = next((r for r in rows if r["algorithm"] == "mfpt_q"), rows[0])
    cfg = agents.AgentConfig(algorithm=r["algorithm"], **r["agent"])
    res = agents.train(
        jax.random.PRNGKey(r["seed"]),
        mdp,
        cfg,
        start=env.start,
        target=env.goal,
        max_iterations=max(r["iterations_to_optimal"], 1),
        eval_every=None,
    )
    policy = np.asarray(jax.numpy.argmax(res.q, axis=-1))
    mu = np.asarray(mj.mfpt(mdp, policy, env.goal))
    path = ex.rollout(mdp, policy, env.start, seed=0, max_steps=10 * env.num_states)
    return [
        pl.save(
            pl.landscape(
                env,
                mu,
                title=f"MFPT of the learned greedy policy "
                f"({pl.NAMES.get(r['algorithm'])}, seed {r['seed']})",
            ),
            os.path.join(out, "landscape.png"),
        ),
        pl.save(
            pl.policy_arrows(
                env, policy, path, title="greedy policy and a sampled trajectory"
            ),
            os.path.join(out, "policy.png"),
        ),
    ]
