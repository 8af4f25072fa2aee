"""The demo's story, measured: in which scenes of the countermeasure experiment an antagonist
won its ROI without the countermeasure and lost it with it, and how often.

``python -m benchmarks.demo_story`` runs ``swarmguard experiment countermeasure --detector
default`` (the ``sim`` preset, seed 0, 200 scenes per antagonist type) and writes what it found
to :data:`DEMO_STORY_FILE`, which ships with the package; ``swarmguard demo`` shows the first
such scene of its antagonist type and quotes the rates.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from swarmguard.atomic import write_atomic
from swarmguard.experiments.countermeasure import (
    ANTAGONIST_TYPES,
    COUNTERMEASURE_RUNS,
    run_countermeasure_experiment,
    scene_seeds,
)
from swarmguard.experiments.progress import Progress, no_progress
from swarmguard.pretrained import detector_path

__all__ = [
    "DEMO_STORY_FILE",
    "STORY_DETECTOR",
    "DemoStory",
    "KindStory",
    "load_demo_story",
    "measure_demo_story",
]

#: The shipped detector the story is measured with.
STORY_DETECTOR = "default"

#: Where the measured story ships.
DEMO_STORY_FILE = Path(__file__).resolve().parents[1] / "pretrained" / "demo-story.json"


@dataclass(frozen=True)
class KindStory:
    """One antagonist type in the countermeasure experiment.

    Attributes:
        won_without, won_with: the share of its scenes in which it won its ROI without and with
            the countermeasure.
        story: the share in which it won without and lost with.
        story_scenes: those scenes' indices in the experiment, in order.
    """

    won_without: float
    won_with: float
    story: float
    story_scenes: tuple[int, ...]


@dataclass(frozen=True)
class DemoStory:
    """What the countermeasure experiment found, for the demo to quote.

    Attributes:
        detector: the shipped detector it ran; detector_sha256: its file's hash (the story
            holds for that file only). preset, seed, runs: the experiment's scenes.
        kinds: each antagonist type's :class:`KindStory`.
    """

    detector: str
    detector_sha256: str
    preset: str
    seed: int
    runs: int
    kinds: dict[str, KindStory]

    def scene_seed(self, kind: str, scene: int) -> int:
        """The scenario seed of the experiment's ``scene``-th scene of ``kind``."""
        return scene_seeds(self.seed, ANTAGONIST_TYPES.index(kind), self.runs)[scene]

    def holds_for(self, detector_file: Path) -> bool:
        """Whether it was measured with this detector file."""
        return _sha256(detector_file) == self.detector_sha256


def measure_demo_story(folder: Path, on_progress: Progress = no_progress) -> DemoStory:
    """Run (or resume) the countermeasure experiment in ``folder`` with the shipped default
    detector, and read the story from its outcomes."""
    run_countermeasure_experiment(
        folder, detector=STORY_DETECTOR, preset="sim", seed=0, on_progress=on_progress
    )
    kinds = {}
    for kind in ANTAGONIST_TYPES:
        with np.load(folder / "outcomes" / f"{kind}.npz") as outcomes:
            without, with_ = outcomes["success_without"], outcomes["success_with"]
        told = without & ~with_
        kinds[kind] = KindStory(
            won_without=float(without.mean()),
            won_with=float(with_.mean()),
            story=float(told.mean()),
            story_scenes=tuple(np.flatnonzero(told).tolist()),
        )
    return DemoStory(
        detector=STORY_DETECTOR,
        detector_sha256=_sha256(detector_path(STORY_DETECTOR)),
        preset="sim",
        seed=0,
        runs=COUNTERMEASURE_RUNS,
        kinds=kinds,
    )


def save_demo_story(story: DemoStory, path: Path = DEMO_STORY_FILE) -> Path:
    """Write ``story`` as JSON, atomically."""
    text = json.dumps(asdict(story), indent=1)
    return write_atomic(path, lambda handle: handle.write(text.encode()))


def load_demo_story(path: Path = DEMO_STORY_FILE) -> DemoStory | None:
    """The story that ships (None where no file is there)."""
    if not path.is_file():
        return None
    raw = json.loads(path.read_text())
    kinds = {
        kind: KindStory(
            won_without=value["won_without"],
            won_with=value["won_with"],
            story=value["story"],
            story_scenes=tuple(value["story_scenes"]),
        )
        for kind, value in raw.pop("kinds").items()
    }
    return DemoStory(**raw, kinds=kinds)


def _sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()
