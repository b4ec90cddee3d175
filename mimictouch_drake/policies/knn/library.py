"""The demonstration library and its nearest-neighbour action prediction (VINN, as MimicTouch extends it).

A `DemoLibrary` holds one key per aligned demonstration sample (tactile embedding, audio embedding,
pose features: `keys.py`), each input normalized so that its largest pairwise distance in the
library is 1, with the sample's 6D action, its trajectory id and its serial number.

Distance and prediction
-----------------------
As the paper, the distance of a query to a key is the weighted sum of the three per-input
Euclidean distances (`distances.py`, computed the same way for every search); a weight of 0
removes that input (the modality ablation: pose only, T, A, T+A). The k nearest keys (ties broken
by the lower key index) are weighted by softmax(-distance), without a temperature as in VINN, and
their actions averaged. k is chosen from a list by leave-one-trajectory-out validation MSE
(`validation.py`).

Search
------
Two exact methods that give the same neighbours (the same indices in the same order and the same
distances, bit for bit):

* ``numpy``: the exact distance to every key, then the k smallest by (distance, index)
  (`distances.py`);
* ``faiss``: candidates from faiss indexes of projected keys, with bounds that make the answer
  exact (`search.py`); only a few full keys are read per query.

``auto`` uses numpy for libraries of up to 256 keys and faiss above.

The library is saved and loaded with `file.py` (atomically, every field validated, and with the
identity of the encoders the keys were made with).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mimictouch_drake.learning.action_mse import ACTION_SIZE, action_range
from mimictouch_drake.policies.knn.distances import k_smallest, weighted_distances
from mimictouch_drake.policies.knn.file import read_library_file, write_library_file
from mimictouch_drake.policies.knn.keys import (MODALITIES, as_poses, chordal_mean_rotation,
                                                max_pairwise_distance, pose_features,
                                                weights_vector)
from mimictouch_drake.policies.knn.search import FaissSearch, Projection
from mimictouch_drake.policies.knn.validation import choose_k, leave_one_trajectory_out_mse

if TYPE_CHECKING:
    from pydrake.math import RigidTransform

    from mimictouch_drake.data.trajectory import Trajectory
    from mimictouch_drake.learning.encoders import Encoders

DEFAULT_K_CHOICES = (1, 2, 3, 5, 8, 13, 20)
SEARCH_METHODS = ("auto", "numpy", "faiss")
_NUMPY_UP_TO = 256  # `auto` searches libraries of up to this many keys with numpy


class DemoLibrary:
    """Keys, actions, normalization and k of a demonstration library (see the module docstring).

    Make one with `build` (from trajectories and encoders), `from_keys` (from embeddings already
    computed) or `load`. `faiss_search`, when given, is a `FaissSearch` of these `projections` to
    share (its indexes do not depend on the weights: `with_weights`)."""

    def __init__(self, *, keys: dict, scales: dict, R_ref: np.ndarray,
                 pose_part_scales: np.ndarray, projections: dict, actions: np.ndarray,
                 trajectory_ids: np.ndarray, serials: np.ndarray, k: int,
                 k_choices: Sequence[int], validation_mse: dict[int, float],
                 weights: np.ndarray | Sequence[float] | dict[str, float],
                 encoders_identity: str, scales_exact: dict, rate_hz: float,
                 search: str = "auto", faiss_search: FaissSearch | None = None):
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz: the demonstrations' rate must be > 0 Hz, got {rate_hz}")
        self.rate_hz = float(rate_hz)
        self._keys = {m: np.ascontiguousarray(keys[m], dtype=np.float32) for m in MODALITIES}
        self.scales = scales
        self.scales_exact = scales_exact
        self.R_ref = np.asarray(R_ref, dtype=np.float64)
        self.pose_part_scales = np.asarray(pose_part_scales, dtype=np.float64)
        self._pose_divisor = np.repeat(self.pose_part_scales, 3)
        self.actions = np.asarray(actions, dtype=np.float64)
        self.trajectory_ids = np.asarray(trajectory_ids, dtype=np.int64)
        self.serials = np.asarray(serials, dtype=np.int64)
        self.k = int(k)
        self.k_choices = tuple(int(c) for c in k_choices)
        self.validation_mse = dict(validation_mse)
        self.weights = weights_vector(weights)
        self._active = [(m, float(w)) for m, w in zip(MODALITIES, self.weights) if w > 0]
        self.encoders_identity = str(encoders_identity)
        if search not in SEARCH_METHODS:
            raise ValueError(f"search: expected one of {list(SEARCH_METHODS)}, got {search!r}")
        self.search = search
        self.action_low, self.action_high = action_range(self.actions)
        self._faiss = faiss_search if faiss_search is not None else FaissSearch(projections)
        self._dims = {m: self._keys[m].shape[1] for m in MODALITIES}
        N = len(self.actions)
        if not 1 <= self.k <= N:
            raise ValueError(f"k: expected 1 <= k <= {N} (the number of keys), got {self.k}")

    # Construction ---------------------------------------------------------------------------

    @classmethod
    def from_keys(cls, *, tactile: np.ndarray, audio: np.ndarray,
                  X_WE: np.ndarray | RigidTransform, actions: np.ndarray,
                  trajectory_ids: np.ndarray, serials: np.ndarray,
                  k: int | Sequence[int] = DEFAULT_K_CHOICES,
                  weights: np.ndarray | Sequence[float] | dict[str, float] = (1.0, 1.0, 1.0),
                  encoders_identity: str = "", rate_hz: float = 15.0,
                  search: str = "auto", search_rank: int = 32, exact_limit: int = 4096,
                  seed: int = 0) -> "DemoLibrary":
        """A library from (N, tactile_dim) and (N, audio_dim) embeddings, (N, 4, 4) poses, (N, 6)
        actions, (N,) trajectory ids and serial numbers, from demonstrations at `rate_hz` (each
        action is the motion of one 1/rate_hz step). `k` is one k or a list to choose from by
        validation MSE.

        `search_rank` is the rank of the faiss search's projections (`search.py`); any rank
        gives the same neighbours. 32 rather than 64 reads half the basis per query: 0.35 instead
        of 0.43 ms for 1,500 synthetic keys of 2 x 2048 dimensions, the same time for 100,000 and
        for a 792-key library of 2 x 512 (whose embeddings hold 99% of their variance in 42
        dimensions or fewer), with 10 to 20% more exact distances."""
        X = as_poses(X_WE, "X_WE")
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
        weights = weights_vector(weights)

        R_ref = chordal_mean_rotation(X[:, :3, :3])
        pose = pose_features(X, R_ref)
        part_scales = np.array([max_pairwise_distance(pose[:, s], exact_limit=exact_limit)[0]
                                for s in (slice(0, 3), slice(3, 6))])
        # a part that never varies (every pose the same orientation, say) differs by rounding
        # alone: 1e-16 would blow its distances up to 1e15
        part_scales[part_scales < 1e-9] = 1.0
        raw["pose"] = pose / np.repeat(part_scales, 3)

        keys, scales, exact, projections = {}, {}, {}, {}
        for m in MODALITIES:
            scale, exact[m] = max_pairwise_distance(raw[m], exact_limit=exact_limit)
            scales[m] = scale if scale > 0 else 1.0
            keys[m] = np.ascontiguousarray(np.asarray(raw[m], np.float32) / np.float32(scales[m]))
            projections[m] = Projection.fit(keys[m], search_rank, seed)

        k_choices = (int(k),) if np.isscalar(k) else tuple(int(c) for c in k)
        if not k_choices or min(k_choices) < 1 or max(k_choices) > N:
            raise ValueError(f"k: expected values from 1 to {N} (the number of keys), got {k!r}")
        library = cls(keys=keys, scales=scales, scales_exact=exact, R_ref=R_ref,
                      pose_part_scales=part_scales, projections=projections, actions=fields[
                          "actions"][0], trajectory_ids=fields["trajectory_ids"][0],
                      serials=fields["serials"][0], k=k_choices[0], k_choices=k_choices,
                      validation_mse={}, weights=weights, encoders_identity=encoders_identity,
                      rate_hz=rate_hz, search=search)
        if len(k_choices) > 1:
            library.validation_mse = leave_one_trajectory_out_mse(
                {m: library._keys[m] for m, _ in library._active}, dict(library._active),
                library.trajectory_ids, library.actions, k_choices, library.predict)
            library.k = choose_k(library.validation_mse)
        return library

    @classmethod
    def build(cls, trajectories: Iterable[Trajectory], encoders: Encoders, *,
              k: int | Sequence[int] = DEFAULT_K_CHOICES,
              weights: np.ndarray | Sequence[float] | dict[str, float] = (1.0, 1.0, 1.0),
              trajectory_ids: Sequence[int] | None = None, rate_hz: float | None = None,
              progress: bool = False, **options: int | str) -> "DemoLibrary":
        """A library from `mimictouch_drake.data.dataset.Trajectory`s, embedding each sample's tactile
        frame and audio window with `encoders` (`Encoders.embed_tactile` / `embed_audio`).
        `trajectory_ids` (default 0, 1, ...) names each trajectory, e.g. its index in the dataset.
        All trajectories must have the same rate (the library's `rate_hz`; given, the rate they
        must have): an action is the motion of one step, so mixing rates would mix step lengths."""
        trajectories = list(trajectories)
        if not trajectories:
            raise ValueError("build: no trajectories to build a library from")
        ids = list(range(len(trajectories))) if trajectory_ids is None else list(trajectory_ids)
        if len(ids) != len(trajectories):
            raise ValueError(f"trajectory_ids: {len(ids)} ids for {len(trajectories)} trajectories")
        by_rate: dict[float, list] = {}
        for tid, traj in zip(ids, trajectories):
            by_rate.setdefault(float(traj.rate_hz), []).append(tid)
        if len(by_rate) > 1:
            listed = "; ".join(f"{rate:g} Hz: trajectories {named[:8]}"
                               + (" ..." if len(named) > 8 else "")
                               for rate, named in sorted(by_rate.items()))
            raise ValueError(f"build: the trajectories have different rates ({listed}); a library "
                             "holds demonstrations of one rate")
        (found,) = by_rate
        if rate_hz is not None and abs(found - rate_hz) > 1e-9 * rate_hz:
            raise ValueError(f"build: the trajectories are at {found:g} Hz, the library is for a "
                             f"{rate_hz:g} Hz policy (each action is one step: replayed at "
                             f"{rate_hz:g} Hz they would run {rate_hz / found:g} times as fast)")
        rate_hz = found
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
                             encoders_identity=encoders.identity, rate_hz=rate_hz, **options)

    def with_weights(self, weights: np.ndarray | Sequence[float] | dict[str, float],
                     k: int | None = None) -> "DemoLibrary":
        """The same keys with other weights (and k): for the modality ablation. Shares the arrays
        and the faiss indexes."""
        return DemoLibrary(keys=self._keys, scales=self.scales, scales_exact=self.scales_exact,
                           R_ref=self.R_ref, pose_part_scales=self.pose_part_scales,
                           projections=self.projections, actions=self.actions,
                           trajectory_ids=self.trajectory_ids, serials=self.serials,
                           k=self.k if k is None else k, k_choices=self.k_choices,
                           validation_mse=self.validation_mse, weights=weights,
                           encoders_identity=self.encoders_identity, rate_hz=self.rate_hz,
                           search=self.search, faiss_search=self._faiss)

    # Properties ------------------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self.actions)

    @property
    def dims(self) -> dict:
        return dict(self._dims)

    @property
    def num_trajectories(self) -> int:
        return len(np.unique(self.trajectory_ids))

    @property
    def projections(self) -> dict:
        """{input: `Projection`} of the faiss search."""
        return self._faiss.projections

    def normalized_keys(self, modality: str) -> np.ndarray:
        """The library's (N, dim) keys of one input after normalization (read-only view)."""
        view = self._keys[modality].view()
        view.flags.writeable = False
        return view

    # Queries -------------------------------------------------------------------------------

    def query_keys(self, y_T: np.ndarray, y_A: np.ndarray,
                   X_WE: np.ndarray | RigidTransform) -> dict:
        """A query's normalized inputs (float64), as the library's keys are made."""
        q = {}
        for name, y in (("tactile", y_T), ("audio", y_A)):
            v = np.asarray(y, dtype=np.float64).reshape(-1)
            if v.shape != (self._dims[name],) or not np.isfinite(v).all():
                raise ValueError(f"{name} query: expected {self._dims[name]} finite numbers, got "
                                 f"shape {v.shape}")
            q[name] = v / self.scales[name]
        q["pose"] = pose_features(X_WE, self.R_ref)[0] / self._pose_divisor / self.scales["pose"]
        return q

    def distances(self, q: dict, rows: np.ndarray | None = None) -> np.ndarray:
        """Exact weighted distances of the normalized query `q` to the keys `rows` (default all),
        as every search computes them (`distances.py`)."""
        return weighted_distances(self._keys, self._active,
                                  [q[m].astype(np.float32) for m, _ in self._active], rows)

    def neighbours(self, q: dict, k: int | None = None,
                   method: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The k nearest keys to the normalized query `q`: (indices (k,), distances (k,)), sorted
        by (distance, index), by `method` (default the library's `search`)."""
        k = self.k if k is None else int(k)
        method = method or self.search
        if method not in SEARCH_METHODS:
            raise ValueError(f"search: expected one of {list(SEARCH_METHODS)}, got {method!r}")
        if method == "auto":
            method = "numpy" if len(self) <= _NUMPY_UP_TO else "faiss"
        q32 = [q[m].astype(np.float32) for m, _ in self._active]
        if method == "numpy":
            return k_smallest(weighted_distances(self._keys, self._active, q32), k)
        return self._faiss.neighbours(
            q, k, self._active, lambda rows: weighted_distances(self._keys, self._active, q32, rows))

    def predict(self, indices: np.ndarray, distances: np.ndarray) -> np.ndarray:
        """softmax(-distance)-weighted mean of the neighbours' actions."""
        w = np.exp(-(np.asarray(distances) - np.min(distances)))
        return (w / w.sum()) @ self.actions[np.asarray(indices)]

    def query(self, y_T: np.ndarray, y_A: np.ndarray, X_WE: np.ndarray | RigidTransform, *,
              method: str | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(action (6,), neighbour serial numbers (k,), neighbour trajectory ids (k,)) for one
        observation: embeddings y_T and y_A and the end-effector pose X_WE ((4, 4) or a
        RigidTransform)."""
        indices, distances = self.neighbours(self.query_keys(y_T, y_A, X_WE), method=method)
        return self.predict(indices, distances), self.serials[indices], self.trajectory_ids[indices]

    # Files -------------------------------------------------------------------------------------

    def check_encoders(self, encoders: Encoders, where: str = "library") -> None:
        """Raises ValueError naming both identities when `encoders` are not the library's."""
        if encoders.identity != self.encoders_identity:
            raise ValueError(f"{where}: built with encoders {self.encoders_identity!r}, but the given "
                             f"encoders are {encoders.identity!r}; rebuild the library with them")
        for m, dim in (("tactile", encoders.tactile_dim), ("audio", encoders.audio_dim)):
            if dim != self._dims[m]:
                raise ValueError(f"{where}: {m} keys have {self._dims[m]} dimensions, the encoders "
                                 f"give {dim}")

    def save(self, path: Path | str) -> Path:
        """Writes the library to `path` (.npz) atomically (`file.py`)."""
        return write_library_file(self, path)

    @classmethod
    def load(cls, path: Path | str, encoders: Encoders | None = None) -> "DemoLibrary":
        """Reads and validates a library written by `save`; with `encoders`, also checks that the
        library was built with them (ValueError naming both identities otherwise)."""
        fields = read_library_file(path)
        try:
            library = cls(**fields)
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"{path}: meta: {e}") from None
        if encoders is not None:
            library.check_encoders(encoders, where=str(path))
        return library
