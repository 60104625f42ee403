"""One algorithm, two backends: a batch of episodes as numpy arrays, or a few as Python floats.

A controller node calls the core with a batch of one at every message; the engine calls it with
thousands of episodes at once. numpy's cost per operation (about a microsecond of dispatch on
short arrays) is what a batch of one pays for every ``+``, whereas a Python float operation costs
tens of nanoseconds; on a batch of thousands numpy's vector loops win by far.
benchmarks/bench_core_backends.py measures both backends of every algorithm below.

How
---
An algorithm is written once, as ``algorithm(xp, *trees, *args)``: its inputs are nested lists
("trees": a vector is a list of scalars, a matrix a list of rows, a point set a list of points)
whose leaves are scalar quantities, and ``xp`` is the backend that supplies the elementwise
functions (``xp.sqrt``, ``xp.where``, ...). ``run`` picks the backend from the batch size:

- ``Arrays``: every leaf is a (B,) array, one entry per episode (or a numpy scalar or Python float
  constant, which broadcasts); the algorithm runs once for the whole batch.
- ``Floats``: every leaf is a Python float or bool; the algorithm runs once per episode. Batches
  of up to ``FLOAT_BATCH`` episodes take it. Where Python raises and IEEE arithmetic gives inf or
  NaN (``x / 0``, ``sqrt(-1)``, only on degenerate input) the call runs again on ``Arrays``.

Bit for bit: an algorithm uses only elementwise IEEE operations (+ - * / sqrt, comparisons) in a
fixed order, never a reduction across the batch (np.sum's pairwise order depends on the layout)
and writes ``x * x``, not ``x**2``; both backends then round every operation alike, so an
episode's result is the same whatever its batch and backend. Used by vs_core.homography,
vs_core.camera.interaction_matrix and vs_core.linalg.lstsq.
"""

from __future__ import annotations

import functools
import math
import operator

import numpy as np

__all__ = ["FLOAT_BATCH", "Arrays", "Floats", "broadcast_shapes", "run"]

FLOAT_BATCH = 6
"""Batches of up to this many episodes run on Python floats, one episode after the other (a
controller node's batch of one, the engine's last running episodes)."""


def broadcast_shapes(*shapes: tuple[int, ...]) -> tuple[int, ...]:
    """np.broadcast_shapes, without its cost (a few microseconds) where the shapes other than () agree."""
    batch = ()
    for shape in shapes:
        if shape and shape != batch:
            if batch:
                return np.broadcast_shapes(*shapes)
            batch = shape
    return batch


# ---------------------------------------------------------------------------------------------
# trees


def _leaves(tree):
    """The scalars of a tree, as a list in row-major order."""
    if not isinstance(tree, list):
        return [tree]
    out = []
    for t in tree:
        if not isinstance(t, list):
            out.append(t)
        elif isinstance(t[0], list):
            out.extend(_leaves(t))
        else:
            out.extend(t)
    return out


def _tree_shape(tree):
    shape = []
    while isinstance(tree, list):
        shape.append(len(tree))
        tree = tree[0]
    return tuple(shape)


def _unflatten(template, flat):
    """The leaves of the iterator ``flat``, nested like ``template``."""
    if isinstance(template, list):
        return [_unflatten(t, flat) for t in template]
    return next(flat)


def _map2(fn, a, b):
    """fn on the leaves of two equally nested trees."""
    if isinstance(a, list):
        return [_map2(fn, x, y) for x, y in zip(a, b)]
    return fn(a, b)


def _split_scalars(a):
    """Array -> tree of its entries as numpy scalars (numpy semantics: no Python float exceptions)."""
    if a.ndim == 0:
        return a[()]
    return [_split_scalars(x) for x in a] if a.ndim > 1 else list(a)


def _split(a):
    """(*core, B) array -> tree of its (B,) rows (views)."""
    return [_split(x) for x in a] if a.ndim > 1 else a


def _as_numpy(tree):
    """A tree of numpy arrays or scalars as it is; a constant (a tree of Python floats: the
    algorithms pass no mixed ones) as numpy scalars."""
    leaf = tree
    while isinstance(leaf, list):
        leaf = leaf[0]
    if isinstance(leaf, (np.ndarray, np.generic)):
        return tree
    return [_as_numpy(t) for t in tree] if isinstance(tree, list) else np.float64(tree)


# ---------------------------------------------------------------------------------------------
# the two backends: the elementwise primitives the algorithms use


