"""The demonstration library: normalization, distances, neighbours, k selection, files."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.distance import cdist, pdist
from scipy.spatial.transform import Rotation

from mimictouch_drake.learning.action_mse import normalized_action_mse
from mimictouch_drake.policies.knn import search as knn_search
from mimictouch_drake.policies.knn.distances import k_smallest
from mimictouch_drake.policies.knn.keys import (chordal_mean_rotation, max_pairwise_distance,
                                                pose_features, tilt_vectors)
from mimictouch_drake.policies.knn.library import DemoLibrary


def _trajectory_keys(n_traj=6, T=30, dim=24, seed=0):
    """Embeddings that drift smoothly along each trajectory (as encoder features of a demo do),
    poses near a peg pointing down, and actions."""
    rng = np.random.default_rng(seed)
    maps = rng.standard_normal((2, 5, dim))
    parts = {n: [] for n in ("tactile", "audio", "X_WE", "actions", "trajectory_ids", "serials")}
    for t in range(n_traj):
        z = np.cumsum(rng.standard_normal((T, 5)) * 0.3, axis=0)
        parts["tactile"].append(np.tanh(z @ maps[0]) + 0.05 * rng.standard_normal((T, dim)))
        parts["audio"].append(np.tanh(z[:, ::-1] @ maps[1]) + 0.05 * rng.standard_normal((T, dim)))
        X = np.tile(np.eye(4), (T, 1, 1))
        X[:, :3, :3] = (Rotation.from_rotvec(rng.normal(0, 0.05, (T, 3)))
                        * Rotation.from_euler("x", np.pi)).as_matrix()
        X[:, :3, 3] = [0.5, 0.0, 0.3] + np.cumsum(rng.normal(0, 0.002, (T, 3)), axis=0)
        parts["X_WE"].append(X)
        parts["actions"].append(rng.normal(0, 0.002, (T, 6)))
        parts["trajectory_ids"].append(np.full(T, 10 + t))
        parts["serials"].append(np.arange(T))
    keys = {n: np.concatenate(p) for n, p in parts.items()}
    keys["tactile"] = keys["tactile"].astype(np.float32)
    keys["audio"] = keys["audio"].astype(np.float32)
    return keys


@pytest.fixture(scope="module")
def keys():
    return _trajectory_keys()


@pytest.fixture(scope="module")
def library(keys):
    # search_rank below the embedding size, so the faiss search's projection is a real truncation.
    return DemoLibrary.from_keys(**keys, k=3, search_rank=6, encoders_identity="enc-a")


def _queries(keys, n, seed, noise=0.3):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        i, j = rng.integers(len(keys["actions"]), size=2)
        yield (keys["tactile"][i] + rng.normal(0, noise, keys["tactile"].shape[1]),
               keys["audio"][j] + rng.normal(0, noise, keys["audio"].shape[1]),
               keys["X_WE"][i if rng.random() < 0.7 else j])


def test_each_input_has_largest_pairwise_distance_one(library):
    for m in ("tactile", "audio", "pose"):
        assert pdist(library.normalized_keys(m).astype(np.float64)).max() == pytest.approx(1.0, abs=1e-6)
        assert library.scales_exact[m]


def test_k1_on_an_identical_key_returns_its_own_action_exactly(keys):
    lib = DemoLibrary.from_keys(**keys, k=1)
    for i in (0, 17, len(lib) - 1):
        for method in ("numpy", "faiss"):
            action, serials, ids = lib.query(keys["tactile"][i], keys["audio"][i], keys["X_WE"][i],
                                             method=method)
            np.testing.assert_array_equal(action, keys["actions"][i])
            assert serials.tolist() == [keys["serials"][i]]
            assert ids.tolist() == [keys["trajectory_ids"][i]]


def test_prediction_is_softmax_weighted_mean_of_weighted_sum_of_distances(keys):
    w = np.array([0.7, 1.3, 0.4])
    lib = DemoLibrary.from_keys(**keys, k=4, weights=w)
    # The normalized keys made independently: pose = [p / s_p, rotvec(R_ref^T R) / s_r], each input
    # divided by its diameter.
    R_ref = chordal_mean_rotation(keys["X_WE"][:, :3, :3])
    pose = pose_features(keys["X_WE"], R_ref)
    part = np.repeat([pdist(pose[:, :3]).max(), pdist(pose[:, 3:]).max()], 3)
    raw = {"tactile": keys["tactile"].astype(np.float64), "audio": keys["audio"].astype(np.float64),
           "pose": pose / part}
    for yT, yA, X in _queries(keys, 5, seed=3):
        q = {"tactile": yT[None], "audio": yA[None], "pose": pose_features(X[None], R_ref) / part}
        d = sum(wm * cdist(q[m] / pdist(raw[m]).max(), raw[m] / pdist(raw[m]).max())[0]
                for wm, m in zip(w, ("tactile", "audio", "pose")))
        nearest = np.argsort(d, kind="stable")[:4]
        weights = np.exp(-d[nearest]) / np.exp(-d[nearest]).sum()
        action, serials, _ = lib.query(yT, yA, X)
        np.testing.assert_allclose(action, weights @ keys["actions"][nearest], rtol=1e-5, atol=1e-9)
        assert serials.tolist() == keys["serials"][nearest].tolist()


@pytest.fixture(scope="module")
def large():
    """More keys than the faiss search's first candidate sets (256), so that its bounds decide."""
    keys = _trajectory_keys(n_traj=50, T=40, seed=1)
    return keys, DemoLibrary.from_keys(**keys, k=3, search_rank=6)


