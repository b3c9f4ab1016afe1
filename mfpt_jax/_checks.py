"""Argument validation in plain Python/NumPy, run before anything is traced.

Every check raises a `ValueError` or `TypeError` that names the parameter and what
is allowed. Checks on values run on concrete arrays only, on the host (NumPy), so
they also run inside `jit` for arrays captured from outside (closures, globals);
arrays that are traced (arguments of a jitted or vmapped function) are only
checked for shape and dtype. For traced values, `checked=True` on the public
functions that take a policy or target adds `jax.experimental.checkify` checks,
which report out-of-range entries when the call runs under `checkify.checkify`.
"""

from __future__ import annotations

import numbers

import jax
import jax.numpy as jnp
import numpy as np

# State indices are int32, so no array may have more entries than int32 can count;
# a dense [S, A, S] model above MAX_DENSE_ENTRIES (2 GiB in float64) is refused
# as well: successor lists are the form for large models.
MAX_ENTRIES = 2**31 - 1
MAX_DENSE_ENTRIES = 2**28


def is_concrete(*xs) -> bool:
    return not any(isinstance(x, jax.core.Tracer) for x in xs)


def all_finite(x) -> bool:
    """No NaN or inf in a concrete array (read on the host: works inside jit)."""
    return bool(np.isfinite(np.asarray(x)).all())


def host_range(x) -> tuple:
    """(min, max) of a concrete array, read on the host (works inside jit)."""
    h = np.asarray(x)
    return h.min().item(), h.max().item()


def host_array(x, name):
    """np.asarray(x), with a TypeError naming `name` for what cannot be an array
    (ragged nested lists, mappings, arbitrary objects)."""
    if isinstance(x, np.ndarray):
        return x
    if isinstance(x, dict | set) or callable(x):
        raise TypeError(f"{name} must be an array, got {type(x).__name__}")
    try:
        return np.asarray(x)
    except (ValueError, TypeError, OverflowError) as e:
        raise TypeError(
            f"{name} must be an array (nested lists of equal lengths), got "
            f"{type(x).__name__}: {e}"
        ) from None


def device_array(x, name):
    """jnp.asarray(x) (tracers pass through), with a TypeError naming `name`."""
    if isinstance(x, jax.Array):
        return x
    try:
        return jnp.asarray(host_array(x, name))
    except (ValueError, TypeError) as e:
        raise TypeError(f"{name} must be a numeric array, got {x!r:.60}: {e}") from None


def entries(shape, name, limit=MAX_ENTRIES):
    """Refuses arrays with more than `limit` entries before anything touches them."""
    n = 1
    for d in shape:
        n *= int(d)
    if n > limit:
        raise ValueError(
            f"{name} has {n} entries (shape {tuple(shape)}); at most {limit} are "
            "supported"
        )


SUPPORTED_DTYPES = ("float32", "float64")


def dtype(dtype, name="dtype"):
    """A supported float dtype (float32 or float64) as JAX will run it.

    Raises TypeError for anything else (float16/bfloat16 cannot resolve the
    values of goal-directed tasks, see `mfpt_jax.precision`). float64 while JAX
    runs without x64 warns (`precision.X64Warning`) and gives float32.
    """
    try:
        dt = jnp.dtype(dtype)
    except TypeError:
        dt = None
    if dt is None or dt.name not in SUPPORTED_DTYPES:
        got = dt.name if dt is not None else repr(dtype)
        raise TypeError(
            f"{name} must be one of {', '.join(SUPPORTED_DTYPES)}, got {got}"
        )
    out = jax.dtypes.canonicalize_dtype(dt)
    if out != dt:
        import warnings

        from mfpt_jax.precision import X64Warning

        warnings.warn(
            f"{name}={dt.name} requested, but JAX runs without 64-bit floats: "
            f"using {out.name}. Enable them with JAX_ENABLE_X64=1 in the "
            'environment, or jax.config.update("jax_enable_x64", True) before '
            "any array is created.",
            X64Warning,
            stacklevel=3,
        )
    return out


def float_dtype(dtype_, like):
    """`dtype(dtype_)` if given; else the dtype of `like` if it is a supported
    float, else JAX's default float."""
    if dtype_ is not None:
        return dtype(dtype_)
    dt = np.asarray(like).dtype if not hasattr(like, "dtype") else like.dtype
    if not jnp.issubdtype(dt, jnp.floating) or jnp.dtype(dt).name not in (
        SUPPORTED_DTYPES
    ):
        dt = jnp.zeros(()).dtype
    return jax.dtypes.canonicalize_dtype(dt)


