"""Sweep orders by hop level, found by breadth-first search back from the target.

The level of a state is its number of hops to the target along the *main*
successor of its greedy action (the most probable successor other than itself,
the intended move on a grid): in a deterministic chain exactly its MFPT, so
increasing level is increasing MFPT, with whole levels as bands. States whose
main-successor chain does not reach the target (an early greedy policy that
walks into a wall) follow, by their hop distance in the model's graph (any
action) from the states already found; states that cannot reach the target at
all come last. Under a goal-directed policy a state's main successor lies in
the level before it, so a level-ordered Gauss-Seidel sweep propagates values
along the policy's paths in one sweep.

The search runs over the queue of found states, `W` at a time, never over all S
states per level (a level-synchronous scan would cost S per level, i.e. as much
as value iteration; sorting is slow on XLA CPU: ~1 s for 10^6 keys). It reads
the predecessors from a table built once per model (`predecessors`): for every
successor slot m, the state whose slot m leads to t, in `depth` layers when
several do.

Equals::

    level[target] = 0; queue = [target]
    for ring in queue, level by level:        # phase 1: the greedy paths
        queue += {s unfound: main[s] in ring}
    for ring in (all found, then new rings):  # phase 2: any model edge
        queue += {s unfound: some successor of s in ring}
    queue += unfound states by index

The levels are then coloured for the sweep: bands are the classes
``level mod C`` (C static); with C >= the number of levels, the levels
themselves.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from mfpt_jax.solvers.backup import Backup
from mfpt_jax.solvers.banded import Bands, inverse

BIG = _BIG = 2**30  # the level of states not found


class Graph(NamedTuple):
    """Predecessors of a model's graph (every action), by successor slot."""

    table: jax.Array  # int32 [S + 1, R * M] states whose slot m leads to t, or -1
    seeds: jax.Array  # int32 [S] target states first (then S)
    n_seeds: jax.Array  # int32 []
    rest: jax.Array  # int32 [S] states that reach no target, then S
    n_found: jax.Array  # int32 [] states that reach a target (S - len(rest))


def slots(bk: Backup):
    """(succ int32 [M, S], edge bool [M, S]): every successor slot of every
    state, and whether it is an edge of the model's graph (positive probability
    under some action, from a non-terminal state, to another state)."""
    S = bk.live.shape[0]
    own = jnp.arange(S, dtype=jnp.int32)
    if bk.succ.ndim == 2:  # shared successors [K, S]
        succ = bk.succ
        p = bk.prob if bk.prob.ndim == 3 else bk.prob[..., None]  # [A, K, S | 1]
        pos = jnp.broadcast_to(jnp.any(p > 0, 0), succ.shape)
    else:  # [A, K, S]
        succ = bk.succ.reshape(-1, S)
        p = bk.prob if bk.prob.ndim == 3 else bk.prob[..., None]
        pos = jnp.broadcast_to(p > 0, bk.succ.shape).reshape(-1, S)
    succ = succ.astype(jnp.int32)
    return succ, pos & bk.live[None, :] & (succ != own[None, :])


@jax.jit
def slot_depth(bk: Backup) -> jax.Array:
    """The largest number of states whose same slot leads to one state: int []."""
    succ, edge = slots(bk)
    M, S = succ.shape
    rows = jnp.arange(M)[:, None]
    count = jnp.zeros((M, S + 1), jnp.int32).at[rows, jnp.where(edge, succ, S)].add(1)
    return jnp.max(count[:, :S], initial=0)


def predecessors(bk: Backup, depth: int) -> jax.Array:
    """int32 [S + 1, depth * M]: entry (t, r * M + m) is a state whose slot m
    leads to t (layer r: the largest index not in an earlier layer), or -1; row
    S is -1. State-major, so that a search gathers whole rows (a gather along
    the last axis of an [M, S] table made XLA CPU transpose it every time: O(S)
    per step). Edges beyond `depth` layers are left out (the order is then
    worse, never wrong)."""
    succ, edge = slots(bk)
    M, S = succ.shape
    rows = jnp.arange(M)[:, None]
    src = jnp.broadcast_to(jnp.arange(S, dtype=jnp.int32), (M, S))
    layers, left = [], edge
    for _ in range(int(depth)):
        t = jnp.where(left, succ, S)
        tab = jnp.full((M, S + 1), -1, jnp.int32).at[rows, t].max(src)
        left = left & (jnp.take_along_axis(tab, t, 1) != src)
        layers.append(tab.at[:, S].set(-1))
    return jnp.concatenate(layers).T


