"""A dataset's summary (`mimictouch dataset info`), read without loading images or audio."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

from mimictouch_drake.data.dataset_reading import file_version, open_dataset
from mimictouch_drake.data.schema import (ARRAY_FIELDS, AUDIO_INDEX, AUDIO_WINDOW_ATTR,
                                          TACTILE_INDEX, DatasetError, read_attr)


def _single_or_list(values):
    distinct = sorted(set(values))
    if not distinct:
        return None
    return distinct[0] if len(distinct) == 1 else distinct


def dataset_info(path: str | Path) -> dict:
    """A summary without loading images or audio: counts, rates, window size, sources and outcomes.

    `rate_hz`, `audio_rate_hz` and `audio_window_samples` are single numbers when every trajectory
    agrees, sorted lists of the distinct values when they differ, and None for an empty dataset."""
    path = Path(path)
    samples, rates, audio_rates, windows = 0, [], [], []
    by_source, by_outcome = Counter(), Counter()
    with open_dataset(path) as f:
        group, version = f["trajectories"], file_version(f)
        indexed = {"tactile": TACTILE_INDEX, "audio": AUDIO_INDEX} if version >= 2 else {}
        for name in sorted(group.keys()):
            g, where = group[name], f"{path}: trajectory {name}"
            lengths = {}
            for field_name in ARRAY_FIELDS:
                if field_name not in g and indexed.get(field_name) in g:
                    field_name = indexed[field_name]  # the indexed layout
                if field_name not in g:
                    raise DatasetError(f"{where}: {field_name}: missing")
                lengths[field_name] = g[field_name].shape[0] if g[field_name].ndim else None
            if len(set(lengths.values())) != 1:
                raise DatasetError(f"{where}: lengths differ between fields: {lengths}")
            if "audio" in g:
                if g["audio"].ndim != 2:
                    raise DatasetError(f"{where}: audio: expected (T, W), got {g['audio'].shape}")
                window = int(g["audio"].shape[1])
            else:
                window = read_attr(g, AUDIO_WINDOW_ATTR, where)
                if isinstance(window, bool) or not isinstance(window, int) or window < 1:
                    raise DatasetError(f"{where}: {AUDIO_WINDOW_ATTR}: expected a positive number "
                                       f"of samples, got {window!r}")
            samples += lengths["time"]
            windows.append(window)
            rates.append(float(read_attr(g, "rate_hz", where)))
            audio_rates.append(float(read_attr(g, "audio_rate_hz", where)))
            by_source[read_attr(g, "source", where)] += 1
            by_outcome[read_attr(g, "outcome", where)] += 1
        count = len(group)
    return {"trajectories": count, "samples": samples, "rate_hz": _single_or_list(rates),
            "audio_window_samples": _single_or_list(windows),
            "audio_rate_hz": _single_or_list(audio_rates),
            "by_source": dict(sorted(by_source.items())), "by_outcome": dict(sorted(by_outcome.items()))}


def demo_seeds(path: str | Path, *, source: str, scenario: str) -> list[int]:
    """The seeds of the `source` demos of `scenario` in the dataset (sorted; [] for no file)."""
    path = Path(path)
    if not path.exists():
        return []
    seeds = []
    with open_dataset(path) as f:
        for name, g in sorted(f["trajectories"].items()):
            where = f"{path}: trajectory {name}"
            if read_attr(g, "source", where) == source and read_attr(g, "scenario", where) == scenario:
                seeds.append(int(read_attr(g, "seed", where)))
    return sorted(seeds)


def verify_dataset(path: str | Path) -> dict:
    """Reads every array of every trajectory, so that each checksum is checked (a dataset's whole
    file, where reading a trajectory checks only what it loads). Returns the counts and the
    problems: `corrupt` lists "trajectory NAME: field: what failed", `unprotected` the arrays
    written without a checksum (by versions before checksums; their bytes cannot be checked)."""
    import h5py

    path = Path(path)
    counts = {"trajectories": 0, "arrays": 0, "bytes": 0}
    corrupt, unprotected = [], []
    with open_dataset(path) as f:
        for name, group in sorted(f["trajectories"].items()):
            counts["trajectories"] += 1
            arrays = []
            group.visititems(lambda key, item: arrays.append((key, item))
                             if isinstance(item, h5py.Dataset) else None)
            for key, array in arrays:
                counts["arrays"] += 1
                if array.size and not array.fletcher32:
                    unprotected.append(f"trajectory {name}: {key}")
                try:
                    counts["bytes"] += array[()].nbytes
                except (OSError, ValueError, RuntimeError) as e:
                    corrupt.append(f"trajectory {name}: {key}: {str(e).splitlines()[0]}")
    return {**counts, "corrupt": corrupt, "unprotected": unprotected, "ok": not corrupt}
