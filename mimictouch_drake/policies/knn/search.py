"""The demonstration library's exact nearest-neighbour search with faiss, for large libraries.

Each input is projected on the library's leading `rank` principal directions U (a seeded randomized
range finder) plus one coordinate for the norm of what is left,
``[U^T (x - mu), ||(I - U U^T)(x - mu)||]``; the distance between two projected keys is never
larger than the true one. One flat (exact) faiss L2 index per input returns the c keys with the
smallest projected distance d'_m; a key among none of these candidate sets has d'_m >= D_m (the c-th
smallest) in every input, so its distance is at least B = sum_m w_m D_m. For the union of the
candidates, exact distances (the library's, so that the result is the numpy search's bit for bit)
are taken in the order of their lower bounds sum_m w_m d'_m until the next bound exceeds the k-th
exact distance so far, then sorted by (distance, index); when B exceeds the k-th distance the
answer is final, otherwise c grows (up to every key, 8 times more each round, the k-th distance so
far bounding the rerank). Only a few full keys are read per query (17 on average for 1,500 keys of
2 x 2048 dimensions). The bounds are lowered slightly for float32 rounding, which can only add
work, never drop a key. The indexes do not depend on the weights, so one `FaissSearch` serves every
weighting of a library; faiss runs on one thread (one query at a time).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from mimictouch_drake.learning.neighbours import principal_basis


def project_rows(X: np.ndarray, mean: np.ndarray, basis: np.ndarray,
                 block: int = 16384) -> np.ndarray:
    """(N, r + 1): [U^T (x - mean), ||(I - U U^T)(x - mean)||] per row of X."""
    out = []
    for s in range(0, len(X), block):
        C = X[s:s + block].astype(np.float64) - mean
        Z = C @ basis
        out.append(np.concatenate([Z, np.linalg.norm(C - Z @ basis.T, axis=1, keepdims=True)], 1))
    return np.concatenate(out)


@dataclass
class Projection:
    """One input's projection: the library's mean key, the basis U and the projected keys."""

    mean: np.ndarray  # (D,) float64
    basis: np.ndarray  # (D, r) float64, orthonormal columns
    keys: np.ndarray  # (N, r + 1) float32, the library's projected keys

    @classmethod
    def fit(cls, X: np.ndarray, rank: int, seed: int) -> "Projection":
        """The projection of the (N, D) keys X on their leading `rank` principal directions."""
        mean = X.mean(axis=0, dtype=np.float64)
        basis = principal_basis(X, mean, rank, seed)
        return cls(mean, basis, project_rows(X, mean, basis).astype(np.float32))

    def project(self, x: np.ndarray) -> np.ndarray:
        """The (r + 1,) float64 projection of one (D,) float64 query."""
        c = x - self.mean
        D, r = self.basis.shape
        part = np.zeros(r + 1)
        if D == r:  # the identity (D <= rank): nothing is left out
            part[:r] = c
            return part
        np.dot(c, self.basis, out=part[:r])
        # ||c - U z||^2 = ||c||^2 - ||z||^2 for orthonormal U (float64: the cancellation costs far
        # less than the margin the bounds keep).
        part[r] = np.sqrt(max(float(c @ c) - float(part[:r] @ part[:r]), 0.0))
        return part


def rerank(exact: Callable[[np.ndarray], np.ndarray], k: int, rows: np.ndarray,
           lower: np.ndarray, kth: float = np.inf,
           chunk: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """The k nearest of `rows` by the exact distances `exact(rows)`, sorted by (distance, index):
    exact distances are taken in the order of the rows' lower bounds `lower` until the next bound
    exceeds the k-th exact distance so far (or the given upper bound `kth` of it)."""
    by_bound = np.argsort(lower, kind="stable")
    chosen, distances = [], []
    start, size = 0, max(chunk, k)
    while start < len(by_bound) and lower[by_bound[start]] <= kth:
        chosen.append(rows[by_bound[start:start + size]])
        distances.append(exact(chosen[-1]))
        so_far = distances[0] if len(distances) == 1 else np.concatenate(distances)
        if len(so_far) >= k:
            kth = min(kth, float(np.partition(so_far, k - 1)[k - 1]))
        start, size = start + size, 2 * size  # fewer, larger chunks where few are pruned
    chosen, distances = np.concatenate(chosen), np.concatenate(distances)
    order = np.lexsort((chosen, distances))[:k]
    return chosen[order], distances[order]


# c of the first round (at least 16 k). 64 answers queries near the library's keys 0.06 ms sooner
# (1,500 keys), but takes a second round, 2.5 times as long, for one 5 cm off them.
_FIRST_CANDIDATES = 256


class FaissSearch:
    """The exact k nearest keys of a library from faiss candidates (see the module docstring)."""

    def __init__(self, projections: dict):
        self.projections = projections
        self._indexes = None  # made on first use

    def _build(self):
        """One flat faiss L2 index per input, with its keys' largest squared norm."""
        import faiss

        # One query at a time: faiss's OpenMP threads cost more than they give (tens of ms on a
        # busy machine, against about 1 ms on one thread for 20,000 keys).
        faiss.omp_set_num_threads(1)
        self._indexes = {}
        for m, p in self.projections.items():
            keys = np.ascontiguousarray(p.keys, dtype=np.float32)
            index = faiss.IndexFlatL2(keys.shape[1])
            index.add(keys)
            self._indexes[m] = (index, float(np.einsum("ij,ij->i", keys, keys).max()))

    def neighbours(self, q: dict, k: int, active: Sequence[tuple[str, float]],
                   exact: Callable[[np.ndarray], np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """(indices (k,), distances (k,)) of the k nearest keys to the normalized query `q`
        ({input: (D,) float64}), with `active` the (input, weight > 0) pairs and `exact(rows)` the
        library's exact weighted distances of the keys `rows`."""
        if self._indexes is None:
            self._build()
        searches = []
        for m, w in active:
            part = self.projections[m].project(q[m])
            index, max_norm2 = self._indexes[m]
            # faiss's float32 distances are ||x||^2 + ||q||^2 - 2 x.q: allow for rounding.
            slack = 1e-5 * (float(part @ part) + max_norm2)
            searches.append((index, part.astype(np.float32), slack, w, self.projections[m].keys))
        N = self._indexes[active[0][0]][0].ntotal
        c = min(N, max(16 * k, _FIRST_CANDIDATES))
        kth = np.inf
        while True:
            bound, union = 0.0, np.zeros(N, dtype=bool)
            for index, part32, slack, w, _ in searches:
                d2, ids = index.search(part32[None], c)
                union[ids[0]] = True  # c <= N: no missing results (-1)
                bound += w * np.sqrt(max(float(d2[0, -1]) - slack, 0.0))
            candidates = np.flatnonzero(union)
            # Their lower bounds in float32, lowered by a margin well above its rounding.
            lower = np.zeros(len(candidates), np.float32)
            for _, part32, _, w, keys in searches:
                difference = keys[candidates]
                difference -= part32
                lower += np.float32(w) * np.sqrt(np.einsum("ij,ij->i", difference, difference))
            lower = lower.astype(np.float64) * (1.0 - 1e-4) - 1e-4
            rows, distances = rerank(exact, k, candidates, lower, kth)
            if c >= N or bound * (1.0 - 1e-5) > distances[-1]:
                return rows, distances
            # The inputs single out different keys: more candidates, with the k-th distance so
            # far as an upper bound of the final one.
            kth, c = float(distances[-1]), min(N, 8 * c)
