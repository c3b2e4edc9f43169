"""The Q-vector operators for numpy and PyTorch users.

``q`` holds n agents' Q-tables over the joint actions: an array or tensor of shape
``(n, k_1, ..., k_n)`` (agent i's table is ``q[i]``, indexed by every agent's action), or
``(n, k_1 * ... * k_n)`` with ``sizes=(k_1, ..., k_n)`` (joint actions row-major, agent 0 most
significant: the order of every network output and message of the runs).

Every function calls the Rust core (``qvec_core::operators``) with the same shared draws as the
agents: for the same Q-values (float32) and the same key, the same joint action, bit for bit.
A key is ``(seed, episode, step, sample)``; ``acting_key`` and ``training_key`` make the keys the
agents use under each tie-break (per_step, per_run, leader), ``sample_key`` the key a
distribution operator's acting sample is drawn with.

Values are taken as float32, the agents' precision: a float64 input is rounded to float32 first.
"""

from collections import namedtuple

import numpy as np

from . import _native
from ._native import acting_key, leader, sample_key, training_key

Choice = namedtuple("Choice", ["actions", "joint", "kind", "candidates"])
Choice.__doc__ = """A joint action: ``actions`` one per agent, ``joint`` its index (row-major),
``kind`` how it was reached (unique, tie, no_pure_nash, mixed), ``candidates`` the optimal set's
size (pure equilibria for nash; support size for a distribution)."""

OPERATORS = tuple(_native.operator_names())


def _tables(q, sizes):
    if hasattr(q, "detach"):  # a torch tensor, on any device
        q = q.detach().cpu().numpy()
    a = np.asarray(q)
    if a.dtype.kind not in "fiu":
        raise ValueError(f"q of dtype {a.dtype}: expected real numbers")
    a = a.astype(np.float32, copy=False)
    if sizes is None:
        if a.ndim < 2 or a.shape[0] != a.ndim - 1:
            raise ValueError(
                f"q of shape {a.shape}: expected (n, k_1, ..., k_n), one table per agent over every agent's actions, "
                "or (n, k_1 * ... * k_n) with sizes="
            )
        sizes = a.shape[1:]
    sizes = tuple(int(k) for k in sizes)
    n, total = len(sizes), int(np.prod(sizes)) if sizes else 0
    if a.size != n * total or a.shape[0] != n:
        raise ValueError(f"q of shape {a.shape}: expected {n} tables of {total} values for sizes {sizes}")
    flat = a.reshape(n, total)
    return list(sizes), [row.tolist() for row in flat]


def _key(key):
    k = tuple(int(x) for x in key)
    if len(k) != 4:
        raise ValueError(f"key {key!r}: expected (seed, episode, step, sample); see acting_key, training_key")
    return k


def select(op, q, key, sizes=None, tolerance=0.0, leader=None, sample_key=None):
    """a* = P{q} for one state: a ``Choice``. ``tolerance``: regret counted as none by nash;
    ``leader``: the agent whose values choose among several pure equilibria (tie-break leader);
    ``sample_key``: the draw of a distribution operator's sample (default ``key``)."""
    sizes, tables = _tables(q, sizes)
    sk = None if sample_key is None else _key(sample_key)
    joint, kind, candidates = _native.select(op, sizes, tables, _key(key), float(tolerance), leader, sk)
    return Choice(tuple(int(x) for x in np.unravel_index(joint, sizes)), joint, kind, candidates)


def strategy(op, q, key, sizes=None):
    """The distribution a distribution operator (ce_utilitarian, ce_egalitarian, nash_mixed)
    chooses: (sigma shaped ``sizes``, tied), or None for an operator of one joint action."""
    sizes, tables = _tables(q, sizes)
    out = _native.strategy(op, sizes, tables, _key(key))
    if out is None:
        return None
    sigma, tied = out
    return np.asarray(sigma, dtype=np.float64).reshape(sizes), tied


def choices(op, q, sizes=None, tolerance=0.0):
    """Every joint action (as action tuples) the operator may choose on q before its tie-break."""
    sizes, tables = _tables(q, sizes)
    return [tuple(int(x) for x in np.unravel_index(j, sizes)) for j in _native.choices(op, sizes, tables, float(tolerance))]


def _named(op):
    def f(q, key, sizes=None, **kw):
        return select(op, q, key, sizes=sizes, **kw)

    f.__name__ = op
    f.__doc__ = f"``select({op!r}, q, key, ...)``: see ``select``."
    return f


max = _named("max")  # noqa: A001 (the paper's P_max)
nash = _named("nash")
maximin = _named("maximin")
welfare = _named("welfare")
ce_utilitarian = _named("ce_utilitarian")
ce_egalitarian = _named("ce_egalitarian")
nash_mixed = _named("nash_mixed")

__all__ = [
    "Choice", "OPERATORS", "select", "strategy", "choices", "acting_key", "training_key", "sample_key", "leader",
    "max", "nash", "maximin", "welfare", "ce_utilitarian", "ce_egalitarian", "nash_mixed",
]
