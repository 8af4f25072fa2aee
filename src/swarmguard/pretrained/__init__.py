"""The detector that ships with swarmguard, so detection works without training first.

``default.detector`` is a calibrated detector file (:func:`swarmguard.detection.load_detector`):
the ``lloyd`` model with the mean criterion, the best detector of the paper's experiment (see
``docs/pretrained.md`` for how it was trained and calibrated, command by command, with the
seeds), trained on our own simulated normal runs.
"""

from __future__ import annotations

from importlib.resources import as_file, files
from pathlib import Path

from swarmguard.detection import Detector, load_detector

__all__ = ["DEFAULT_DETECTOR_NAME", "default_detector", "default_detector_path"]

#: The file name of the shipped detector inside this package.
DEFAULT_DETECTOR_NAME = "default.detector"


def default_detector_path() -> Path:
    """Where the shipped detector file lies (inside the installed package)."""
    with as_file(files(__name__) / DEFAULT_DETECTOR_NAME) as path:
        return Path(path)


def default_detector() -> Detector:
    """The shipped detector, loaded (weights-only; nothing in the file can run code).

    Example:
        >>> detector = default_detector()
        >>> detector.calibration.fpr, detector.model.name
        (0.05, 'lloyd')
    """
    return load_detector(default_detector_path())
