"""The detectors that ship with swarmguard, so detection works without training first.

Each is a calibrated detector file (:func:`swarmguard.detection.load_detector`) inside this
package, known by a name that every ``--detector`` option accepts as well as a file:

- ``default``: simulated swarms of any size and long runs: the ``lloyd`` model trained on the
  paper's runs and on swarms of 3-60 robots that settle, the joint criterion calibrated in
  strata (each antagonist type, swarm sizes 1-20, 21-100, more; runs up to 1,000 steps), each
  robot decided at its swarm size's threshold (called ``wide`` before it became the default);
- ``paper-scenes``: the paper's scenes only (3-20 robots, runs that stop when the swarm
  settles): the ``lloyd`` model with the mean criterion, the best detector of the paper's
  simulated experiment (the default before ``wide`` replaced it), to reproduce the paper;
- ``hera-lab``: for the HERA lab's real robots: trained on the ``hera-lab`` preset (the lab's
  scenes and the perturbations identified on 36 of its development runs), the joint
  criterion's references from ``hera-lab-cautious`` (the same, identified erring towards a
  noisier lab), its threshold from the real normal robots of those 36 runs;
- ``hera-lab-residual``: the same lab, judged by physics: the residual model (the density of
  each robot's one-step residual, its step predicted by our HERA simulator from the broadcasts)
  fitted to the labs identified with lighter penalties 1 and 4, the joint criterion's
  references from the cautious labs of 4, 16 and 64, its threshold from the same 87 real normal
  robots; no lighter penalty chosen. The red team's attackers do not know it.

``docs/pretrained.md`` says how each was made, command by command, with the seeds.
:func:`online_detector` sets one in the loop with a trust defence, loading the defence's
second judge by the same names.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from importlib.resources import as_file, files
from pathlib import Path

from swarmguard.detection import Detector, OnlineDetector, Trust, load_detector
from swarmguard.errors import ModelFileError

__all__ = [
    "DEFAULT_DETECTOR_NAME",
    "RENAMED_DETECTORS",
    "SHIPPED_DETECTORS",
    "ShippedDetector",
    "default_detector",
    "default_detector_path",
    "detector_path",
    "load_named_detector",
    "online_detector",
    "second_judge",
]


@dataclass(frozen=True)
class ShippedDetector:
    """A detector file inside the package.

    Attributes:
        name: what ``--detector`` accepts. file: the file's name in this package.
        summary: what it is for, one line. made: how it was made, one line (the commands are in
            ``docs/pretrained.md``).
    """

    name: str
    file: str
    summary: str
    made: str


#: Every shipped detector by name.
SHIPPED_DETECTORS: dict[str, ShippedDetector] = {
    "default": ShippedDetector(
        "default",
        "default.detector",
        "simulated swarms of 3-1,000 robots and runs up to 1,000 steps: lloyd model, joint "
        "criterion, 5 % in each swarm-size band, anytime",
        "paper-scenes' model trained on for 69 epochs on the paper's 1,400 training runs and 400 "
        "runs of 3-60 robots that settle, calibrated 90 % sure in 9 strata (docs/pretrained.md)",
    ),
    "paper-scenes": ShippedDetector(
        "paper-scenes",
        "paper-scenes.detector",
        "the paper's simulated scenes (3-20 robots, runs that settle): lloyd model, mean "
        "criterion, 5 %, anytime",
        "swarmguard train on the paper's 1,400 training runs (100 epochs), calibrated 90 % "
        "sure on 500 runs with an antagonist each (docs/pretrained.md)",
    ),
    "hera-lab": ShippedDetector(
        "hera-lab",
        "hera-lab.detector",
        "the HERA lab's real robots: lloyd trained on the hera-lab preset, joint criterion with "
        "references from hera-lab-cautious and its threshold from real normal robots",
        "swarmguard identify (twice) on 36 development runs, train on hera-lab, references from "
        "hera-lab-cautious, threshold from the 87 real normal robots of the same 36 runs",
    ),
    "hera-lab-residual": ShippedDetector(
        "hera-lab-residual",
        "hera-lab-residual.detector",
        "the HERA lab's real robots, by physics (swarmguard watch's default): the density of each "
        "robot's one-step residual from our HERA simulator's prediction, joint criterion, "
        "threshold from real robots",
        "swarmguard identify (four lighter penalties) on 36 development runs, train --model "
        "residual on two labs, references from three cautious ones, threshold from the 87 real "
        "normal robots of the same 36 runs (docs/pretrained.md)",
    ),
}

#: Names shipped detectors had before, and the name each goes by now.
RENAMED_DETECTORS: dict[str, str] = {"wide": "default"}

#: The file name of the default detector inside this package.
DEFAULT_DETECTOR_NAME = SHIPPED_DETECTORS["default"].file


def _packaged(file: str) -> Path:
    with as_file(files(__name__) / file) as path:
        return Path(path)


def default_detector_path() -> Path:
    """Where the default detector file lies (inside the installed package)."""
    return _packaged(DEFAULT_DETECTOR_NAME)


def detector_path(name_or_path: str | os.PathLike[str]) -> Path:
    """The file of a shipped detector's name, or the path given.

    Raises:
        ModelFileError: neither a shipped name nor an existing file (the message lists the
            names, and the new name of a renamed one).

    Example:
        >>> detector_path("hera-lab").name
        'hera-lab.detector'
    """
    text = os.fspath(name_or_path)
    if text in SHIPPED_DETECTORS:
        return _packaged(SHIPPED_DETECTORS[text].file)
    path = Path(text)
    if not path.is_file():
        if text in RENAMED_DETECTORS:
            raise ModelFileError(
                f"detector: the shipped detector {text!r} is now called "
                f"{RENAMED_DETECTORS[text]!r}; give {RENAMED_DETECTORS[text]!r} instead"
            )
        raise ModelFileError(
            f"detector: {text!r} is no file and not a shipped detector "
            f"({', '.join(SHIPPED_DETECTORS)}; `swarmguard detectors` lists them)"
        )
    return path


def load_named_detector(name_or_path: str | os.PathLike[str]) -> Detector:
    """A shipped detector by name (``"default"``, ``"paper-scenes"``, ``"hera-lab"``) or a
    detector file, loaded weights-only (nothing in the file can run code).

    Raises:
        ModelFileError: an unknown name, a missing or unreadable file.

    Example:
        >>> load_named_detector("hera-lab").model.name
        'lloyd'
    """
    return load_detector(detector_path(name_or_path))


def default_detector() -> Detector:
    """The default shipped detector, loaded.

    Example:
        >>> detector = default_detector()
        >>> detector.calibration.fpr, detector.model.name
        (0.05, 'lloyd')
    """
    return load_detector(default_detector_path())


def online_detector(detector: Detector, trust: Trust | None = None) -> OnlineDetector:
    """An :class:`~swarmguard.detection.OnlineDetector` of ``detector`` with the settings of
    the trust defence ``trust`` (None: flags only), its second judge loaded
    (:func:`second_judge`).

    Raises:
        ModelFileError: a second judge that is neither a shipped name nor a detector file.

    Example:
        >>> lab = Trust(0.5, 8.0, 0.1, flag_below=0.75, confirm="hera-lab-residual")
        >>> online = online_detector(load_named_detector("hera-lab"), lab)
        >>> online.flag_below, online.confirming.detector.model.name
        (0.75, 'residual')
    """
    return OnlineDetector(detector, **Trust.detector_options(trust), confirm=second_judge(trust))


def second_judge(trust: Trust | None) -> Detector | None:
    """The trust defence's second judge (``trust.confirm``, a shipped name or a file), loaded;
    None for a defence without one, or no defence.

    Raises:
        ModelFileError: neither a shipped name nor a detector file (named as ``trust_confirm``).

    Example:
        >>> second_judge(Trust(0.5, 8.0)) is None
        True
    """
    if trust is None or trust.confirm is None:
        return None
    try:
        return load_named_detector(trust.confirm)
    except ModelFileError as error:
        raise ModelFileError(f"trust_confirm: {error}") from None