def max_iterations(x, name="max_iterations"):
    """An int in [0, 2**31): iteration counters are int32."""
    if isinstance(x, bool) or not isinstance(x, numbers.Integral):
        raise TypeError(f"{name} must be an int, got {x!r}")
    if not 0 <= int(x) < 2**31:
        raise ValueError(
            f"{name} must lie in [0, 2**31 - 1] (iteration counters are int32), got {x}"
        )
    return int(x)


def probabilities(p, axis, name, atol=None):
    p = host_array(p, name)
    if not np.issubdtype(p.dtype, np.number) or np.iscomplexobj(p):
        raise TypeError(f"{name} must hold real numbers, got dtype {p.dtype}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be finite (found NaN or inf)")
    if np.any(p < 0):
        raise ValueError(f"{name} must be nonnegative, found minimum {p.min()}")
    if atol is None:
        atol = 1e-5 if p.dtype.itemsize < 8 else 1e-8
    sums = p.sum(axis)
    bad = np.abs(sums - 1) > atol
    if np.any(bad):
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(
            f"{name} must sum to 1 over its last axis (within {atol:g}); "
            f"the row at index {idx} sums to {sums[idx]!r}"
        )


def reward_array(r, full_shape, name):
    r = host_array(r, name)
    if not np.issubdtype(r.dtype, np.number) or np.iscomplexobj(r):
        raise TypeError(f"{name} must hold real numbers, got dtype {r.dtype}")
    if r.shape == full_shape[:2]:
        r = np.broadcast_to(r[..., None], full_shape)
    elif r.shape != full_shape:
        raise ValueError(
            f"{name} must have shape {full_shape} or {full_shape[:2]}, got {r.shape}"
        )
    if not np.all(np.isfinite(r)):
        raise ValueError(f"{name} must be finite (found NaN or inf)")
    return r


def reward_bound(r, dtype, name):
    """|r| <= sqrt(max float of dtype), so that values (|r| times the horizon)
    and their differences stay finite: no inf - inf = NaN in a backup."""
    limit = float(np.sqrt(np.finfo(dtype).max))
    big = float(np.max(np.abs(r))) if np.size(r) else 0.0
    if big > limit:
        raise ValueError(
            f"{name} magnitudes must be <= {limit:.3g} in {jnp.dtype(dtype).name} "
            f"(so that values stay finite), got {big:.3g}"
        )


def terminal_mask(terminal, S):
    if terminal is None:
        return np.zeros(S, bool)
    t = host_array(terminal, "terminal")
    if t.shape != (S,):
        raise ValueError(f"terminal must have shape [S] = ({S},), got {t.shape}")
    if t.dtype != bool:
        if not np.issubdtype(t.dtype, np.integer) or not np.isin(t, (0, 1)).all():
            raise TypeError(f"terminal must be a boolean mask, got dtype {t.dtype}")
        t = t.astype(bool)
    return t


def discount(gamma):
    if is_concrete(gamma):
        g = np.asarray(gamma)
        if g.shape != () or g.dtype.kind not in "iuf":
            raise TypeError(f"gamma must be a real scalar, got {gamma!r}")
        g = float(g)
        if not (0.0 < g <= 1.0):
            raise ValueError(f"gamma must lie in (0, 1], got {g}")
        return g
    return gamma


def positive_float(x, name, allow_zero=False):
    if not isinstance(x, numbers.Real) or isinstance(x, bool):
        if is_concrete(x) and np.ndim(x) == 0 and np.asarray(x).dtype.kind in "iuf":
            x = float(np.asarray(x))
        else:
            raise TypeError(f"{name} must be a real number, got {x!r}")
    ok = x >= 0 if allow_zero else x > 0
    if not ok or not np.isfinite(x):
        rng = "[0, inf)" if allow_zero else "(0, inf)"
        raise ValueError(f"{name} must lie in {rng}, got {x}")
    return float(x)


def positive_int(x, name, allow_zero=False):
    if isinstance(x, bool) or not isinstance(x, numbers.Integral):
        raise TypeError(f"{name} must be an int, got {x!r}")
    lo = 0 if allow_zero else 1
    if x < lo:
        raise ValueError(f"{name} must be an int >= {lo}, got {x}")
    return int(x)


def choice(x, name, allowed):
    if x not in allowed:
        raise ValueError(f"{name} must be one of {sorted(allowed)}, got {x!r}")
    return x


