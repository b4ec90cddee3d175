"""MimicTouch on Drake: learning contact-rich insertion from human tactile demonstrations."""

from pathlib import Path

__version__ = "0.1.0"

# Repository folders: model files and scenario files.
ROOT = Path(__file__).resolve().parent.parent
MODELS_DIR = ROOT / "models"
DIAGRAMS_DIR = ROOT / "diagrams"
# The named scenarios of the paper's settings (Default, Shift, Tilt10, ...).
INSERTION_SCENARIOS = DIAGRAMS_DIR / "insertion.yaml"
