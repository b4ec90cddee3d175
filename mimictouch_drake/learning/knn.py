"""The demonstration library and its nearest-neighbour action prediction (VINN, as MimicTouch extends it).

Keys and actions
----------------
Every aligned demonstration sample gives one key with three inputs (the paper's section 3.3):

* ``tactile``: y_T, the tactile encoder's embedding of the sample's tactile frame;
* ``audio``: y_A, the audio encoder's embedding of the 0.5 s window ending at the sample;
* ``pose``: the robot state o_EE, as six numbers ``[p_WE / s_p, r / s_r]``: the end-effector
  translation and the tilt vector r of ``R_ref^T R_WE``, where ``R_ref`` is the library's chordal
  mean rotation (the rotation nearest the mean of the rotation matrices): the rotation vector (axis
  times angle) of the shortest rotation taking ``R_ref``'s z axis to E's z axis, the peg's axis.
  The twist about the peg's axis is left out: the peg is a cylinder, so its yaw does not change the
  insertion, yet human demonstrations vary it by +/-15 degrees, and with it in the key it chose the
  neighbours (on Shift, a pose key with the full rotation succeeded in 1/4 rollouts, one with the
  translation alone in 3/4).
  Around the mean the vector has no wrap-around (roll-pitch-yaw would: a peg pointing down has roll
  near pi), and its length is the tilt angle. ``s_p`` (m) and ``s_r`` (rad) are the largest
  pairwise distances of the library's translations and tilt vectors, so that translation and tilt
  weigh alike inside the pose, as the paper's MSE treats them.

with the sample's 6D action, its trajectory id and its serial number.

Distance and prediction
-----------------------
As the paper: each input is divided by its largest pairwise distance in the library (so that
distance is 1 afterwards), and the distance of a query to a key is the weighted sum of the three
per-input Euclidean distances, ``w_T d_T + w_A d_A + w_pose d_pose``; a weight of 0 removes that
input (the modality ablation: pose only, T, A, T+A). The k nearest keys (ties broken by the lower
key index) are weighted by softmax(-distance), without a temperature as in VINN, and their actions
averaged. k is chosen from a list by leave-one-trajectory-out validation MSE (the paper's MSE,
`mimictouch_drake.learning.action_mse`) over the library itself: each trajectory's samples are
queried against the other trajectories' keys (the normalization is the whole library's).

The largest pairwise distance is computed exactly (in blocks of rows: memory O(block * N), time
O(N^2 D)) for up to `exact_limit` keys. Above that, it is the best of alternating farthest-point
passes (from each of the 8 keys farthest from the mean, then from each pass's far end, until a pass
finds no longer pair): a lower bound of the true largest distance and never below half of it (any key's
farthest key is at least half the diameter away); `max_pairwise_distance` says which one it gave.

Search
------
Two exact methods that give the same neighbours (the same indices in the same order and the same
distances, bit for bit):

* ``numpy``: the exact distance to every key, then a sort by (distance, index).
* ``faiss``: each input is projected on the library's leading `search_rank` principal directions U
  (a seeded randomized range finder) plus one coordinate for the norm of what is left,
  ``[U^T (x - mu), ||(I - U U^T)(x - mu)||]``; the distance between two projected keys is never
  larger than the true one. One flat (exact) faiss L2 index per input returns the c keys with the
  smallest projected distance d'_m; a key among none of these candidate sets has d'_m >= D_m (the
  c-th smallest) in every input, so its distance is at least B = sum_m w_m D_m. For the union of
  the candidates, exact distances (computed as in the numpy method) are taken in the order of their
  lower bounds sum_m w_m d'_m until the next bound exceeds the k-th exact distance so far, then
  sorted the same way; when B exceeds the k-th distance the answer is final, otherwise c grows (up
  to every key, 8 times more each round, the k-th distance so far bounding the rerank). Only a few
  full keys are read per query. The bounds are lowered slightly for float32 rounding, which can
  only add work, never drop a key. The indexes do not depend on the weights, so `with_weights`
  copies share them; faiss runs on one thread (one query at a time).

``auto`` uses numpy for libraries of up to 256 keys and faiss above.

File
----
`save` writes one ``.npz`` (NumPy's zip of arrays) atomically: a format string, the schema version,
the normalized keys, the normalization (scales, R_ref, s_p, s_r), the projections, the actions, ids,
serials, k, the k choices with their validation MSE, the weights and the identity of the encoders the
keys were made with. `load` validates every field and, given encoders, that their identity matches.
"""

