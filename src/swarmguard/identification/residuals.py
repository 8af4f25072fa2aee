"""One-step residuals: how far each robot's real next position is from our simulator's prediction.

For every normal robot (or every robot, when asked) and step t of a run, the simulator starts
from what was measured — every robot at its broadcast position at t, the wheels' state carried
on from the previous step's prediction — plans the Lloyd target of SPEC §2 from the broadcast
positions, drives one step with the HERA model (SPEC §3) and predicts the broadcast position at
t + 1. The residual is the recorded position minus that prediction (SPEC §11). The same function
measures real runs and simulated ones, so identification can compare the two like for like.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace

import numpy as np
from numpy.typing import NDArray

from swarmguard.behaviours import BEHAVIOURS
from swarmguard.data import Dataset
from swarmguard.errors import InputError
from swarmguard.features import held_broadcasts
from swarmguard.geometry import (
    ConvexPolygon,
    nearest_other_distances,
    pad_polygons,
)
from swarmguard.identification.prediction import OneStepPredictor
from swarmguard.simulation.config import SimulationConfig

__all__ = [
    "Residuals",
    "concatenate_residuals",
    "one_step_residuals",
    "recorded_config",
    "residuals_from_arrays",
    "run_variants",
    "shuffled_runs_by_variant",
]


@dataclass(frozen=True, eq=False)
class Residuals:
    """One row per robot-step (of normal robots unless asked otherwise): the real and the
    predicted action and what frames it.

    Attributes:
        run_id: (K,) int64. robot: (K,) int32. step: (K,) int32, the step t (0 = first).
        behaviour: (K,) str, the robot's behaviour (``normal``, ``weibull``, ...).
        variant: (K,) str, the run's layout (``hardware-full``, ``hardware-legacy``, a preset).
        nearest_neighbour_m: (K,) float64, metres, distance to the nearest other robot at t.
        predicted_action: (K, 2) float64, metres: the model's step from the measured state.
        real_action: (K, 2) float64, metres: the recorded step.
    """

    run_id: NDArray[np.int64]
    robot: NDArray[np.int32]
    step: NDArray[np.int32]
    behaviour: NDArray[np.str_]
    variant: NDArray[np.str_]
    nearest_neighbour_m: NDArray[np.float64]
    predicted_action: NDArray[np.float64]
    real_action: NDArray[np.float64]

    def __len__(self) -> int:
        """Number of robot-steps."""
        return len(self.run_id)

    @property
    def residual(self) -> NDArray[np.float64]:
        """(K, 2) float64, metres: real − predicted next position."""
        return self.real_action - self.predicted_action

    @property
    def error_m(self) -> NDArray[np.float64]:
        """(K,) float64, metres: the residual's length."""
        return np.hypot(*self.residual.T)

    @property
    def relative_error(self) -> NDArray[np.float64]:
        """(K,) float64: the residual's length over the predicted step's length plus 1 cm (a
        real robot errs in proportion to how far it drives; the centimetre keeps a robot at
        rest finite)."""
        return self.error_m / (np.hypot(*self.predicted_action.T) + 0.01)

    def select(self, rows: NDArray[np.bool_] | NDArray[np.int64]) -> Residuals:
        """The robot-steps at ``rows`` (a mask or indices)."""
        return Residuals(**{f.name: getattr(self, f.name)[rows] for f in fields(self)})


def concatenate_residuals(parts: Sequence[Residuals]) -> Residuals:
    """The robot-steps of several measurements (of different datasets, say) as one, each part's
    run ids moved past the previous parts' so that no two parts share a run: what a split by
    run needs.

    Raises:
        InputError: no part.

    Example:
        >>> part = Residuals(np.array([0, 2]), np.zeros(2, np.int32), np.zeros(2, np.int32),
        ...     np.array(["normal"] * 2), np.array([""] * 2), np.ones(2), np.zeros((2, 2)),
        ...     np.zeros((2, 2)))
        >>> concatenate_residuals([part, part]).run_id.tolist()
        [0, 2, 3, 5]
    """
    if not parts:
        raise InputError("parts: expected at least one measurement of residuals")
    shifted, offset = [], 0
    for part in parts:
        shifted.append(replace(part, run_id=part.run_id + offset))
        offset += int(part.run_id.max(initial=-1)) + 1
    return Residuals(
        **{
            f.name: np.concatenate([getattr(part, f.name) for part in shifted])
            for f in fields(Residuals)
        }
    )


def run_variants(dataset: Dataset) -> dict[int, str]:
    """Each run's variant: the layout an importer recorded (``hardware-full``,
    ``hardware-legacy``), else the run's preset name."""
    variants = {}
    for run_id, preset, parameters in dataset.runs[
        ["run_id", "preset", "parameters_json"]
    ].itertuples(index=False):
        layout = json.loads(parameters).get("layout") if parameters else None
        variants[int(run_id)] = str(layout or preset)
    return variants