@pytest.mark.parametrize("weights", [(1, 1, 1), (0, 0, 1), (1, 0, 1), (0, 1, 1), (2.0, 0.5, 0.1),
                                     (1, 1, 0)])
def test_numpy_and_faiss_give_identical_neighbours(large, weights, monkeypatch):
    keys, library = large
    lib = library.with_weights(weights, k=5)
    final_at_first = []  # whether the candidates' bound settled each query
    rerank = knn_search.rerank

    def counted(exact, k, rows, lower, kth=np.inf, chunk=16):
        final_at_first.append(kth == np.inf)
        return rerank(exact, k, rows, lower, kth, chunk)

    monkeypatch.setattr(knn_search, "rerank", counted)
    for noise in (0.05, 0.5, 3.0):
        for yT, yA, X in _queries(keys, 15, seed=int(10 * noise)):
            q = lib.query_keys(yT, yA, X)
            a, da = lib.neighbours(q, method="numpy")
            b, db = lib.neighbours(q, method="faiss")
            np.testing.assert_array_equal(a, b)
            np.testing.assert_array_equal(da, db)
    if weights == (1, 1, 1):  # both ways of settling a query were taken
        assert any(final_at_first) and not all(final_at_first)


def test_numpy_and_faiss_agree_on_ties(keys):
    # Every key twice: each neighbour has an exact twin, which both searches order by index.
    doubled = {n: np.concatenate([v, v]) for n, v in keys.items()}
    lib = DemoLibrary.from_keys(**doubled, k=6, search_rank=6)
    for yT, yA, X in _queries(keys, 10, seed=5):
        q = lib.query_keys(yT, yA, X)
        a, _ = lib.neighbours(q, method="numpy")
        b, _ = lib.neighbours(q, method="faiss")
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a[1::2], a[0::2] + len(keys["actions"]))  # twins, lower first


def test_zero_weight_ignores_that_input(library, keys):
    rng = np.random.default_rng(7)
    yT, yA, X = next(_queries(keys, 1, seed=8))
    other_audio = rng.normal(0, 5.0, yA.shape)
    no_audio = library.with_weights((1, 0, 1))
    a1 = no_audio.query(yT, yA, X)
    a2 = no_audio.query(yT, other_audio, X)
    np.testing.assert_array_equal(a1[0], a2[0])
    np.testing.assert_array_equal(a1[1], a2[1])
    # With the audio weighed in, the same change moves the answer.
    b1, b2 = library.query(yT, yA, X), library.query(yT, other_audio, X)
    assert not np.array_equal(b1[0], b2[0])

    pose_only = library.with_weights((0, 0, 1))
    c1 = pose_only.query(yT, yA, X)
    c2 = pose_only.query(rng.normal(0, 5.0, yT.shape), other_audio, X)
    np.testing.assert_array_equal(c1[0], c2[0])


