"""Which robots are in range of which: the one neighbour query sensing and radio gating share.

Rules:
1. Robots i != j are linked when |z_j - z_i| <= r_link, the complex difference of their
   centres, as one float expression (abs of a complex128: hypot). Sensing (world/sensors.py)
   and every radio's range gate (world/radio.py) read the same Links of the same tick.
2. Up to DENSE_MAX robots the query is a dense difference matrix (numpy on n^2 entries is
   cheaper than building a tree for a handful); above it, scipy's cKDTree.query_pairs with a
   radius a hair wider than r_link, and rule 1's expression as the final test on the pairs it
   returns. Both paths give the same pairs and the same differences, bit for bit
   (tests/test_world_neighbours.py checks it on random inputs against brute force).
3. The result is sparse: directed pairs sorted by (observer, target), with row offsets
   (compressed sparse rows). Nothing of size n^2 is made per tick above DENSE_MAX robots, so
   the cost per tick is O(n log n) for the tree plus O(pairs), and at a constant density the
   pairs grow as n.
"""

from __future__ import annotations

from typing import overload

import numpy as np

DENSE_MAX = 32
"""Up to this many robots, the neighbour query is a dense distance matrix (faster than
building a KD-tree); above it, scipy's cKDTree.query_pairs. Both give the same links."""

_KD_WIDEN = 1.0 + 1e-9
"""The tree's radius is r_link * this + 1e-12: it must not miss a pair the exact test keeps
(the tree computes Euclidean distances its own way); the exact test then drops the extras."""

_OFFDIAG: dict[int, np.ndarray] = {k: ~np.eye(k, dtype=bool) for k in range(1, DENSE_MAX + 1)}
_ARANGE: dict[int, np.ndarray] = {}
"""n -> arange(n + 1), read-only: the row boundaries every query searches for, made once per n."""


def _bounds(n: int) -> np.ndarray:
    a = _ARANGE.get(n)
    if a is None:
        a = _ARANGE[n] = np.arange(n + 1)
        a.flags.writeable = False
    return a


_EMPTY_I = np.zeros(0, dtype=np.intp)
_EMPTY_C = np.zeros(0, dtype=np.complex128)