def mdp(m):
    """Shape and dtype checks of a TabularMDP; value checks when concrete."""
    from mfpt_jax.mdp import TabularMDP

    if not isinstance(m, TabularMDP):
        raise TypeError(f"mdp must be a TabularMDP, got {type(m).__name__}")
    if m.next_state.ndim != 3:
        raise ValueError(
            f"mdp.next_state must have shape [S, A, K], got {m.next_state.shape}"
        )
    S, A, K = m.next_state.shape
    if not jnp.issubdtype(m.next_state.dtype, jnp.integer):
        raise TypeError(f"mdp.next_state must hold integers, got {m.next_state.dtype}")
    for name in ("prob", "reward"):
        shape = getattr(m, name).shape
        if shape != (S, A, K):
            raise ValueError(f"mdp.{name} must have shape {(S, A, K)}, got {shape}")
    if m.terminal.shape != (S,):
        raise ValueError(f"mdp.terminal must have shape ({S},), got {m.terminal.shape}")
    if m.terminal.dtype != jnp.bool_:
        raise TypeError(f"mdp.terminal must be a bool mask, got {m.terminal.dtype}")
    if jnp.shape(m.gamma) != ():
        raise ValueError(f"mdp.gamma must be a scalar, got shape {jnp.shape(m.gamma)}")
    if not jnp.issubdtype(m.prob.dtype, jnp.floating):
        raise TypeError(f"mdp.prob must be floating, got {m.prob.dtype}")
    discount(m.gamma)
    return m


def _checkify(pred, msg, **fmt):
    from jax.experimental import checkify

    checkify.check(pred, msg, **fmt)


def target_mask(target, S, checked=False):
    """A state index or a bool mask [S] -> bool mask [S] (jnp).

    Concrete values are checked; traced ones only with `checked` (checkify).
    """
    if isinstance(target, bool):
        raise TypeError("target must be a state index or a bool mask [S]")
    if isinstance(target, numbers.Integral) or (
        hasattr(target, "ndim") and target.ndim == 0
    ):
        if not isinstance(target, numbers.Integral) and not jnp.issubdtype(
            target.dtype, jnp.integer
        ):
            raise TypeError(
                f"target must be an int state index or a bool mask [S], got "
                f"dtype {target.dtype}"
            )
        if is_concrete(target):
            t = int(np.asarray(target))
            if not 0 <= t < S:
                raise ValueError(f"target must be a state index in [0, {S}), got {t}")
        elif checked:
            _checkify(
                (target >= 0) & (target < S),
                f"target must be a state index in [0, {S}), got {{t}}",
                t=target,
            )
        return jnp.arange(S) == target
    t = device_array(target, "target")
    if t.shape != (S,) or t.dtype != jnp.bool_:
        raise ValueError(
            f"target must be a state index or a bool mask of shape ({S},), "
            f"got dtype {t.dtype} shape {t.shape}"
        )
    if is_concrete(t):
        if not bool(np.asarray(t).any()):
            raise ValueError("target mask must contain at least one state")
    elif checked:
        _checkify(t.any(), "target mask must contain at least one state")
    return t


def policy(pi, S, A, checked=False):
    """An int [S] deterministic policy; entries checked against [0, A) when
    concrete (on the host, so also for arrays captured inside `jit`), and for
    traced policies with `checked` (checkify)."""
    pi = device_array(pi, "policy")
    if pi.shape != (S,) or not jnp.issubdtype(pi.dtype, jnp.integer):
        raise ValueError(
            f"policy must be an int array of shape ({S},), got {pi.dtype} {pi.shape}"
        )
    if not S:
        return pi
    if is_concrete(pi):
        host = np.asarray(pi)
        lo, hi = int(host.min()), int(host.max())
        if lo < 0 or hi >= A:
            raise ValueError(
                f"policy entries must lie in [0, {A}), got range [{lo}, {hi}]"
            )
    elif checked:
        _checkify(
            (pi.min() >= 0) & (pi.max() < A),
            f"policy entries must lie in [0, {A}), got range [{{lo}}, {{hi}}]",
            lo=pi.min(),
            hi=pi.max(),
        )
    return pi


def values(v, S, name="values"):
    """A real [S] array (shape and dtype only: values may be traced)."""
    v = device_array(v, name)
    if v.shape != (S,):
        raise ValueError(f"{name} must have shape [S] = ({S},), got {v.shape}")
    if v.dtype.kind not in "iuf":
        raise TypeError(f"{name} must hold real numbers, got dtype {v.dtype}")
    return v
