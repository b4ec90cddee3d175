"""Nearest rows and principal directions (numpy): the one implementation of each that the kNN
library's search and the encoders' evaluation share."""

from __future__ import annotations

import numpy as np


def principal_basis(X: np.ndarray, mean: np.ndarray, rank: int, seed: int, *,
                    power_iterations: int = 2, oversampling: int = 10,
                    block: int = 16384) -> np.ndarray:
    """(D, r) orthonormal leading principal directions of the rows of X - mean, r = min(rank, N),
    by randomized subspace iteration (Halko, Martinsson and Tropp, 2011; seeded): a few products
    with X, taken by blocks of rows, instead of a full SVD. The identity when D <= rank."""
    N, D = X.shape
    if D <= rank:
        return np.eye(D)
    r = min(rank, N)
    rng = np.random.default_rng(seed)

    def times(M):  # (X - mean) @ M, by blocks of rows
        return np.concatenate([(X[s:s + block].astype(np.float64) - mean) @ M
                               for s in range(0, N, block)])

    def transposed_times(M):  # (X - mean).T @ M
        out = np.zeros((D, M.shape[1]))
        for s in range(0, N, block):
            out += (X[s:s + block].astype(np.float64) - mean).T @ M[s:s + block]
        return out

    Q, _ = np.linalg.qr(times(rng.standard_normal((D, min(r + oversampling, D)))))
    for _ in range(power_iterations):
        Q, _ = np.linalg.qr(times(transposed_times(Q)))
    _, _, Vt = np.linalg.svd(transposed_times(Q).T, full_matrices=False)
    return Vt[:r].T


def nearest_rows(train: np.ndarray, queries: np.ndarray, k: int, *,
                 chunk: int = 512) -> np.ndarray:
    """(M, k) indices of each query's k nearest rows of `train` (L2), nearest first (ties by the
    order argpartition leaves them in). `train` is (N, D), `queries` (M, D), 1 <= k <= N."""
    train = np.asarray(train, np.float64)
    queries = np.asarray(queries, np.float64)
    train_sq = np.einsum("ij,ij->i", train, train)
    out = np.empty((len(queries), k), np.int64)
    for start in range(0, len(queries), chunk):
        q = queries[start:start + chunk]
        d2 = train_sq[None, :] - 2.0 * q @ train.T + np.einsum("ij,ij->i", q, q)[:, None]
        nearest = np.argpartition(d2, k - 1, axis=1)[:, :k]
        order = np.take_along_axis(d2, nearest, axis=1).argsort(axis=1, kind="stable")
        out[start:start + chunk] = np.take_along_axis(nearest, order, axis=1)
    return out
