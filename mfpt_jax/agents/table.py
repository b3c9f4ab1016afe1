"""An agent's packed storage: one float table and one int32 counter vector.

Hot-loop layout. An agent keeps ONE float table `table [S, A, C]`: column 0 is
Q(s, a); model-based agents add the outcome counts of every successor slot
(columns 1..K) and their reward sums (K+1..2K); prioritized sweeping adds the
queue priority (column 2K+1). A real transition then rewrites one row
`table[s, a, :]`. This is about XLA:CPU, not style: a loop body of at most 8
thunks (roughly, fusions) runs sequentially, a longer one goes through the
asynchronous executor, which costs ~1 us per iteration (measured: the Q-learning
body plus separate count arrays ran 10-20x slower). Counts are stored in the
table's float dtype (exact up to 2^24 per pair in float32).

For the same reason the agent's integer bookkeeping is one int32 vector [8],
rebuilt once per step; `Counters` names its entries.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from mfpt_jax.agents.model import LearnedModel


class Layout(NamedTuple):
    """Columns of the packed table (static; owned by the agent's `Spec`)."""

    K: int  # successor slots per pair
    model: bool  # count statistics present
    prio: bool  # prioritized-sweeping priority present

    @property
    def C(self) -> int:
        return 1 + (2 * self.K if self.model else 0) + (1 if self.prio else 0)

    @property
    def n0(self) -> int:  # first count column
        return 1

    @property
    def r0(self) -> int:  # first reward-sum column
        return 1 + self.K

    @property
    def p(self) -> int:  # priority column
        return 1 + 2 * self.K


def counts_of(tab, lay: Layout):
    """float [..., K] outcome counts from (a slice of) the table."""
    return tab[..., lay.n0 : lay.n0 + lay.K]


def rsums_of(tab, lay: Layout):
    """float [..., K] reward sums from (a slice of) the table."""
    return tab[..., lay.r0 : lay.r0 + lay.K]


def model_of(tab, lay: Layout) -> LearnedModel:
    """The table's count statistics as a `LearnedModel`."""
    return LearnedModel(counts_of(tab, lay).astype(jnp.int32), rsums_of(tab, lay))


def tried_of(tab, lay: Layout):
    """bool [S, A] (or [A] for one state's rows): pairs observed at least once."""
    return counts_of(tab, lay).sum(-1) > 0


def init_table(q, lay: Layout):
    """float [S, A, C]: Q in column 0, every statistic 0."""
    S, A = q.shape
    return jnp.zeros((S, A, lay.C), q.dtype).at[..., 0].set(q)


def row(x, i):
    """x[i] as a dynamic slice with a scalar start (JAX's gather lowering would
    build an index vector in a fusion of its own: one more thunk per step)."""
    return lax.dynamic_index_in_dim(x, i, 0, keepdims=False)


class Counters(NamedTuple):
    """The named entries of an agent's packed counter vector (each int32 []).

    `Counters.of(vec)` reads them, `.pack()` writes the int32 [8] vector back.
    """

    state: jax.Array  # where the agent is: the last observed next state (the
    #                   training loop: the state of the next iteration)
    trial_step: jax.Array  # steps taken in the current trial
    iterations: jax.Array  # real transitions observed
    trials: jax.Array  # trials completed
    backups: jax.Array  # planning backups (model backups, replays)
    plans: jax.Array  # MFPT-VI plans run
    pending: jax.Array  # 1 while an MFPT-VI plan is due
    seen: jax.Array  # distinct states observed (Dyna's list length)

    @classmethod
    def of(cls, vec) -> Counters:
        return cls(*(vec[..., i] for i in range(len(cls._fields))))

    @classmethod
    def position(cls, name: str) -> int:
        """Index of entry `name` in the packed vector."""
        return cls._fields.index(name)

    @classmethod
    def zeros(cls) -> jax.Array:
        return jnp.zeros(len(cls._fields), jnp.int32)

    def pack(self) -> jax.Array:
        """int32 [8]."""
        return jnp.stack([jnp.asarray(x) for x in self]).astype(jnp.int32)


__all__ = [
    "Counters",
    "Layout",
    "counts_of",
    "init_table",
    "model_of",
    "row",
    "rsums_of",
    "tried_of",
]