class Links:
    """The linked robot pairs of one tick: directed, sorted by (observer, target).

    ``links[i]`` is robot i's row as an (n,) bool array and ``links[i, j]`` one entry, as if
    it were the (n, n) matrix; ``linked(i)`` is row i as a list (the radios gate with it); ``dense()`` builds
    the matrix itself, for views and tests. Immutable once built: a tick's Links may be kept.
    """

    __slots__ = ("_keys", "_matrix", "_start_list", "_tgt_list", "n", "obs", "start", "tgt")

    def __init__(self, n: int, obs: np.ndarray, tgt: np.ndarray, start: np.ndarray,
                 matrix: np.ndarray | None = None) -> None:
        self.n = n
        self.obs = obs
        """(k,) observer ids, sorted (ties sorted by target)."""
        self.tgt = tgt
        """(k,) target ids."""
        self.start = start
        """(n+1,) offsets: robot i's targets are tgt[start[i]:start[i+1]]."""
        self._matrix = matrix
        self._start_list: list[int] | None = None
        self._tgt_list: list[int] = []
        self._keys: np.ndarray | None = None

    def targets(self, i: int) -> np.ndarray:
        """Robot i's linked robots, ascending."""
        return self.tgt[self.start[i]:self.start[i + 1]]

    def has(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """links[i[k], j[k]] for every k (0 <= i, j < n), in one search: the radio's gate for a
        whole batch of packets (world/radio.py `send_batch`)."""
        if self._matrix is not None:
            return self._matrix[i, j]
        if self._keys is None:
            self._keys = self.obs * self.n + self.tgt  # ascending: sorted by (observer, target)
        keys, q = self._keys, i * self.n + j
        pos = np.minimum(np.searchsorted(keys, q), max(len(keys) - 1, 0))
        return keys[pos] == q if len(keys) else np.zeros(len(q), bool)

    def linked(self, i: int) -> list[int]:
        """Robot i's linked robots, ascending, as a Python list: `j in links.linked(i)` is
        `links[i, j]` for 0 <= j < n. For the radio's gate, one test per packet: the whole
        tick's rows are turned into lists once, on the first call (two C calls), instead of
        a numpy row (and, on the sparse path, an (n,) array) per sending robot."""
        start = self._start_list
        if start is None:
            start = self._start_list = self.start.tolist()
            self._tgt_list = self.tgt.tolist()
        return self._tgt_list[start[i]:start[i + 1]]

    @overload
    def __getitem__(self, key: int) -> np.ndarray: ...
    @overload
    def __getitem__(self, key: tuple[int, int]) -> np.bool_: ...
    def __getitem__(self, key: int | tuple[int, int]) -> np.ndarray | np.bool_:
        if isinstance(key, tuple):
            i, j = key
            if self._matrix is not None:
                return self._matrix[i, j]
            row = self.targets(i)
            k = int(row.searchsorted(j))
            return np.bool_(k < len(row) and row[k] == j)
        if self._matrix is not None:
            return self._matrix[key]
        row = np.zeros(self.n, dtype=bool)
        row[self.targets(key)] = True
        return row

    def __len__(self) -> int:
        return self.n

    def dense(self) -> np.ndarray:
        """The (n, n) bool matrix (symmetric, False on the diagonal): O(n^2), for views and tests."""
        if self._matrix is not None:
            return self._matrix.copy()
        m = np.zeros((self.n, self.n), dtype=bool)
        m[self.obs, self.tgt] = True
        return m

    def pairs(self) -> np.ndarray:
        """Unordered pairs (i < j) as (m, 2), sorted: each link once."""
        keep = self.obs < self.tgt
        return np.stack([self.obs[keep], self.tgt[keep]], axis=1)


def prepare(n: int) -> None:
    """Import what the query for n robots needs now, not inside the first tick (scipy.spatial
    costs ~0.5 s to import: a run loop's timing should not include it)."""
    if n > DENSE_MAX:
        import scipy.spatial  # noqa: F401


def neighbours(z: np.ndarray, r_link: float, dense: bool | None = None,
               views: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[Links, np.ndarray]:
    """(links, rel) for centres z (n,) complex: rel[k] = z[tgt[k]] - z[obs[k]].

    dense: force a path (default: dense up to DENSE_MAX robots). views: (z[None, :],
    z[:, None]) kept by the caller across ticks (the dense path's broadcasting views).
    """
    n = len(z)
    if dense if dense is not None else n <= DENSE_MAX:
        zrow, zcol = views if views is not None else (z[None, :], z[:, None])
        d = zrow - zcol  # d[i, j] = z_j - z_i
        link = np.abs(d) <= r_link
        off = _OFFDIAG.get(n)
        link &= off if off is not None else ~np.eye(n, dtype=bool)
        obs, tgt = link.nonzero()  # row-major: sorted by (observer, target)
        return Links(n, obs, tgt, obs.searchsorted(_bounds(n)), link), d[link]
    # imported on first use: scipy.spatial costs ~0.5 s to import
    from scipy.spatial import cKDTree

    xy = np.empty((n, 2))
    xy[:, 0] = z.real
    xy[:, 1] = z.imag
    pairs = cKDTree(xy, balanced_tree=False, compact_nodes=False).query_pairs(
        r_link * _KD_WIDEN + 1e-12, output_type="ndarray")
    if not len(pairs):
        return Links(n, _EMPTY_I, _EMPTY_I, np.zeros(n + 1, dtype=np.intp)), _EMPTY_C
    obs = np.concatenate((pairs[:, 0], pairs[:, 1]))
    tgt = np.concatenate((pairs[:, 1], pairs[:, 0]))
    rel = z[tgt] - z[obs]
    keep = np.abs(rel) <= r_link
    obs, tgt, rel = obs[keep], tgt[keep], rel[keep]
    order = np.argsort(obs * n + tgt)  # keys are unique: any sort gives the same order
    obs = obs[order].astype(np.intp, copy=False)
    tgt = tgt[order].astype(np.intp, copy=False)
    return Links(n, obs, tgt, obs.searchsorted(_bounds(n))), rel[order]


def robot_links(pos: np.ndarray, r_link: float, dense: bool | None = None) -> np.ndarray:
    """(n, n) bool matrix of robot pairs with centre distance <= r_link (not self).

    pos: (n, 2) float64 with contiguous (x, y) rows, or (n,) complex x + iy.
    dense: force a path (default: dense up to DENSE_MAX robots).
    """
    z = pos if pos.dtype == np.complex128 else np.ascontiguousarray(pos).view(np.complex128)[:, 0]
    return neighbours(z, r_link, dense)[0].dense()
