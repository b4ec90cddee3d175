"""The `mimictouch` command line, one module per command group.

  app.py       MakeParser and main (the `mimictouch` entry point; `python -m mimictouch_drake.cli`)
  common.py    what every command shares: the scenario arguments, --json, the encoders argument,
               --backend and --ray_address
  station.py   simulate, diagram, sim-driver
  demos.py     collect, paper-sets, ingest, dataset info
  encoders.py  train-encoders, eval-encoders
  policy.py    build-library, offline-eval
  rollouts.py  evaluate, ablation, pipeline
  paper.py     paper (every experiment of the paper, resumable, with report.md)
"""

from mimictouch_drake.cli.app import main

__all__ = ["main"]
