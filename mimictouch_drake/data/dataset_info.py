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
