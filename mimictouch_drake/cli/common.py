"""What every command shares: the scenario arguments, --json, the encoders argument, and where
episodes run (--backend, --ray_address)."""

from __future__ import annotations

import argparse
import json
import math
from typing import TYPE_CHECKING

from mimictouch_drake import INSERTION_SCENARIOS
from mimictouch_drake.scenario import LoadScenario, Scenario

if TYPE_CHECKING:
    from mimictouch_drake.backends.backend import Backend

ENCODERS_HELP = ("the encoder checkpoint directory (mimictouch train-encoders), or "
                 "random-<profile>-<seed> (e.g. random-cpu-0) for randomly initialized encoders, "
                 "for quick runs")


def add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    """--scenario_file, --scenario_name, --scenario_text and --graphviz."""
    parser.add_argument("--scenario_file", default=str(INSERTION_SCENARIOS),
                        help="YAML file of named scenarios (default: diagrams/insertion.yaml)")
    parser.add_argument("--scenario_name", default="Default",
                        help="scenario to load from the file (default: Default)")
    parser.add_argument("--scenario_text", default="{}",
                        help="YAML applied on top of the named scenario, e.g. '{start: {seed: 3}}'")
    parser.add_argument("--graphviz", metavar="FILE",
                        help="also write the diagram's Graphviz picture (.svg, .png or .dot)")


def load_scenario(args: argparse.Namespace) -> Scenario:
    """The scenario the arguments of `add_scenario_arguments` name."""
    return LoadScenario(filename=args.scenario_file, scenario_name=args.scenario_name,
                        scenario_text=args.scenario_text)


def add_backend_arguments(parser: argparse.ArgumentParser) -> None:
    """--backend and --ray_address: where the command's episodes run."""
    parser.add_argument("--backend", choices=["local", "ray"], default="local",
                        help="where episodes run: local (default: worker processes on this "
                             "machine) or ray (Ray actors: README, Running on a cluster)")
    parser.add_argument("--ray_address", metavar="ADDRESS",
                        help="with --backend ray: the cluster to join (host:port, or auto for "
                             "the one `ray start` made; default: start a local Ray instance)")


def open_backend(args: argparse.Namespace) -> Backend:
    """The backend that --backend and --ray_address name (use it in a `with`)."""
    from mimictouch_drake.backends.factory import MakeBackend

    return MakeBackend(args.backend, address=args.ray_address)


def add_run_folder_arguments(parser: argparse.ArgumentParser, *, quick_help: str) -> None:
    """--out, --quick, --seed and --processes of the commands that run a resumable chain of stages
    into one folder (`pipeline`, `paper`)."""
    parser.add_argument("--out", required=True, help="folder for every stage's output and "
                        "report.md (a run resumes from what is there)")
    parser.add_argument("--quick", action="store_true", help=quick_help)
    parser.add_argument("--seed", type=int, default=0, help="seed of the demos, the training and "
                        "the first rollout")
    parser.add_argument("--processes", type=int, help="demo, rollout and episode workers "
                        "(default: one per core, or per CPU of the Ray cluster)")


def add_json_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print a JSON summary as the last line")


def print_json(args: argparse.Namespace, summary: dict) -> None:
    """The command's summary as one JSON line, when --json was given."""
    if args.json:
        print(json.dumps(summary))


def positive_seconds(text: str) -> float:
    """An argparse type: a finite duration > 0 s (nan would simulate nothing, inf forever)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds > 0, got {text!r}")
    return value