from __future__ import annotations

import io
import json
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mimictouch_drake.files import WriteAtomically
from mimictouch_drake.learning.action_mse import ACTION_SIZE, action_range, normalized_action_mse

MODALITIES = ("tactile", "audio", "pose")
POSE_SIZE = 6
FORMAT = "mimictouch_drake.demo_library"
SCHEMA_VERSION = 2  # 2: the pose key's rotation is the tilt (no twist)
DEFAULT_K_CHOICES = (1, 2, 3, 5, 8, 13, 20)
SEARCH_METHODS = ("auto", "numpy", "faiss")
_NUMPY_UP_TO = 256  # `auto` searches libraries of up to this many keys with numpy


def max_pairwise_distance(X, *, exact_limit: int = 4096, starts: int = 8,
                          block: int = 512) -> tuple[float, bool]:
    """The largest Euclidean distance between two rows of X (N, D), and whether it is exact.

    Exact for N <= exact_limit (blocks of `block` rows against all, the best pair recomputed from its
    difference); otherwise the farthest-point lower bound of the module docstring, from the `starts`
    keys farthest from the mean."""
    X = np.asarray(X)
    if X.ndim != 2 or len(X) == 0:
        raise ValueError(f"max_pairwise_distance: expected a non-empty (N, D) array, got {X.shape}")
    N = len(X)
    if N == 1:
        return 0.0, True

    def distances_from(x):  # by blocks of rows, so that no float64 copy of X is made
        x = np.asarray(x, dtype=np.float64)
        return np.concatenate([np.linalg.norm(X[s:s + 8192] - x, axis=1) for s in range(0, N, 8192)])

    if N <= exact_limit:
        X64 = X.astype(np.float64)
        sq = np.einsum("ij,ij->i", X64, X64)
        best, pair = -1.0, (0, 0)
        for start in range(0, N, block):
            rows = X64[start:start + block]
            d2 = sq[start:start + block, None] + sq[None, :] - 2.0 * (rows @ X64.T)
            i, j = np.unravel_index(int(np.argmax(d2)), d2.shape)
            if d2[i, j] > best:
                best, pair = float(d2[i, j]), (start + int(i), int(j))
        return float(np.linalg.norm(X64[pair[0]] - X64[pair[1]])), True
    mean = X.mean(axis=0, dtype=np.float64)
    best = 0.0
    for i in np.argsort(-distances_from(mean), kind="stable")[:starts]:
        reach = -1.0
        while True:
            d = distances_from(X[int(i)])
            j = int(np.argmax(d))
            if d[j] <= reach:
                break
            reach, i = float(d[j]), j
        best = max(best, reach)
    return best, False


def chordal_mean_rotation(R) -> np.ndarray:
    """The rotation matrix nearest (Frobenius) the mean of the (N, 3, 3) rotation matrices R."""
    M = np.asarray(R, dtype=np.float64).mean(axis=0)
    U, _, Vt = np.linalg.svd(M)
    return U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt


def _poses(X_WE, what: str) -> np.ndarray:
    """(N, 4, 4) float64 from homogeneous matrices or objects with GetAsMatrix4 (RigidTransform)."""
    if hasattr(X_WE, "GetAsMatrix4"):
        X_WE = X_WE.GetAsMatrix4()
    X = np.asarray(X_WE, dtype=np.float64)
    if X.shape == (4, 4):
        X = X[None]
    if X.ndim != 3 or X.shape[1:] != (4, 4) or not np.all(np.isfinite(X)):
        raise ValueError(f"{what}: expected finite (N, 4, 4) homogeneous poses, got shape {X.shape}")
    return X


def tilt_vectors(R) -> np.ndarray:
    """(N, 3) rotation vectors of the shortest rotations taking z to the z axes of the (N, 3, 3)
    rotation matrices R (their twist about z left out); the angle is in [0, pi)."""
    z = np.asarray(R, dtype=np.float64)[:, :, 2]
    axis = np.stack([-z[:, 1], z[:, 0], np.zeros(len(z))], axis=1)  # e_z x z: length sin(angle)
    sin = np.linalg.norm(axis, axis=1)
    angle = np.arctan2(sin, z[:, 2])
    scale = np.where(sin > 1e-12, angle / np.where(sin > 1e-12, sin, 1.0), 1.0)
    return axis * scale[:, None]