def shuffled_runs_by_variant(dataset: Dataset, seed: int) -> list[NDArray[np.int64]]:
    """Each variant's run ids (variants in sorted order), shuffled by one generator seeded with
    ``seed``: what a split by run that keeps the variants balanced deals from."""
    variants = run_variants(dataset)
    rng = np.random.default_rng(seed)
    groups = []
    for variant in sorted(set(variants.values())):
        runs = np.array(sorted(r for r, v in variants.items() if v == variant), dtype=np.int64)
        rng.shuffle(runs)
        groups.append(runs)
    return groups


def one_step_residuals(
    dataset: Dataset,
    config: SimulationConfig | None = None,
    *,
    runs: list[int] | None = None,
    behaviours: Sequence[str] | None = ("normal",),
) -> Residuals:
    """The one-step residuals of the robots of a dataset's runs (SPEC §11), normal ones unless
    asked otherwise.

    Args:
        dataset: a dataset read with all three tables (real runs or simulated ones).
        config: the model that predicts; None: the timing, speed and dynamics the dataset
            recorded for its first run (HERA for real runs).
        runs: run ids to measure; None: all.
        behaviours: the behaviours whose robots to report (every robot still moves the others'
            cells); None: every robot.

    Returns:
        One row per robot-step reported (see :func:`residuals_from_arrays`).

    Raises:
        InputError: no run to measure, an unknown run id, or an unknown behaviour.

    Example:
        >>> import tempfile
        >>> from swarmguard.data import read_dataset
        >>> from swarmguard.simulation import PRESETS
        >>> from swarmguard.simulation.generate import DatasetJob, generate_dataset
        >>> with tempfile.TemporaryDirectory() as folder:
        ...     job = DatasetJob(runs=2, preset=PRESETS["hardware"])
        ...     residuals = one_step_residuals(read_dataset(generate_dataset(folder, job, 1)))
        >>> bool(residuals.error_m.max() < 1e-9)  # our own runs: the model predicts exactly
        True
    """
    table = dataset.runs.set_index("run_id")
    wanted = table.index.to_numpy() if runs is None else np.asarray(runs, dtype=np.int64)
    unknown = np.setdiff1d(wanted, table.index.to_numpy())
    if unknown.size:
        raise InputError(f"runs: {unknown[:5].tolist()} are not runs of {dataset.path}")
    if wanted.size == 0:
        raise InputError(f"runs: {dataset.path} has no run to measure")
    if behaviours is not None:
        unknown_behaviours = sorted(set(behaviours) - set(BEHAVIOURS) - {"unknown"})
        if unknown_behaviours:
            raise InputError(
                f"behaviours: unknown {unknown_behaviours}; choose from {sorted(BEHAVIOURS)} "
                "or 'unknown', or None for every robot"
            )
    config = config or recorded_config(dataset, int(wanted[0]))
    arrays = [dataset.arrays(int(run_id)) for run_id in wanted]
    variants = run_variants(dataset)
    width = max(run.broadcast.shape[1] for run in arrays)
    horizon = max(run.broadcast.shape[0] - 1 for run in arrays)
    broadcast = np.full((len(arrays), horizon + 1, width, 2), np.nan)
    robot_behaviours = np.full((len(arrays), width), "", dtype=object)
    for k, run in enumerate(arrays):
        steps, robots = run.broadcast.shape[:2]
        broadcast[k, :steps, :robots] = run.broadcast
        robot_behaviours[k, :robots] = run.behaviours
    reported = (
        robot_behaviours != ""  # padding is no robot
        if behaviours is None
        else np.isin(robot_behaviours, list(behaviours))
    )
    return residuals_from_arrays(
        broadcast,
        np.array([run.broadcast.shape[0] - 1 for run in arrays]),
        np.array([run.broadcast.shape[1] for run in arrays]),
        reported,
        [ConvexPolygon(run.polygon) for run in arrays],
        config,
        behaviours=robot_behaviours.astype(np.str_),
        run_ids=wanted,
        variants=[variants[int(run_id)] for run_id in wanted],
    )