def main_successor(bk: Backup, policy: jax.Array):
    """The most probable successor of each state other than itself under
    `policy`, and the slot (of `slots(bk)`) it sits in.

    Returns:
      (main int32 [S + 1]: S where there is none, and at index S;
       slot int32 [S + 1]: -1 there).
    """
    S = bk.live.shape[0]
    own = jnp.arange(S, dtype=jnp.int32)
    A, K = bk.prob.shape[:2]
    if bk.prob.ndim == 2:  # shared [A, K]
        p = bk.prob[policy].T  # [K, S]
    else:  # [A, K, S]
        p = jnp.take_along_axis(bk.prob, policy[None, None, :], 0)[0]
    base: int | jax.Array
    if bk.succ.ndim == 2:  # shared successors [K, S]
        succ, base = bk.succ, 0
    else:  # [A, K, S]: the policy's K slots
        succ = jnp.take_along_axis(bk.succ, policy[None, None, :], 0)[0]
        base = policy * K
    score = jnp.where((p > 0) & (succ != own[None, :]), p, -1.0)
    k = jnp.argmax(score, 0).astype(jnp.int32)
    some = jnp.max(score, 0) > 0
    main = jnp.where(some, jnp.take_along_axis(succ, k[None, :], 0)[0], S)
    slot = jnp.where(some, base + k, -1)
    end = jnp.array([S], jnp.int32), jnp.array([-1], jnp.int32)
    return (
        jnp.concatenate([main.astype(jnp.int32), end[0]]),
        jnp.concatenate([slot.astype(jnp.int32), end[1]]),
    )