def pose_features(X_WE, R_ref) -> np.ndarray:
    """(N, 6): [p_WE, tilt vector of R_ref^T R_WE] (before the scaling by s_p and s_r)."""
    X = _poses(X_WE, "X_WE")
    R = np.asarray(R_ref, dtype=np.float64).T @ X[:, :3, :3]
    return np.concatenate([X[:, :3, 3], tilt_vectors(R)], axis=1)


def _weights_vector(weights) -> np.ndarray:
    if isinstance(weights, dict):
        unknown = set(weights) - set(MODALITIES)
        if unknown:
            raise ValueError(f"weights: unknown inputs {sorted(unknown)}; expected {list(MODALITIES)}")
        weights = [weights.get(m, 0.0) for m in MODALITIES]
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (3,) or not np.all(np.isfinite(w)) or np.any(w < 0) or not np.any(w > 0):
        raise ValueError(f"weights: expected three finite weights >= 0 (tactile, audio, pose), not all "
                         f"zero, got {weights!r}")
    return w


def _principal_basis(X: np.ndarray, mean: np.ndarray, rank: int, seed: int,
                     block: int = 16384) -> np.ndarray:
    """(D, r) orthonormal leading principal directions of X - mean (a randomized range finder with
    two power iterations, seeded), the identity when D <= rank."""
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

    Q, _ = np.linalg.qr(times(rng.standard_normal((D, min(r + 10, D)))))
    for _ in range(2):
        Q, _ = np.linalg.qr(times(transposed_times(Q)))
    _, _, Vt = np.linalg.svd(transposed_times(Q).T, full_matrices=False)
    return Vt[:r].T


def _reduce(X: np.ndarray, mean: np.ndarray, basis: np.ndarray, block: int = 16384) -> np.ndarray:
    """(N, r + 1): [U^T (x - mean), ||(I - U U^T)(x - mean)||] per row."""
    out = []
    for s in range(0, len(X), block):
        C = X[s:s + block].astype(np.float64) - mean
        Z = C @ basis
        out.append(np.concatenate([Z, np.linalg.norm(C - Z @ basis.T, axis=1, keepdims=True)], 1))
    return np.concatenate(out)


@dataclass
class _Projection:
    mean: np.ndarray  # (D,) float64
    basis: np.ndarray  # (D, r) float64, orthonormal columns
    keys: np.ndarray  # (N, r + 1) float32, the library's projected keys