def residuals_from_arrays(
    broadcast: NDArray[np.float64],
    n_steps: NDArray[np.int64],
    n_robots: NDArray[np.int64],
    reported: NDArray[np.bool_],
    polygons: list[ConvexPolygon],
    config: SimulationConfig,
    *,
    behaviours: NDArray[np.str_] | None = None,
    run_ids: NDArray[np.int64] | None = None,
    variants: list[str] | None = None,
) -> Residuals:
    """The one-step residuals of the chosen robots of R runs given as padded arrays.

    All runs advance together, one step at a time: the robots start each step at their
    broadcast positions, the wheels' state carried on from the previous step's prediction, and
    drive to their Lloyd targets with ``config``'s dynamics, timing and speed limit. A robot
    whose broadcast did not arrive (NaN) is held where it last broadcast, for up to
    :data:`~swarmguard.features.HELD_BROADCAST_STEPS` boundaries, as the swarm and the online
    detector hold it: it still drives and takes its cell; only actions with a broadcast at
    both ends are measured.

    Args:
        broadcast: (R, T + 1, N, 2) float64, metres, NaN where a broadcast was lost, padded
            with anything past each run's steps and robots.
        n_steps: (R,) steps of each run. n_robots: (R,) robots of each run.
        reported: (R, N) bool: the robots to report (usually the normal ones).
        polygons: the R runs' polygons.
        config: the model that predicts.
        behaviours: (R, N) str, each robot's behaviour (default ``normal`` for all).
        run_ids: (R,) ids to report (default 0..R-1). variants: R names (default "").

    Returns:
        One row per reported robot-step, ordered by (step, run, robot).
    """
    n_runs, horizon, width = broadcast.shape[:3]
    run_ids = np.arange(n_runs) if run_ids is None else np.asarray(run_ids, dtype=np.int64)
    variant_names = np.asarray(variants if variants is not None else [""] * n_runs, dtype=np.str_)
    behaviour_names = (
        np.full((n_runs, width), "normal")
        if behaviours is None
        else np.asarray(behaviours, dtype=np.str_)
    )
    robots = np.arange(width) < np.asarray(n_robots)[:, None]
    arrived = robots[:, None] & np.isfinite(broadcast).all(axis=-1)  # (R, T + 1, N)
    held, seen = held_broadcasts(
        np.where(arrived[..., None], broadcast, np.nan).reshape(-1, width, 2),
        np.tile(np.arange(horizon), n_runs),
    )
    seen = seen.reshape(arrived.shape)
    broadcast = np.where(seen[..., None], held.reshape(broadcast.shape), 0.0)
    vertices, counts = pad_polygons(polygons)
    predictor = OneStepPredictor(config, broadcast[:, 0])
    parts: dict[str, list[NDArray]] = {f.name: [] for f in fields(Residuals)}
    for step in range(int(np.max(n_steps, initial=0))):
        rows = np.flatnonzero(step < np.asarray(n_steps))
        here, present = broadcast[rows, step], seen[rows, step]
        predicted = predictor.predict(here, present, vertices[rows], counts[rows], runs=rows)
        moving = np.zeros(robots.shape, dtype=bool)
        moving[rows] = present
        robot_run = np.nonzero(moving)[0]
        nearest = np.full(robots.shape, np.inf)
        nearest[rows] = nearest_other_distances(here, present)
        keep = (reported & arrived[:, step] & arrived[:, step + 1])[moving]
        start = broadcast[:, step][moving][keep]
        parts["run_id"].append(run_ids[robot_run[keep]])
        parts["robot"].append(np.nonzero(moving)[1][keep].astype(np.int32))
        parts["step"].append(np.full(int(keep.sum()), step, dtype=np.int32))
        parts["behaviour"].append(behaviour_names[moving][keep])
        parts["variant"].append(variant_names[robot_run[keep]])
        parts["nearest_neighbour_m"].append(nearest[moving][keep])
        parts["predicted_action"].append(predicted[present][keep] - start)
        parts["real_action"].append(broadcast[:, step + 1][moving][keep] - start)
    if not parts["run_id"]:
        raise InputError("broadcast: no run has a step to measure")
    return Residuals(**{name: np.concatenate(values) for name, values in parts.items()})


def recorded_config(dataset: Dataset, run_id: int | None = None) -> SimulationConfig:
    """The loop settings a dataset recorded for one of its runs (its first if None): timing,
    speed limit and dynamics (HERA unless kinematic), what predicts its robots' steps.

    Raises:
        InputError: ``run_id`` is not a run of the dataset.
    """
    table = dataset.runs.set_index("run_id")
    if run_id is None:
        run_id = int(table.index.min())
    if run_id not in table.index:
        raise InputError(f"run_id: {run_id} is not a run of {dataset.path}")
    run = table.loc[run_id]
    return SimulationConfig(
        communication_interval=float(run["communication_interval_s"]),
        control_intervals_per_step=int(run["control_intervals_per_step"]),
        control_interval=float(run["control_interval_s"]),
        max_speed_per_axis=float(run["max_speed_mps"]),
        dynamics="kinematic" if str(run["dynamics"]) == "kinematic" else "hera",
    )