def test_k_is_chosen_by_leave_one_trajectory_out_mse(keys):
    lib = DemoLibrary.from_keys(**keys, k=(1, 4, 9))
    assert set(lib.validation_mse) == {1, 4, 9}
    assert lib.k == min(lib.validation_mse, key=lib.validation_mse.get)
    # k = 1 by brute force: each key's action from the nearest key of another trajectory.
    d = sum(cdist(lib.normalized_keys(m).astype(np.float64), lib.normalized_keys(m).astype(np.float64))
            for m in ("tactile", "audio", "pose"))
    ids = keys["trajectory_ids"]
    d[ids[:, None] == ids[None, :]] = np.inf
    predicted = keys["actions"][np.argmin(d, axis=1)]
    expected = normalized_action_mse(predicted, keys["actions"], keys["actions"].min(0),
                                     keys["actions"].max(0))
    assert lib.validation_mse[1] == pytest.approx(expected, rel=1e-9)


def test_k_selection_needs_two_trajectories(keys):
    one = {n: v[:30] for n, v in keys.items()}
    with pytest.raises(ValueError, match="at least 2 trajectories"):
        DemoLibrary.from_keys(**one, k=(1, 3))


def test_rotation_key_has_no_wrap_around():
    # Roll pi - 0.01 and -pi + 0.01 are 0.02 rad apart; a roll-pitch-yaw key would put them 2 pi apart.
    R = Rotation.from_euler("x", np.array([[np.pi - 0.01], [-np.pi + 0.01], [np.pi - 0.2]])).as_matrix()
    f = pose_features(np.stack([np.block([[r, np.zeros((3, 1))], [np.zeros((1, 3)), 1]]) for r in R]),
                      chordal_mean_rotation(R))
    assert np.linalg.norm(f[0, 3:] - f[1, 3:]) == pytest.approx(0.02, abs=1e-6)
    assert np.linalg.norm(f[0, 3:] - f[2, 3:]) == pytest.approx(0.19, abs=1e-3)


def test_large_library_diameter_approximation_error(keys):
    for m in ("tactile", "audio"):
        X = keys[m]
        exact, is_exact = max_pairwise_distance(X)
        approx, approx_exact = max_pairwise_distance(X, exact_limit=10)
        assert is_exact and not approx_exact
        assert exact == pytest.approx(pdist(X.astype(np.float64)).max(), rel=1e-9)
        assert exact / 2 <= approx <= exact * (1 + 1e-12)
        assert approx >= 0.97 * exact


def test_save_load_round_trip_and_encoder_identity(library, keys, tmp_path):
    path = library.save(tmp_path / "lib.npz")
    assert [p.name for p in tmp_path.iterdir()] == ["lib.npz"]

    class Enc:
        identity, tactile_dim, audio_dim = "enc-a", 24, 24

    loaded = DemoLibrary.load(path, encoders=Enc())
    assert (loaded.k, loaded.encoders_identity) == (library.k, "enc-a")
    for yT, yA, X in _queries(keys, 5, seed=11):
        for a, b in zip(library.query(yT, yA, X), loaded.query(yT, yA, X)):
            np.testing.assert_array_equal(a, b)

    Enc.identity = "enc-b"
    with pytest.raises(ValueError, match="enc-a.*enc-b"):
        DemoLibrary.load(path, encoders=Enc())
    (tmp_path / "bad.npz").write_bytes(path.read_bytes()[:1000])
    with pytest.raises(ValueError, match="bad.npz"):
        DemoLibrary.load(tmp_path / "bad.npz")


def test_bad_input_is_named(library, keys):
    with pytest.raises(ValueError, match="weights"):
        library.with_weights((0, 0, 0))
    with pytest.raises(ValueError, match="audio query"):
        library.query(keys["tactile"][0], np.zeros(5), keys["X_WE"][0])
    with pytest.raises(ValueError, match="k"):
        DemoLibrary.from_keys(**keys, k=10_000)
    with pytest.raises(ValueError, match="tactile"):
        DemoLibrary.from_keys(**{**keys, "tactile": keys["tactile"][:5]}, k=1)