def ranks(mask: jax.Array) -> jax.Array:
    """Inclusive prefix count of a bool vector minus 1 (int32, same length),
    by triangular matrix products (XLA CPU's cumsum is slow: ~60 us for 10^4)."""
    n = mask.shape[0]
    b = 64
    if n <= b:
        tri = jnp.tril(jnp.ones((n, n), jnp.float32))
        return (tri @ mask.astype(jnp.float32)).astype(jnp.int32) - 1
    m = -(-n // b)
    x = jnp.pad(mask.astype(jnp.float32), (0, m * b - n)).reshape(m, b)
    within = x @ jnp.triu(jnp.ones((b, b), jnp.float32))  # inclusive in block
    tot = within[:, -1]
    before = _excl(tot)[:, None]
    return (within + before).reshape(-1)[:n].astype(jnp.int32) - 1


def _excl(tot):
    """Exclusive prefix sums of block totals (float, exact below 2^24)."""
    n = tot.shape[0]
    if n <= 64:
        return jnp.tril(jnp.ones((n, n), jnp.float32), -1) @ tot
    b = 64
    m = -(-n // b)
    x = jnp.pad(tot, (0, m * b - n)).reshape(m, b)
    within = x @ jnp.triu(jnp.ones((b, b), jnp.float32), 1)  # exclusive in block
    return (within + _excl(x.sum(1))[:, None]).reshape(-1)[:n]


def compact(mask: jax.Array):
    """(indices int32 [S] of the True entries in order, then S; their count)."""
    S = mask.shape[0]
    r = jnp.cumsum(mask.astype(jnp.int32)) - 1
    idx = (
        jnp.full(S, S, jnp.int32)
        .at[jnp.where(mask, r, S)]
        .set(jnp.arange(S, dtype=jnp.int32), mode="drop")
    )
    return idx, jnp.sum(mask).astype(jnp.int32)


class _Search(NamedTuple):
    queue: jax.Array  # int32 [S + W] found states in order, then S
    level: jax.Array  # int32 [S + 1] level of each state (_BIG unfound)
    claim: jax.Array  # int32 [S + 1] smallest candidate id that proposed s
    lo: jax.Array  # int32 [] start of the window being expanded
    end: jax.Array  # int32 [] end of the range being expanded
    tail: jax.Array  # int32 [] found so far
    lev: jax.Array  # int32 [] level given to states found now
    phase: jax.Array  # int32 [] 1: main successors; 2: any edge
    rstart: jax.Array  # int32 [S + 1] queue start of each level
    csum: jax.Array  # int32 [S + 1] states of earlier levels in the same colour
    ctot: jax.Array  # int32 [C + 1] states per colour (C: the unfound)


def search(
    table, main, seeds, n_seeds, *, window: int, colours: int, num_slots: int
) -> _Search:
    """Breadth-first search back from `seeds` (see the module docstring).

    Args:
      table: `predecessors(...)` [S + 1, R * M].
      main: `main_successor(...)` (main, slot), or None for the model's graph
        only.
      seeds: int32 [S] the target states first; n_seeds of them.
      window: static number of queue entries expanded at once.
      colours: static number of colours C of the bands.
      num_slots: static number of slots M per table layer.
    """
    S1, RM = table.shape
    S = S1 - 1
    W, C = int(window), int(colours)
    lane = jnp.arange(W, dtype=jnp.int32)
    ncand = RM * W
    gid = jnp.arange(ncand, dtype=jnp.int32)  # unique within a window: enough
    if main is not None:
        main, mslot = main
    # the slot m of each table column r * M + m
    slot_of = (jnp.arange(RM, dtype=jnp.int32) % int(num_slots))[None, :]

    def ring_start(c, start, size, lev, now):
        # bookkeeping of a new level (if `now`): its queue start and its colour's
        # running total; O(1) updates (a select over [S] per window would cost S)
        col = lev % C
        keep = lambda a, i, x: a.at[i].set(jnp.where(now, x, a[i]))  # noqa: E731
        rstart = keep(c.rstart, lev, start)
        csum = keep(c.csum, lev, c.ctot[col])
        return rstart, csum, keep(c.ctot, col, c.ctot[col] + size)

    def body(c: _Search):
        ids = lax.dynamic_slice_in_dim(c.queue, c.lo, W)
        t = jnp.where(lane < c.end - c.lo, ids, S)  # [W]
        cand = table[t]  # [W, R * M]: whole rows
        ok = cand >= 0
        cand = jnp.where(ok, cand, S)
        ok &= c.level[cand] == _BIG

        # phase 2 (any edge): several found states can propose one; the
        # smallest candidate id wins. Both phases are computed and selected
        # (O(W R M) each): a lax.cond carrying `claim` copied its S + 1 entries
        # twice per window (O(S) per step: ~3 s per search at 10^6 states).
        cf, okf = cand.reshape(-1), ok.reshape(-1)
        if main is None:
            edge = okf
        else:
            edge = okf & (c.phase == 2)
        claim = c.claim.at[jnp.where(edge, cf, S)].min(jnp.where(edge, gid, _BIG))
        win = (edge & (claim[cf] == gid)).reshape(W, RM)
        if main is not None:
            # phase 1 (the greedy paths): a child is proposed once, by its main
            # successor, via the slot it sits in (so no two windows' lanes name
            # the same state)
            tree = ok & (mslot[cand] == slot_of)
            win = jnp.where(c.phase == 1, tree, win)
        cand, win = cand.reshape(-1), win.reshape(-1)
        r = ranks(win)
        n_new = r[-1] + 1
        queue = c.queue.at[jnp.where(win, c.tail + r, S + W - 1)].set(cand)
        level = c.level.at[jnp.where(win, cand, S)].set(c.lev)
        tail = c.tail + n_new
        lo = c.lo + W
        done_range = lo >= c.end
        grew = tail > c.end
        # the range is done: a new level [end, tail) if anything was found, else
        # phase 2 over everything found (once), else stop
        to_phase2 = done_range & ~grew & (c.phase == 1) & (main is not None)
        new_level = done_range & grew
        c2 = c._replace(queue=queue, level=level, claim=claim, tail=tail)
        rs, cs, ct = ring_start(c2, c.end, tail - c.end, c.lev, new_level)
        return c2._replace(
            lo=jnp.where(new_level, c.end, jnp.where(to_phase2, 0, lo)),
            end=jnp.where(new_level | to_phase2, tail, c.end),
            lev=jnp.where(new_level, c.lev + 1, c.lev),
            phase=jnp.where(to_phase2, 2, c.phase),
            rstart=rs,
            csum=cs,
            ctot=ct,
        )

    queue = jnp.concatenate([seeds.astype(jnp.int32), jnp.full(W, S, jnp.int32)])
    is_seed = jnp.arange(S) < n_seeds
    level = jnp.full(S + 1, _BIG, jnp.int32).at[jnp.where(is_seed, seeds, S)].set(0)
    level = level.at[S].set(0)
    zero = jnp.array(0, jnp.int32)
    init = _Search(
        queue=queue,
        level=level,
        claim=jnp.full(S + 1, _BIG, jnp.int32),
        lo=zero,
        end=n_seeds.astype(jnp.int32),
        tail=n_seeds.astype(jnp.int32),
        lev=jnp.array(1, jnp.int32),
        phase=jnp.array(1 if main is not None else 2, jnp.int32),
        rstart=jnp.zeros(S + 1, jnp.int32),
        csum=jnp.zeros(S + 1, jnp.int32),
        ctot=jnp.zeros(C + 1, jnp.int32).at[0].set(n_seeds),
    )
    return lax.while_loop(lambda c: c.lo < c.end, body, init)


def graph(bk: Backup, target: jax.Array, depth: int) -> Graph:
    """The predecessor table and the targets; `rest` and `n_found` are filled by
    `level_bands`."""
    S = target.shape[0]
    seeds, n_seeds = compact(target)
    return Graph(
        predecessors(bk, depth), seeds, n_seeds, seeds, jnp.array(S, jnp.int32)
    )


def level_bands(
    g: Graph,
    main,
    *,
    window: int,
    colours: int,
    num_windows: int,
    search_window: int,
    num_slots: int,
):
    """Bands of the hop-level order under the main successors `main`: colour
    classes ``level mod C`` in order, each cut into windows of at most `window`
    states; the states that reach no target last.

    Args:
      g: `graph(...)`; its unreachable states are (re)found here.
      main: `main_successor(...)`.
      window, colours: static W and C.
      num_windows: static length of the window list (>= S / W + C + 2).
      search_window, num_slots: static arguments of `search`.

    Returns:
      (bands, level int32 [S + 1] (_BIG where unreachable), g).
    """
    S = g.rest.shape[0]
    W, C = int(window), int(colours)
    s = search(
        g.table,
        main,
        g.seeds,
        g.n_seeds,
        window=search_window,
        colours=C,
        num_slots=num_slots,
    )
    rest, n_rest = compact(s.level[:S] == _BIG)
    g = g._replace(rest=rest, n_found=(S - n_rest).astype(jnp.int32))
    i = jnp.arange(S, dtype=jnp.int32)
    found = i < g.n_found
    state = jnp.where(found, s.queue[:S], g.rest[jnp.clip(i - g.n_found, 0, S - 1)])
    lev = s.level[jnp.where(found, state, S)]
    ctot = s.ctot.at[C].set(S - g.n_found)
    coff = jnp.cumsum(ctot) - ctot  # [C + 1] start of each colour
    col = jnp.where(found, lev % C, C)
    within = jnp.where(found, s.csum[lev] + i - s.rstart[lev], i - g.n_found)
    order = jnp.zeros(S, jnp.int32).at[coff[col] + within].set(state)
    # windows: colour c gets ceil(ctot[c] / W) of them
    nw = -(-ctot // W)
    wend = jnp.cumsum(nw)
    w = jnp.arange(num_windows, dtype=jnp.int32)
    cw = jnp.minimum(jnp.searchsorted(wend, w, side="right"), C).astype(jnp.int32)
    starts = coff[cw] + (w - (wend[cw] - nw[cw])) * W
    count = wend[-1].astype(jnp.int32)
    starts = jnp.where(w < count, starts, S).astype(jnp.int32)
    level = s.level.at[S].set(_BIG)
    return Bands(order, inverse(order), starts, count), level, g


def depth(level) -> jax.Array:
    """Number of levels (the largest finite level + 1): int32 []."""
    return jnp.max(jnp.where(level < _BIG, level, -1)) + 1


def inconsistent(level, main, live) -> jax.Array:
    """Number of live states whose main successor (`main_successor(...)[0]`) is
    not one level below them (those a level order built for other main
    successors sweeps too early): int."""
    S = live.shape[0]
    lv = level[:S]
    bad = live & (lv > 0) & (lv < _BIG) & (level[main[:S]] != lv - 1)
    return jnp.sum(bad)


def reverse(b: Bands) -> Bands:
    """The same bands in the opposite order (last state first)."""
    S = b.order.shape[0]
    n = b.starts.shape[0]
    w = jnp.arange(n, dtype=jnp.int32)
    src = jnp.clip(b.count - w, 0, n - 1)
    starts = jnp.where(w <= b.count, S - b.starts[src], S).astype(jnp.int32)
    order = b.order[::-1]
    return Bands(order, inverse(order), starts, b.count)