class DemoLibrary:
    """Keys, actions, normalization and k of a demonstration library (see the module docstring).

    Make one with `build` (from trajectories and encoders), `from_keys` (from embeddings already
    computed) or `load`."""

    def __init__(self, *, keys: dict, scales: dict, R_ref, pose_part_scales, projections: dict,
                 actions, trajectory_ids, serials, k: int, k_choices, validation_mse, weights,
                 encoders_identity: str, scales_exact: dict, search: str = "auto",
                 indexes: dict | None = None):
        self._keys = keys
        self.scales = scales
        self.scales_exact = scales_exact
        self.R_ref = np.asarray(R_ref, dtype=np.float64)
        self.pose_part_scales = np.asarray(pose_part_scales, dtype=np.float64)
        self._projections = projections
        self.actions = np.asarray(actions, dtype=np.float64)
        self.trajectory_ids = np.asarray(trajectory_ids, dtype=np.int64)
        self.serials = np.asarray(serials, dtype=np.int64)
        self.k = int(k)
        self.k_choices = tuple(int(c) for c in k_choices)
        self.validation_mse = dict(validation_mse)
        self.weights = _weights_vector(weights)
        self.encoders_identity = str(encoders_identity)
        if search not in SEARCH_METHODS:
            raise ValueError(f"search: expected one of {list(SEARCH_METHODS)}, got {search!r}")
        self.search = search
        self.action_low, self.action_high = action_range(self.actions)
        self._indexes = indexes if indexes is not None else {}
        N = len(self.actions)
        if not 1 <= self.k <= N:
            raise ValueError(f"k: expected 1 <= k <= {N} (the number of keys), got {self.k}")

    # Construction ---------------------------------------------------------------------------

    @classmethod
    def from_keys(cls, *, tactile, audio, X_WE, actions, trajectory_ids, serials,
                  k=DEFAULT_K_CHOICES, weights=(1.0, 1.0, 1.0), encoders_identity: str = "",
                  search: str = "auto", search_rank: int = 64, exact_limit: int = 4096,
                  seed: int = 0) -> "DemoLibrary":
        """A library from (N, tactile_dim) and (N, audio_dim) embeddings, (N, 4, 4) poses, (N, 6)
        actions, (N,) trajectory ids and serial numbers. `k` is one k or a list to choose from by
        validation MSE."""
        X = _poses(X_WE, "X_WE")
        N = len(X)
        raw = {"tactile": np.asarray(tactile), "audio": np.asarray(audio)}
        for name, a in raw.items():
            if a.ndim != 2 or len(a) != N or a.shape[1] < 1 or not np.all(np.isfinite(a)):
                raise ValueError(f"{name}: expected finite ({N}, dim) embeddings for the {N} poses, "
                                 f"got shape {a.shape}")
        fields = {"actions": (np.asarray(actions, dtype=np.float64), (N, ACTION_SIZE)),
                  "trajectory_ids": (np.asarray(trajectory_ids), (N,)),
                  "serials": (np.asarray(serials), (N,))}
        for name, (a, shape) in fields.items():
            if a.shape != shape or (a.dtype.kind == "f" and not np.all(np.isfinite(a))):
                raise ValueError(f"{name}: expected finite values of shape {shape}, got {a.shape}")
        if N == 0:
            raise ValueError("a library needs at least one key")
        weights = _weights_vector(weights)

        R_ref = chordal_mean_rotation(X[:, :3, :3])
        pose = pose_features(X, R_ref)
        part_scales = np.array([max_pairwise_distance(pose[:, s], exact_limit=exact_limit)[0]
                                for s in (slice(0, 3), slice(3, 6))])
        part_scales[part_scales == 0] = 1.0
        raw["pose"] = pose / np.repeat(part_scales, 3)

        keys, scales, exact, projections = {}, {}, {}, {}
        for m in MODALITIES:
            scale, exact[m] = max_pairwise_distance(raw[m], exact_limit=exact_limit)
            scales[m] = scale if scale > 0 else 1.0
            keys[m] = np.ascontiguousarray(np.asarray(raw[m], np.float32) / np.float32(scales[m]))
            mean = keys[m].mean(axis=0, dtype=np.float64)
            basis = _principal_basis(keys[m], mean, search_rank, seed)
            projections[m] = _Projection(mean, basis, _reduce(keys[m], mean, basis).astype(np.float32))

        k_choices = (int(k),) if np.isscalar(k) else tuple(int(c) for c in k)
        if not k_choices or min(k_choices) < 1 or max(k_choices) > N:
            raise ValueError(f"k: expected values from 1 to {N} (the number of keys), got {k!r}")
        library = cls(keys=keys, scales=scales, scales_exact=exact, R_ref=R_ref,
                      pose_part_scales=part_scales, projections=projections, actions=fields[
                          "actions"][0], trajectory_ids=fields["trajectory_ids"][0],
                      serials=fields["serials"][0], k=k_choices[0], k_choices=k_choices,
                      validation_mse={}, weights=weights, encoders_identity=encoders_identity,
                      search=search)
        if len(k_choices) > 1:
            library.validation_mse = library.leave_one_trajectory_out_mse(k_choices)
            library.k = min(k_choices, key=lambda c: (library.validation_mse[c], c))
        return library

    @classmethod
    def build(cls, trajectories, encoders, *, k=DEFAULT_K_CHOICES, weights=(1.0, 1.0, 1.0),
              trajectory_ids=None, progress: bool = False, **options) -> "DemoLibrary":
        """A library from `mimictouch_drake.data.dataset.Trajectory`s, embedding each sample's tactile
        frame and audio window with `encoders` (`Encoders.embed_tactile` / `embed_audio`).
        `trajectory_ids` (default 0, 1, ...) names each trajectory, e.g. its index in the dataset."""
        trajectories = list(trajectories)
        if not trajectories:
            raise ValueError("build: no trajectories to build a library from")
        ids = list(range(len(trajectories))) if trajectory_ids is None else list(trajectory_ids)
        if len(ids) != len(trajectories):
            raise ValueError(f"trajectory_ids: {len(ids)} ids for {len(trajectories)} trajectories")
        if progress:
            from tqdm import tqdm

            trajectories = tqdm(trajectories, desc="embed", unit="trajectory")
        parts = {name: [] for name in ("tactile", "audio", "X_WE", "actions", "ids", "serials")}
        for tid, traj in zip(ids, trajectories):
            parts["tactile"].append(np.asarray(encoders.embed_tactile(traj.tactile)))
            parts["audio"].append(np.asarray(encoders.embed_audio(traj.audio)))
            parts["X_WE"].append(traj.X_WE)
            parts["actions"].append(traj.action)
            parts["ids"].append(np.full(len(traj), tid, dtype=np.int64))
            parts["serials"].append(traj.serial)
        joined = {name: np.concatenate(p) for name, p in parts.items()}
        return cls.from_keys(tactile=joined["tactile"], audio=joined["audio"], X_WE=joined["X_WE"],
                             actions=joined["actions"], trajectory_ids=joined["ids"],
                             serials=joined["serials"], k=k, weights=weights,
                             encoders_identity=encoders.identity, **options)

    def with_weights(self, weights, k: int | None = None) -> "DemoLibrary":
        """The same keys with other weights (and k): for the modality ablation. Shares the arrays."""
        return DemoLibrary(keys=self._keys, scales=self.scales, scales_exact=self.scales_exact,
                           R_ref=self.R_ref, pose_part_scales=self.pose_part_scales,
                           projections=self._projections, actions=self.actions,
                           trajectory_ids=self.trajectory_ids, serials=self.serials,
                           k=self.k if k is None else k, k_choices=self.k_choices,
                           validation_mse=self.validation_mse, weights=weights,
                           encoders_identity=self.encoders_identity, search=self.search,
                           indexes=self._indexes)

    # Properties ------------------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self.actions)

    @property
    def dims(self) -> dict:
        return {m: self._keys[m].shape[1] for m in MODALITIES}

    @property
    def num_trajectories(self) -> int:
        return len(np.unique(self.trajectory_ids))

    def normalized_keys(self, modality: str) -> np.ndarray:
        """The library's (N, dim) keys of one input after normalization (read-only view)."""
        view = self._keys[modality].view()
        view.flags.writeable = False
        return view

    # Queries -------------------------------------------------------------------------------

    def query_keys(self, y_T, y_A, X_WE) -> dict:
        """A query's normalized inputs (float64), as the library's keys are made."""
        q = {"tactile": np.asarray(y_T, dtype=np.float64).reshape(-1),
             "audio": np.asarray(y_A, dtype=np.float64).reshape(-1)}
        for name, v in q.items():
            if v.shape != (self.dims[name],) or not np.all(np.isfinite(v)):
                raise ValueError(f"{name} query: expected {self.dims[name]} finite numbers, got shape "
                                 f"{v.shape}")
        pose = pose_features(X_WE, self.R_ref)[0] / np.repeat(self.pose_part_scales, 3)
        q["pose"] = pose
        return {m: q[m] / self.scales[m] for m in MODALITIES}

    def distances(self, q: dict, rows=None, block: int = 8192) -> np.ndarray:
        """Exact weighted distances of the normalized query `q` to the keys `rows` (default all):
        float32 differences, each key's squared distance summed over its own row by einsum, so a
        key's distance depends on that key alone (the same bits whichever rows are asked for),
        which is what makes the numpy and faiss searches agree exactly; the weighted sum in
        float64."""
        if rows is None:
            return np.concatenate([self.distances(q, np.arange(s, min(s + block, len(self))))
                                   for s in range(0, len(self), block)])
        total = np.zeros(len(rows))
        for m, w in self._active():
            difference = self._keys[m][rows] - q[m].astype(np.float32)
            total += w * np.sqrt(np.einsum("ij,ij->i", difference, difference).astype(np.float64))
        return total

    def neighbours(self, q: dict, k: int | None = None, method: str | None = None):
        """The k nearest keys to the normalized query `q`: (indices (k,), distances (k,)), sorted
        by (distance, index), by `method` (default the library's `search`)."""
        k = self.k if k is None else int(k)
        method = method or self.search
        if method not in SEARCH_METHODS:
            raise ValueError(f"search: expected one of {list(SEARCH_METHODS)}, got {method!r}")
        if method == "auto":
            method = "numpy" if len(self) <= _NUMPY_UP_TO else "faiss"
        if method == "numpy":
            d = self.distances(q)
            order = np.lexsort((np.arange(len(d)), d))[:k]
            return order, d[order]
        return self._faiss_neighbours(q, k)

    def _active(self):
        return [(m, w) for m, w in zip(MODALITIES, self.weights) if w > 0]

    def _project(self, q: dict) -> list:
        """The query's projected inputs, [U^T (q - mu), ||(I - U U^T)(q - mu)||], per active input."""
        parts = []
        for m, _ in self._active():
            p = self._projections[m]
            c = q[m] - p.mean
            z = c @ p.basis
            # ||c - U z||^2 = ||c||^2 - ||z||^2 for orthonormal U (float64: the cancellation costs
            # far less than the margin the bounds keep).
            parts.append(np.append(z, np.sqrt(max(float(c @ c - z @ z), 0.0))))
        return parts

    def _faiss_index(self, modality: str):
        """(flat faiss L2 index of the modality's projected keys, their largest squared norm, the
        projected keys in float64), made once and shared by `with_weights` copies."""
        if modality not in self._indexes:
            import faiss

            keys = np.ascontiguousarray(self._projections[modality].keys, dtype=np.float32)
            # One query at a time: faiss's OpenMP threads cost more than they give (tens of ms on
            # a busy machine, against about 1 ms on one thread for 20,000 keys).
            faiss.omp_set_num_threads(1)
            index = faiss.IndexFlatL2(keys.shape[1])
            index.add(keys)
            self._indexes[modality] = (index, float(np.einsum("ij,ij->i", keys, keys).max()), keys)
        return self._indexes[modality]

    def _rerank(self, q: dict, k: int, rows, lower, kth: float = np.inf, chunk: int = 16):
        """The k nearest of `rows` by exact distance, sorted by (distance, index): exact distances
        are taken in the order of the rows' lower bounds `lower` until the next bound exceeds the
        k-th exact distance so far (or the given upper bound `kth` of it)."""
        by_bound = np.argsort(lower, kind="stable")
        chosen, exact = [], []
        start, size = 0, max(chunk, k)
        while start < len(by_bound) and lower[by_bound[start]] <= kth:
            chosen.append(rows[by_bound[start:start + size]])
            exact.append(self.distances(q, chosen[-1]))
            all_exact = np.concatenate(exact)
            if len(all_exact) >= k:
                kth = min(kth, np.partition(all_exact, k - 1)[k - 1])
            start, size = start + size, 2 * size  # fewer, larger chunks where few are pruned
        chosen, exact = np.concatenate(chosen), np.concatenate(exact)
        order = np.lexsort((chosen, exact))[:k]
        return chosen[order], exact[order]

    def _faiss_neighbours(self, q: dict, k: int):
        """Exact neighbours from faiss candidates (see the module docstring)."""
        active = self._active()
        indexes = [self._faiss_index(m) for m, _ in active]
        parts = self._project(q)
        N = len(self)
        c = min(N, max(16 * k, 256))  # a flat index reads every key anyway; c costs little
        kth = np.inf
        while True:
            bound, found = 0.0, []
            for (_, w), (index, max_norm2, _), part in zip(active, indexes, parts):
                d2, ids = index.search(part.astype(np.float32)[None], c)
                found.append(ids[0][ids[0] >= 0])
                # faiss's float32 distances are ||x||^2 + ||q||^2 - 2 x.q: allow for rounding.
                slack = 1e-5 * (float(part @ part) + max_norm2)
                bound += w * np.sqrt(max(float(d2[0, -1]) - slack, 0.0))
            union = np.zeros(N, dtype=bool)
            for ids in found:
                union[ids] = True
            candidates = np.flatnonzero(union)
            # Their lower bounds in float32, lowered by a margin well above its rounding.
            lower = np.zeros(len(candidates), np.float32)
            for (_, w), part, (_, _, keys) in zip(active, parts, indexes):
                difference = keys[candidates] - part.astype(np.float32)
                lower += np.float32(w) * np.sqrt(np.einsum("ij,ij->i", difference, difference))
            lower = lower.astype(np.float64) * (1.0 - 1e-4) - 1e-4
            rows, exact = self._rerank(q, k, candidates, lower, kth)
            if c >= N or bound * (1.0 - 1e-5) > exact[-1]:
                return rows, exact
            # The inputs single out different keys: more candidates, with the k-th distance so
            # far as an upper bound of the final one.
            kth, c = float(exact[-1]), min(N, 8 * c)

    def predict(self, indices, distances) -> np.ndarray:
        """softmax(-distance)-weighted mean of the neighbours' actions."""
        w = np.exp(-(np.asarray(distances) - np.min(distances)))
        return (w / w.sum()) @ self.actions[np.asarray(indices)]

    def query(self, y_T, y_A, X_WE, *, method: str | None = None):
        """(action (6,), neighbour serial numbers (k,), neighbour trajectory ids (k,)) for one
        observation: embeddings y_T and y_A and the end-effector pose X_WE ((4, 4) or a
        RigidTransform)."""
        indices, distances = self.neighbours(self.query_keys(y_T, y_A, X_WE), method=method)
        return self.predict(indices, distances), self.serials[indices], self.trajectory_ids[indices]

    # Validation ------------------------------------------------------------------------------

    def leave_one_trajectory_out_mse(self, k_choices, block: int = 256) -> dict:
        """{k: the paper's MSE when every key's action is predicted from the other trajectories'
        keys}, with exact pairwise distances computed in blocks of rows."""
        ids = self.trajectory_ids
        if len(np.unique(ids)) < 2:
            raise ValueError("choosing k by leave-one-trajectory-out validation needs at least 2 "
                             "trajectories; give a single k instead")
        k_choices = sorted(set(int(c) for c in k_choices))
        others = int(min(np.sum(ids != t) for t in np.unique(ids)))
        if k_choices[-1] > others:
            raise ValueError(f"k: {k_choices[-1]} is more than the {others} keys left when a "
                             "trajectory is held out")
        k_max = k_choices[-1]
        keys = {m: self._keys[m].astype(np.float64) for m, _ in self._active()}
        sq = {m: np.einsum("ij,ij->i", x, x) for m, x in keys.items()}
        predictions = {c: np.empty_like(self.actions) for c in k_choices}
        N = len(self)
        for start in range(0, N, block):
            rows = slice(start, min(N, start + block))
            d = np.zeros((rows.stop - start, N))
            for m, w in self._active():
                g = sq[m][rows, None] + sq[m][None, :] - 2.0 * keys[m][rows] @ keys[m].T
                d += w * np.sqrt(np.maximum(g, 0.0))
            d[ids[rows, None] == ids[None, :]] = np.inf
            nearest = np.argpartition(d, k_max - 1, axis=1)[:, :k_max]
            for r in range(len(d)):
                cand = nearest[r]
                order = cand[np.lexsort((cand, d[r, cand]))]
                for c in k_choices:
                    predictions[c][start + r] = self.predict(order[:c], d[r, order[:c]])
        return {c: normalized_action_mse(predictions[c], self.actions, self.action_low,
                                         self.action_high) for c in k_choices}

    # Files -------------------------------------------------------------------------------------

    def check_encoders(self, encoders, where: str = "library") -> None:
        """Raises ValueError naming both identities when `encoders` are not the library's."""
        if encoders.identity != self.encoders_identity:
            raise ValueError(f"{where}: built with encoders {self.encoders_identity!r}, but the given "
                             f"encoders are {encoders.identity!r}; rebuild the library with them")
        for m, dim in (("tactile", encoders.tactile_dim), ("audio", encoders.audio_dim)):
            if dim != self.dims[m]:
                raise ValueError(f"{where}: {m} keys have {self.dims[m]} dimensions, the encoders give "
                                 f"{dim}")

    def save(self, path) -> Path:
        """Writes the library to `path` (.npz) atomically."""
        meta = {"format": FORMAT, "schema_version": SCHEMA_VERSION, "k": self.k,
                "k_choices": list(self.k_choices),
                "validation_mse": {str(c): v for c, v in self.validation_mse.items()},
                "weights": self.weights.tolist(), "encoders_identity": self.encoders_identity,
                "scales": self.scales, "scales_exact": self.scales_exact, "search": self.search}
        arrays = {"meta": np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
                  "R_ref": self.R_ref, "pose_part_scales": self.pose_part_scales,
                  "actions": self.actions, "trajectory_ids": self.trajectory_ids,
                  "serials": self.serials}
        for m in MODALITIES:
            p = self._projections[m]
            arrays.update({f"{m}_keys": self._keys[m], f"{m}_mean": p.mean,
                           f"{m}_basis": p.basis, f"{m}_projected": p.keys})
        buffer = io.BytesIO()
        np.savez(buffer, **arrays)
        path = Path(path)
        WriteAtomically(path, buffer.getvalue())
        return path

    @classmethod
    def load(cls, path, encoders=None) -> "DemoLibrary":
        """Reads and validates a library written by `save`; with `encoders`, also checks that the
        library was built with them (ValueError naming both identities otherwise)."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as f:
                data = {name: f[name] for name in f.files}
        except FileNotFoundError:
            raise ValueError(f"{path}: no such library file") from None
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
            raise ValueError(f"{path}: not a readable library file (truncated or corrupt?): {e}") \
                from None

        def need(name):
            if name not in data:
                raise ValueError(f"{path}: {name}: missing")
            return data[name]

        try:
            meta = json.loads(need("meta").tobytes().decode())
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise ValueError(f"{path}: meta: not valid JSON ({e})") from None
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            raise ValueError(f"{path}: format: expected {FORMAT!r}, got "
                             f"{meta.get('format') if isinstance(meta, dict) else meta!r}")
        if meta.get("schema_version") != SCHEMA_VERSION:
            raise ValueError(f"{path}: schema_version: expected {SCHEMA_VERSION}, got "
                             f"{meta.get('schema_version')!r}")
        for name in ("k", "k_choices", "validation_mse", "weights", "encoders_identity", "scales",
                     "scales_exact", "search"):
            if name not in meta:
                raise ValueError(f"{path}: meta: {name}: missing")
        actions = need("actions")
        N = len(actions)
        expected = {"R_ref": (3, 3), "pose_part_scales": (2,), "actions": (N, ACTION_SIZE),
                    "trajectory_ids": (N,), "serials": (N,)}
        keys, projections = {}, {}
        for m in MODALITIES:
            keys[m] = need(f"{m}_keys")
            D = keys[m].shape[1] if keys[m].ndim == 2 else -1
            basis = need(f"{m}_basis")
            r = basis.shape[1] if basis.ndim == 2 else -1
            expected.update({f"{m}_keys": (N, D), f"{m}_mean": (D,), f"{m}_basis": (D, r),
                             f"{m}_projected": (N, r + 1)})
            projections[m] = _Projection(need(f"{m}_mean"), basis, need(f"{m}_projected"))
        for name, shape in expected.items():
            a = need(name)
            if a.shape != shape or min(shape) < 1:
                raise ValueError(f"{path}: {name}: expected shape {shape}, got {a.shape}")
            if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
                raise ValueError(f"{path}: {name}: contains NaN or infinite values")
        if keys["pose"].shape[1] != POSE_SIZE:
            raise ValueError(f"{path}: pose_keys: expected {POSE_SIZE} columns, got "
                             f"{keys['pose'].shape[1]}")
        try:
            library = cls(keys=keys, scales={m: float(meta["scales"][m]) for m in MODALITIES},
                          scales_exact={m: bool(meta["scales_exact"][m]) for m in MODALITIES},
                          R_ref=need("R_ref"), pose_part_scales=need("pose_part_scales"),
                          projections=projections, actions=actions,
                          trajectory_ids=need("trajectory_ids"), serials=need("serials"),
                          k=meta["k"], k_choices=meta["k_choices"],
                          validation_mse={int(c): float(v) for c, v in
                                          meta["validation_mse"].items()},
                          weights=meta["weights"], encoders_identity=meta["encoders_identity"],
                          search=meta["search"])
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"{path}: meta: {e}") from None
        if encoders is not None:
            library.check_encoders(encoders, where=str(path))
        return library