class Arrays:
    """A batch of B episodes at once: every scalar is a (B,) array, or a numpy scalar or Python
    float constant, which broadcasts."""

    sqrt = staticmethod(np.sqrt)
    abs = staticmethod(np.abs)
    copysign = staticmethod(np.copysign)
    minimum = staticmethod(np.minimum)
    maximum = staticmethod(np.maximum)
    isfinite = staticmethod(np.isfinite)
    not_ = staticmethod(np.logical_not)

    def __init__(self, batch):
        self.batch = batch
        self.size = math.prod(batch)

    def unpack(self, a, n_core, copy=True, batch=None):
        """(batch'..., *core) array, batch' broadcasting to the batch -> tree (core) of (B,) arrays:
        rows of one contiguous (*core, B) copy, or strided views if not ``copy`` (for an input
        only chosen from, not computed on); numpy scalars, which broadcast, for an input without
        batch axes (one goal for all)."""
        if a.ndim == n_core:
            return _split_scalars(a)
        core = a.shape[a.ndim - n_core :]
        flat = np.moveaxis(np.broadcast_to(a, (self.batch if batch is None else batch) + core).reshape((-1,) + core), 0, -1)
        return _split(np.ascontiguousarray(flat) if copy else flat)

    def pack(self, tree, dtype=np.float64, batch=None):
        """Tree (core) of (B,) arrays or constants -> (batch..., *core) array."""
        flat = _leaves(tree)
        out = np.empty((self.size, len(flat)), dtype)  # written in place: one allocation
        for i, leaf in enumerate(flat):
            out[:, i] = leaf
        return out.reshape((self.batch if batch is None else batch) + _tree_shape(tree))

    def stacked(self, tree):
        """Tree (core) -> (B, *core) array, for LAPACK."""
        return self.pack(tree, batch=(self.size,))

    def unstacked(self, a, n_core):
        """(B, *core) array -> tree."""
        return self.unpack(a, n_core, batch=(self.size,))

    def where(self, mask, a, b):
        """Trees a where ``mask`` (B,) else b; where the mask is uniform, an operand as it is (a
        constant as numpy scalars: no Python float arithmetic, which raises where numpy's gives
        inf or NaN, may follow)."""
        if mask.all():
            return _as_numpy(a)
        if not mask.any():
            return _as_numpy(b)
        return _map2(lambda x, y: np.where(mask, x, y), a, b)

    @staticmethod
    def all_finite(xs):
        """All of the scalars ``xs`` (an iterable) finite: (B,) bool."""
        return functools.reduce(operator.and_, [np.isfinite(x) for x in xs])

    def argmin(self, xs):
        """np.argmin over the list ``xs`` of scalars: (B,) indices."""
        rows = np.empty((len(xs), self.size))
        for i, x in enumerate(xs):
            rows[i] = x
        return np.argmin(rows, axis=0)

    def choose(self, k, options):
        """options[k] (a list of equally nested trees), elementwise over the batch ``k`` (B,)."""
        picked = [x if isinstance(x, np.ndarray) else np.full(self.size, x) for x in _leaves(options[0])]
        for j in range(1, len(options)):
            here = k == j
            if here.any():  # options no episode picks cost nothing
                picked = [np.where(here, x, y) for x, y in zip(_leaves(options[j]), picked)]
        return _unflatten(options[0], iter(picked))


def _fmin(a, b):
    """np.minimum on floats: NaN propagates, b on ties (minimum(0.0, -0.0) is -0.0)."""
    return a if a < b or a != a else b


def _fmax(a, b):
    """np.maximum on floats: NaN propagates, b on ties."""
    return a if a > b or a != a else b


def _fargmin(xs):
    """np.argmin on floats: the first NaN, else the first minimum."""
    k = 0
    for i in range(1, len(xs)):
        if xs[k] != xs[k]:
            break
        if xs[i] < xs[k] or xs[i] != xs[i]:
            k = i
    return k


class Floats:
    """The episodes of a small batch one at a time: every scalar is a Python float or bool.
    ``episodes`` splits an input into one tree per episode and ``pack`` joins the results."""

    sqrt = staticmethod(math.sqrt)
    abs = staticmethod(abs)
    copysign = staticmethod(math.copysign)
    minimum = staticmethod(_fmin)
    maximum = staticmethod(_fmax)
    isfinite = staticmethod(math.isfinite)
    not_ = staticmethod(operator.not_)
    argmin = staticmethod(_fargmin)

    def __init__(self, batch):
        self.batch = batch

    def episodes(self, a, n_core, copy=True):
        """(batch'..., *core) array, batch' broadcasting to the batch -> [tree of Python floats,
        one per episode]."""
        lead = a.ndim - n_core
        if lead == 0:
            return [a.tolist()] * math.prod(self.batch)
        if a.shape[:lead] != self.batch:
            a = np.broadcast_to(a, self.batch + a.shape[lead:])
            lead = len(self.batch)
        trees = a.tolist()
        for _ in range(lead - 1):
            trees = [t for row in trees for t in row]
        return trees

    def pack(self, trees, dtype=np.float64):
        """[tree (core), one per episode] -> (batch..., *core) array."""
        a = np.array(trees, dtype)
        return a.reshape(self.batch + a.shape[1:])

    @staticmethod
    def stacked(tree):
        return np.array(tree)[None]

    @staticmethod
    def unstacked(a, n_core):
        return a[0].tolist()

    @staticmethod
    def all_finite(xs):
        return all(map(math.isfinite, xs))

    @staticmethod
    def where(mask, a, b):
        return a if mask else b

    @staticmethod
    def choose(k, options):
        return options[k]


def _by_episode(results):
    """[result of each episode] -> the results' structure (nested tuples) holding, for each of
    its trees, the list of the episodes' trees."""
    if isinstance(results[0], tuple):
        return tuple(_by_episode([r[i] for r in results]) for i in range(len(results[0])))
    return results


def run(algorithm, batch, inputs, *args):
    """``algorithm(xp, *trees, *args)`` on ``inputs`` [(array, number of core axes[, copy]), ...]
    whose batch axes broadcast to ``batch``; returns (xp, result), to ``xp.pack``. A batch of up
    to ``FLOAT_BATCH`` episodes runs on ``Floats``, except where Python raises and IEEE
    arithmetic gives inf or NaN: then, like any other batch, on ``Arrays`` (numpy's warnings
    silenced: the algorithms define their results there)."""
    if 0 < math.prod(batch) <= FLOAT_BATCH:
        xp = Floats(batch)
        try:
            trees = zip(*(xp.episodes(*i) for i in inputs))
            return xp, _by_episode([algorithm(xp, *episode, *args) for episode in trees])
        except (ZeroDivisionError, ValueError):
            pass
    xp = Arrays(batch)
    with np.errstate(all="ignore"):
        return xp, algorithm(xp, *(xp.unpack(*i) for i in inputs), *args)
