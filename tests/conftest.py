"""Shared pytest configuration for the mimictouch_drake tests."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCENARIO_FILE = ROOT / "diagrams" / "insertion.yaml"


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "slow: takes more than about 10 s of wall time (still runs by default; "
        "deselect with -m 'not slow')")


@pytest.fixture(scope="session")
def scenario_file() -> Path:
    return SCENARIO_FILE


@pytest.fixture(scope="session")
def quick_pipeline(tmp_path_factory) -> Path:
    """The folder of `mimictouch pipeline --quick --out <folder> --json`, run as the README's
    first command runs it, once per session: test_pipeline.py checks it, and test_paper.py runs
    `paper --quick` in its parent, whose pipeline stage (the same quick size) it is. In place,
    not copied: a rollout CSV's journal names the files it read by path."""
    from mimictouch_drake.cli import main

    out = tmp_path_factory.mktemp("paper") / "pipeline"
    assert main(["pipeline", "--quick", "--out", str(out), "--json"]) == 0
    return out


@pytest.fixture(autouse=True)
def memq_only(monkeypatch):
    """Every LCM a test opens is in-process (memq://): nothing leaves this machine."""
    from mimictouch_drake.hardware import lcm_bus

    real = lcm_bus.DrakeLcm

    def checked(url):
        assert url.startswith("memq://"), f"a test opened LCM on {url}"
        return real(url)

    monkeypatch.setattr(lcm_bus, "DrakeLcm", checked)
