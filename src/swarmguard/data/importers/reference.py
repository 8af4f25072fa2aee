"""Importer of the published AntagonisticAgents data (pickles of the authors' objects).

It recognises the four layouts of the published runs — the old flat training layout, the
tuning/test runs, and the full and legacy hardware runs (see the reference sample's README) —
reads each file with the restricted unpickler (no code from a file ever runs), and converts every
run into the dataset schema: broadcast and true positions, targets, polygon, behaviours (by the
robot's class, never its label), ROIs and stored antagonist parameters, time stamps,
intermediate positions and hardware robot ids. Each source folder becomes one dataset.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from swarmguard.data.importers.safe_pickle import PickledGlobal, load_pickle
from swarmguard.data.schema import DatasetTables
from swarmguard.data.store import DatasetWriter
from swarmguard.errors import DatasetError
from swarmguard.geometry import nearest_site_owns

__all__ = ["CLASS_BEHAVIOURS", "ImportReport", "convert_run", "find_sources", "import_reference"]

#: The published robot classes and the behaviour each one is.
CLASS_BEHAVIOURS = {
    "VoronoiRobot": "normal",
    "BruteForceRobot": "brute_force",
    "WeightedRobot": "weibull",
    "WeightedAggressiveRobot": "aggressive_weibull",
    "SpoofingRobot": "spoofing",
    "SneakyRobot": "sneaky",
}

#: Published folder names and the datasets they become.
_FOLDER_DATASETS = {
    "training_and_validation_data": ("training", ""),
    "validation_data_tune_model": ("tuning", "tuning"),
    "experiment_data": ("hardware", "hardware"),
}
_TEST_FOLDERS = {
    "brute_force": "brute_force",
    "sneaky": "sneaky",
    "Weibull": "weibull",
    "Weibull_aggr": "aggressive_weibull",
    "spoofing": "spoofing",
}
_RUN_FILE = re.compile(r"^(rs|swarm)_(\d+)$")
#: Runs per shard of an imported dataset.
_SHARD_RUNS = 50
#: The hardware runs stopped at 5 cm, whatever their config file says (reference README).
_HARDWARE_CONVERGENCE = 0.05


@dataclass
class ImportReport:
    """What an import did.

    Attributes:
        datasets: dataset name → folder written.
        runs: dataset name → runs converted.
        errors: file → why it could not be converted.
    """

    datasets: dict[str, Path] = field(default_factory=dict)
    runs: dict[str, int] = field(default_factory=dict)
    errors: dict[Path, str] = field(default_factory=dict)


@dataclass(frozen=True)
class _Source:
    name: str
    split: str
    files: tuple[Path, ...]
    config: dict


def find_sources(src: str | Path) -> list[_Source]:
    """The published run files under ``src`` (a clone, a folder in it, or one file), grouped by
    the dataset they belong to, each with its folder's settings.

    Raises:
        DatasetError: ``src`` does not exist or holds no published run file.
    """
    root = Path(src)
    if not root.exists():
        raise DatasetError(f"{root} does not exist; give a clone of the published repository")
    files = [root] if root.is_file() else sorted(p for p in root.rglob("*") if p.is_file())
    runs = [p for p in files if _RUN_FILE.match(p.name)]
    if not runs:
        raise DatasetError(f"{root} holds no published run file (rs_N or swarm_N)")
    groups: dict[Path, list[Path]] = {}
    for path in runs:
        groups.setdefault(path.parent, []).append(path)
    sources = []
    for folder, members in sorted(groups.items()):
        name, split = _dataset_name(folder)
        members.sort(key=lambda p: int(_RUN_FILE.match(p.name).group(2)))  # type: ignore[union-attr]
        sources.append(_Source(name, split, tuple(members), _folder_config(folder)))
    return sources


def _dataset_name(folder: Path) -> tuple[str, str]:
    if folder.name in _FOLDER_DATASETS:
        return _FOLDER_DATASETS[folder.name]
    if folder.parent.name == "test_data" and folder.name in _TEST_FOLDERS:
        return f"test-{_TEST_FOLDERS[folder.name]}", "test"
    return folder.name, ""


def _folder_config(folder: Path) -> dict:
    """The settings stored beside the runs: a ``config`` pickle (simulation) or the
    ``hw_config.yaml`` one level up (hardware); {} if neither exists."""
    pickled = folder / "config"
    if pickled.is_file():
        config = load_pickle(pickled)
        if not isinstance(config, dict):
            raise DatasetError(f"{pickled}: expected a dict of settings")
        return {k: v for k, v in config.items() if isinstance(v, int | float | str | bool)}
    for candidate in (folder / "hw_config.yaml", folder.parent / "hw_config.yaml"):
        if candidate.is_file():
            settings = yaml.safe_load(candidate.read_text(encoding="utf-8")) or {}
            return {k: v for k, v in settings.items() if isinstance(v, int | float | str | bool)}
    return {}


def _layout(run: dict) -> str:
    if "robot_swarm" in run and "coverage_area" in run:
        return "training"
    robots = run.get("swarm_robots")
    if not isinstance(robots, list) or not robots or "deployment_area" not in run:
        raise DatasetError("not a published run: no swarm_robots and deployment_area")
    handler = robots[0].get("state_handler", {})
    if "step" not in run:
        return "hardware-legacy"
    if "communication_id" in handler:
        return "hardware-full"
    return "run"


def _positions(history: list) -> np.ndarray:
    return np.array([np.asarray(state["position"], dtype=np.float64) for state in history])


def _intermediates(history: list, n_boundaries: int) -> list[np.ndarray]:
    points = [
        np.array(
            [np.asarray(p, dtype=np.float64) for p in state.get("intermediate_positions", [])]
        ).reshape(-1, 2)
        for state in history
    ]
    return (points + [np.empty((0, 2))] * n_boundaries)[:n_boundaries]


def _class_name(robot: dict) -> str:
    cls = robot.get("class")
    return cls.name if isinstance(cls, PickledGlobal) else "VoronoiRobot"


def convert_run(run: dict, run_id: int, config: dict, split: str = "") -> DatasetTables:
    """One published run (as loaded by the restricted unpickler) as dataset tables.

    Args:
        run: the run's top-level dict.
        run_id: its id in the dataset (the file's number).
        config: its folder's settings (max_steps, conv_crit, ts_communicate, ...).
        split: the split to record.

    Raises:
        DatasetError: a layout this importer does not know, or a run missing what it needs.
    """
    layout = _layout(run)
    if layout == "training":
        swarm, robots, area = run["robot_swarm"], run["swarm_robots"], run["coverage_area"]
        ticks = int(swarm["intermediate_steps"])
        n_steps = int(swarm["step"])
        interval = float(swarm["ts_communicate"])
        control = float(swarm["ts_control"])
        true = np.stack(
            [np.asarray(r["position_history"], dtype=np.float64)[::ticks] for r in robots], axis=1
        )[: n_steps + 1]
        broadcast = true
        inner = [
            [
                np.asarray(r["position_history"][ticks * t + 1 : ticks * (t + 1)], float).reshape(
                    -1, 2
                )
                if t < n_steps
                else np.empty((0, 2))
                for r in robots
            ]
            for t in range(n_steps + 1)
        ]
        targets = np.stack(
            [np.array([pair[0] for pair in r["target_history"]], dtype=np.float64) for r in robots],
            axis=1,
        ).reshape(-1, len(robots), 2)[:n_steps]
        times = interval * np.arange(n_steps + 1)
        hardware_ids = np.full(len(robots), -1)
    else:
        robots, area = run["swarm_robots"], run["deployment_area"]
        interval = float(run.get("ts_communicate", config.get("ts_communicate", 3)))
        control = float(robots[0].get("ts_control", 0.2))
        ticks = round(interval / control)
        true_histories = [list(r["state_handler"]["state_history"]) for r in robots]
        if layout == "hardware-full":
            for history, robot in zip(true_histories, robots, strict=True):
                history.append(robot["state_handler"]["state"])
        true = np.stack([_positions(h) for h in true_histories], axis=1)
        n_steps = len(true) - 1
        broadcast = true.copy()
        for index, robot in enumerate(robots):
            feigned = robot.get("feigned_state_handler")
            if feigned:
                claimed = _positions(feigned["state_history"])
                broadcast[: len(claimed), index] = claimed[: n_steps + 1]
        inner = list(
            map(list, zip(*(_intermediates(h, n_steps + 1) for h in true_histories), strict=True))
        )
        targets = np.full((n_steps, len(robots), 2), np.nan)
        for index, robot in enumerate(robots):
            history = [np.asarray(t, dtype=np.float64) for t in robot.get("target_history", [])]
            if history:
                targets[: min(len(history), n_steps), index] = np.stack(history)[:n_steps]
        stamps = np.array([float(s["time_stamp"]) for s in true_histories[0]])
        times = stamps if layout == "hardware-full" else interval * np.arange(n_steps + 1)
        hardware_ids = np.array(
            [int(r["state_handler"].get("communication_id", -1)) for r in robots]
        )
    vertices = np.asarray(area["vertices"], dtype=np.float64)
    if len(vertices) > 3 and np.array_equal(vertices[0], vertices[-1]):
        vertices = vertices[:-1]
    return _tables(
        run_id=run_id,
        split=split,
        layout=layout,
        config=config,
        robots=robots,
        vertices=vertices,
        broadcast=broadcast,
        true=true,
        targets=targets,
        intermediates=inner,
        times=times,
        hardware_ids=hardware_ids,
        interval=interval,
        control=control,
        ticks=ticks,
    )


def _tables(
    *,
    run_id: int,
    split: str,
    layout: str,
    config: dict,
    robots: list,
    vertices: np.ndarray,
    broadcast: np.ndarray,
    true: np.ndarray,
    targets: np.ndarray,
    intermediates: list,
    times: np.ndarray,
    hardware_ids: np.ndarray,
    interval: float,
    control: float,
    ticks: int,
) -> DatasetTables:
    n_boundaries, n_robots = true.shape[:2]
    n_steps = n_boundaries - 1
    hardware = layout.startswith("hardware")
    max_steps = int(config.get("max_steps", n_steps))
    threshold = _HARDWARE_CONVERGENCE if hardware else float(config.get("conv_crit", 0.075))
    classes = [_class_name(r) for r in robots]
    unknown = sorted(set(classes) - set(CLASS_BEHAVIOURS))
    if unknown:
        raise DatasetError(
            f"unknown robot class {unknown[0]}; known: {', '.join(CLASS_BEHAVIOURS)}"
        )
    behaviours = [CLASS_BEHAVIOURS[c] for c in classes]
    rois = np.array(
        [np.asarray(r.get("AOI", [np.nan, np.nan]), dtype=np.float64) for r in robots]
    ).reshape(n_robots, 2)
    antagonist = np.array([b != "normal" for b in behaviours])
    owns = nearest_site_owns(rois[None], true[-1][None])[0]
    parameters = [
        json.dumps(
            {
                key: _plain(r[key])
                for key in ("sneaky_step_size", "max_dist_target", "max_steps", "is_sneaky",
                            "target_reached", "label_text")
                if key in r
            },
            sort_keys=True,
        )
        for r in robots
    ]  # fmt: skip
    following = np.roll(vertices, -1, axis=0)
    area = 0.5 * abs(np.sum(vertices[:, 0] * following[:, 1] - vertices[:, 1] * following[:, 0]))
    settings = json.dumps({"layout": layout, "folder_config": config}, sort_keys=True, default=str)
    runs = {
        "run_id": [run_id],
        "seed": [-1],
        "split": [split],
        "preset": [f"published-{layout}"],
        "n_robots": [n_robots],
        "n_steps": [n_steps],
        "converged": [n_steps < max_steps],
        "n_vertices": [len(vertices)],
        "polygon_x": [vertices[:, 0]],
        "polygon_y": [vertices[:, 1]],
        "area_m2": [area],
        "communication_interval_s": [interval],
        "control_intervals_per_step": [ticks],
        "control_interval_s": [control],
        "max_speed_mps": [float(config.get("max_vel", 0.4))],
        "convergence_threshold_m": [threshold],
        "max_steps": [max_steps],
        "dynamics": ["hardware" if hardware else "published-simulation"],
        "countermeasure": [False],
        "parameters_json": [settings],
    }
    robots_table = {
        "run_id": np.full(n_robots, run_id),
        "robot": np.arange(n_robots),
        "behaviour": behaviours,
        "label": np.array([int(r.get("label", 0)) for r in robots]),
        "is_antagonist": antagonist,
        "roi_x": rois[:, 0],
        "roi_y": rois[:, 1],
        "success": antagonist & owns,
        "lagging_wheel": np.full(n_robots, -1),
        "speed_limit_mps": np.full(n_robots, float(config.get("max_vel", 0.4))),
        "gain_scale": np.ones(n_robots),
        "flagged_step": np.full(n_robots, -1),
        "behaviour_parameters_json": parameters,
        "hardware_id": hardware_ids,
    }
    padded_targets = np.concatenate([targets, np.full((1, n_robots, 2), np.nan)])
    flat_inner = [intermediates[t][robot] for t in range(n_boundaries) for robot in range(n_robots)]
    steps = {
        "run_id": np.full(n_boundaries * n_robots, run_id),
        "step": np.repeat(np.arange(n_boundaries), n_robots),
        "robot": np.tile(np.arange(n_robots), n_boundaries),
        "time_s": np.repeat(times, n_robots),
        "broadcast_x": broadcast[..., 0].ravel(),
        "broadcast_y": broadcast[..., 1].ravel(),
        "true_x": true[..., 0].ravel(),
        "true_y": true[..., 1].ravel(),
        "target_x": padded_targets[..., 0].ravel(),
        "target_y": padded_targets[..., 1].ravel(),
        "intermediate_x": [p[:, 0] for p in flat_inner],
        "intermediate_y": [p[:, 1] for p in flat_inner],
    }
    return DatasetTables.from_columns(runs=runs, robots=robots_table, steps=steps)


def _plain(value: object) -> object:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def import_reference(
    src: str | Path,
    out: str | Path,
    progress: Callable[[int], None] | None = None,
    on_total: Callable[[int], None] | None = None,
) -> ImportReport:
    """Convert every published run under ``src`` into datasets under ``out`` (one per source
    folder: training, tuning, test-<type>, hardware), resuming an interrupted import.

    A file that cannot be read or converted is reported in the result and the others go on;
    every shard is written atomically, so nothing is half-written.

    Args:
        src: a clone of the published repository, a folder in it, or one run file.
        out: the folder for the datasets.
        progress: called with the number of files handled each time some are.
        on_total: called once with the number of run files found.

    Returns:
        What was written and which files failed (with why).
    """
    sources = find_sources(src)
    if on_total is not None:
        on_total(sum(len(s.files) for s in sources))
    report = ImportReport()
    for source in sources:
        job = {
            "command": "import-reference",
            "files": [str(path.resolve()) for path in source.files],
            "config": json.loads(json.dumps(source.config, default=str)),
        }
        writer = DatasetWriter(Path(out) / source.name, job)
        done = writer.completed_shards()
        converted = 0
        for index, members in enumerate(_chunks(source.files)):
            if index in done:
                converted += len(members)
                if progress is not None:
                    progress(len(members))
                continue
            parts = []
            for path in members:
                try:
                    run = load_pickle(path)
                    if not isinstance(run, dict):
                        raise DatasetError("expected a dict of run attributes")
                    number = int(_RUN_FILE.match(path.name).group(2))  # type: ignore[union-attr]
                    parts.append(convert_run(run, number, source.config, source.split))
                except DatasetError as error:
                    report.errors[path] = str(error)
                except (KeyError, IndexError, TypeError, ValueError) as error:
                    report.errors[path] = f"unexpected content ({type(error).__name__}: {error})"
                if progress is not None:
                    progress(1)
            if parts:
                writer.write_shard(index, DatasetTables.concat(parts))
                converted += len(parts)
        if converted:
            report.datasets[source.name] = writer.finish()
            report.runs[source.name] = converted
    return report


def _chunks(files: tuple[Path, ...]) -> Iterable[tuple[Path, ...]]:
    for start in range(0, len(files), _SHARD_RUNS):
        yield files[start : start + _SHARD_RUNS]