def test_tilt_vectors_are_the_swing_of_z_and_ignore_the_twist():
    rng = np.random.default_rng(1)
    axis = rng.normal(size=(300, 3))
    axis[:, 2] = 0.0
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    swing = axis * rng.uniform(0.0, 3.0, size=(300, 1))  # rotations about horizontal axes
    twist = Rotation.from_rotvec(np.outer(rng.uniform(-np.pi, np.pi, 300), [0, 0, 1]))
    R = (Rotation.from_rotvec(swing) * twist).as_matrix()  # twist about z first, then the swing
    np.testing.assert_allclose(tilt_vectors(R), swing, atol=1e-9)
    # The length is the angle between z and the rotated z, whatever the twist.
    angle = np.arccos(np.clip(R[:, 2, 2], -1, 1))
    np.testing.assert_allclose(np.linalg.norm(tilt_vectors(R), axis=1), angle, atol=1e-9)
    np.testing.assert_allclose(tilt_vectors(twist.as_matrix()), 0.0, atol=1e-12)
    small = Rotation.from_rotvec([[1e-9, 0, 0], [0, 0, 0]]).as_matrix()
    np.testing.assert_allclose(tilt_vectors(small), [[1e-9, 0, 0], [0, 0, 0]], atol=1e-15)


def test_k_smallest_orders_ties_by_index():
    rng = np.random.default_rng(3)
    for _ in range(50):
        d = rng.integers(0, 6, size=40).astype(np.float64)  # many ties, also at the k-th
        k = int(rng.integers(1, 41))
        indices, distances = k_smallest(d, k)
        expected = np.lexsort((np.arange(len(d)), d))[:k]
        np.testing.assert_array_equal(indices, expected)
        np.testing.assert_array_equal(distances, d[expected])


def _rewrite(path, out, **changes):
    """A copy of the library file `path` at `out` with arrays replaced (None: removed)."""
    with np.load(path) as f:
        arrays = {name: f[name] for name in f.files}
    for name, value in changes.items():
        if value is None:
            del arrays[name]
        else:
            arrays[name] = value
    np.savez(out, **arrays)
    return out


def test_library_file_fields_are_checked(library, tmp_path):
    path = library.save(tmp_path / "lib.npz")
    with np.load(path) as f:
        meta = json.loads(f["meta"].tobytes())
    old = np.frombuffer(json.dumps({**meta, "schema_version": 1}).encode(), np.uint8)
    bad = {"schema_version": {"meta": old},
           "audio_basis: missing": {"audio_basis": None},
           r"tactile_projected: expected shape \(180, 7\)": {
               "tactile_projected": np.zeros((180, 5), np.float32)},
           "actions: contains NaN": {"actions": np.full((180, 6), np.nan)}}
    for message, changes in bad.items():
        with pytest.raises(ValueError, match=f"bad.npz: {message}"):
            DemoLibrary.load(_rewrite(path, tmp_path / "bad.npz", **changes))


def test_a_pose_part_that_never_varies_keeps_unit_scale_not_its_rounding():
    """Every key with one orientation: the rotation features differ by rounding alone (~1e-16),
    which must not become the scale that divides them."""
    keys = _trajectory_keys(n_traj=3, T=10)
    turns = 2 * np.pi * np.arange(len(keys["X_WE"]))  # one rotation, rounded differently
    keys["X_WE"][:, :3, :3] = Rotation.from_euler(
        "xyz", np.stack([np.pi + 0.3 + turns, np.full_like(turns, 0.2), 0.7 - turns], 1)).as_matrix()
    lib = DemoLibrary.from_keys(**keys, k=3, search_rank=6)
    assert lib.pose_part_scales[1] == 1.0 and lib.pose_part_scales[0] > 0.001
    q = lib.query_keys(keys["tactile"][0], keys["audio"][0], keys["X_WE"][0])
    assert np.abs(q["pose"][3:]).max() < 1e-6  # the query's tilt features stay rounding-sized
