"""MFPT-Q learning from Gymnasium environments in an ordinary Python loop.

The agent never sees a model: it acts through `agent.act`, Gymnasium answers,
and `agent.observe` learns Q and its own model of the successors it has met
(`max_successors` slots per state-action pair). Its greedy policy is evaluated
by returns of greedy rollouts in the environment. The script counts the
episodes each learner needs until the mean greedy return reaches a threshold,
for MFPT-Q and for Q-learning with the same step size and exploration:

    python examples/gymnasium_loop.py                 # all three tasks, 3 seeds
    python examples/gymnasium_loop.py --env FrozenLake-v1 --seeds 5 --json out.json

Tasks: FrozenLake-v1 (4x4, slippery: success rate of the greedy policy), the
cliff walk (CliffWalking-v1, or -v0 on older Gymnasium; episodes cut at 200
steps) and Taxi (Taxi-v4, or -v3). Every call to act / observe is jitted (the
first one compiles); states and actions are plain ints.
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import jax
import numpy as np

import mfpt_jax as mj

# task: (candidate ids, make kwargs, time limit, threshold on the mean greedy
#        return, evaluation episodes, target state (None: learned terminals),
#        max_successors, episodes between evaluations, episode budget)
TASKS = {
    "FrozenLake": (
        ("FrozenLake-v1",),
        {"is_slippery": True},
        100,
        0.70,
        500,
        15,
        4,
        100,
        10_000,
    ),
    "CliffWalking": (
        ("CliffWalking-v1", "CliffWalking-v0"),
        {},
        200,
        -13.0,
        1,
        47,
        1,
        10,
        3_000,
    ),
    "Taxi": (("Taxi-v4", "Taxi-v3"), {}, 200, 7.0, 200, None, 1, 25, 5_000),
}


def make(task):
    ids, kwargs, limit, *_ = TASKS[task]
    for env_id in ids:
        try:
            env = gym.make(env_id, **kwargs)
        except gym.error.Error:
            continue
        return gym.wrappers.TimeLimit(env.unwrapped, max_episode_steps=limit)
    raise RuntimeError(f"none of {ids} is registered in this Gymnasium")


def greedy_return(env, policy, episodes, rng):
    """Mean return of the greedy policy (numpy int [S]) over `episodes`."""
    total = 0.0
    for _ in range(episodes):
        s, _ = env.reset(seed=int(rng.integers(2**31)))
        done = False
        while not done:
            s, r, term, trunc, _ = env.step(int(policy[s]))
            total += r
            done = term or trunc
    return total / episodes


def run(
    task,
    algorithm,
    seed,
    *,
    episodes=None,
    plan_every=10,
    gamma=0.99,
    alpha=0.1,
    epsilon=0.3,
):
    """Trains one agent until its mean greedy return reaches the task's
    threshold. Returns a dict: episodes and steps to the threshold (None if
    not reached within the budget), the last evaluation, wall time."""
    _, _, _, threshold, n_eval, target, K, every, budget = TASKS[task]
    episodes = budget if episodes is None else episodes
    env, eval_env = make(task), make(task)
    S, A = int(env.observation_space.n), int(env.action_space.n)
    cfg = mj.AgentConfig(
        algorithm=algorithm, alpha=alpha, epsilon=epsilon, plan_every=plan_every
    )
    agent = mj.Agent(
        cfg, num_states=S, num_actions=A, target=target, gamma=gamma, max_successors=K
    )
    rng = np.random.default_rng(seed)
    keys = np.asarray(jax.random.split(jax.random.PRNGKey(seed), 2**16))  # uint32
    state = agent.init(keys[0])
    k, steps, reached, last = 1, 0, None, None
    t0 = time.perf_counter()
    for episode in range(1, episodes + 1):
        s, _ = env.reset(seed=int(rng.integers(2**31)))
        done = False
        while not done:
            a = int(agent.act(keys[k % len(keys)], state, s))
            s2, r, term, trunc, _ = env.step(a)
            state = agent.observe(keys[(k + 1) % len(keys)], state, s, a, r, s2, term)
            k, steps, s, done = k + 2, steps + 1, s2, term or trunc
        state = agent.end_trial(state)
        if episode % every == 0:
            policy = np.asarray(agent.greedy(state))
            last = greedy_return(eval_env, policy, n_eval, rng)
            if last >= threshold:
                reached = episode
                break
    return {
        "task": task,
        "env_id": env.spec.id if env.spec else task,
        "algorithm": algorithm,
        "seed": seed,
        "threshold": threshold,
        "episodes_to_threshold": reached,
        "episodes": episode,
        "steps": steps,
        "last_return": last,
        "plans": int(state.stats.plans),
        "overflow": bool(state.overflow),
        "wall_s": time.perf_counter() - t0,
        "agent": state,  # dropped from the JSON
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", choices=sorted(TASKS), action="append")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--plan-every", type=int, default=10)
    p.add_argument("--json", help="write the rows here")
    args = p.parse_args(argv)
    rows = []
    for task in args.env or list(TASKS):
        for alg in ("mfpt_q", "q_learning"):
            for seed in range(args.seeds):
                row = run(task, alg, seed, plan_every=args.plan_every)
                row.pop("agent")
                rows.append(row)
                print(
                    f"{task:13s} {alg:10s} seed {seed}: episodes to "
                    f"{row['threshold']:g}: {row['episodes_to_threshold']} "
                    f"({row['steps']} steps, last {row['last_return']:.3g}, "
                    f"{row['wall_s']:.0f} s)",
                    flush=True,
                )
    print("\nmedian episodes to the threshold (None: not reached within the budget)")
    for task in args.env or list(TASKS):
        for alg in ("mfpt_q", "q_learning"):
            eps = [
                r["episodes_to_threshold"]
                for r in rows
                if r["task"] == task and r["algorithm"] == alg
            ]
            ok = [e for e in eps if e is not None]
            med = float(np.median(ok)) if len(ok) == len(eps) else None
            print(f"  {task:13s} {alg:10s} {med}  (per seed: {eps})")
    if args.json:
        meta = {"jax": jax.__version__, "gymnasium": gym.__version__}
        with open(args.json, "w") as f:
            json.dump({"meta": meta, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
