"""MimicTouch on Drake: learning contact-rich insertion from human tactile demonstrations.

The package, by role (each folder's __init__ maps its files):

  scenario.py  world.py  panda.py   the configuration, the fixtures and start, the robot
  actions.py  success.py             the 6D delta-pose action; the one success verdict
  validation.py  files.py  graphviz.py   config checks; atomic files; diagram pictures
  statistics.py  Wilson intervals and Fisher's exact test of success counts
  station.py     MakeStation: the simulated (or hardware) station as one Diagram
  controller.py  MakeController: policy -> pose target -> differential IK
  simulation.py  the closed loop: MakeInsertionDiagram, InsertionEpisode
  sensors/   the simulated tactile sensor and contact microphone
  systems/   the station's and controller's other LeafSystems
  policies/  scripted, open-loop, kNN and residual policies, and the factory rollouts use
  rl/        residual SAC: the gymnasium environment, episode workers, training
  backends/  where episodes run: local worker processes or Ray actors
  learning/  BYOL and BYOL-A encoders and their training (torch only)
  demos/     demonstrations: the simulated human, teleoperation, real recordings
  data/      the demonstration dataset
  hardware/  the real Panda, GelSight and microphone over LCM; bench/ the sim behind that protocol
  eval/      rollouts, offline MSE, ablations, the pipeline; cli/ the `mimictouch` command
"""

from pathlib import Path

__version__ = "0.1.0"

# Repository folders: model files and scenario files.
ROOT = Path(__file__).resolve().parent.parent
MODELS_DIR = ROOT / "models"
DIAGRAMS_DIR = ROOT / "diagrams"
# The named scenarios of the paper's settings (Default, Shift, Tilt10, ...).
INSERTION_SCENARIOS = DIAGRAMS_DIR / "insertion.yaml"
