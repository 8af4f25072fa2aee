"""The deployment loop (SPEC §2), for many runs advancing together in one batched state.

Every step, for every run still going: all robots broadcast; each builds its Voronoi cell of the
broadcast positions and plans a target by its behaviour; then every robot drives for
``control_intervals_per_step`` control intervals, commanding ``target − true position``
(speed-limited per axis, zero while outside the polygon). A run stops once every robot's last
broadcast action is below the threshold in both axes, or after ``max_steps``. After each step a
hook (a detector) may flag robots; with the countermeasure on, the robots it flags are left out
of everyone else's tessellation from the next step on.

Runs of different sizes are padded to the largest; finished runs drop out of the batch. The
numerics are elementwise per robot and summed in a fixed order, so a run's result is
bit-for-bit the same whatever batch it is simulated in.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarmguard.batched import put_rows, take_rows
from swarmguard.behaviours import Behaviour, BroadcastContext, PlanContext
from swarmguard.dynamics import limit_speed
from swarmguard.errors import InputError
from swarmguard.geometry import (
    ConvexPolygon,
    cell_centroids,
    nearest_site_owns,
    pad_polygons,
    points_in_polygons,
    voronoi_cells,
)
from swarmguard.simulation.config import SimulationConfig
from swarmguard.simulation.realism import BroadcastChannel, MotionPerturbation
from swarmguard.simulation.result import SimulationResult
from swarmguard.simulation.scenario import Scenario

__all__ = ["StepHook", "StepView", "simulate"]


@dataclass(frozen=True)
class StepView:
    """What a step hook sees after a step: only what was broadcast, as a detector would.

    K is the number of runs that took this step; row k belongs to run ``runs[k]``.

    Attributes:
        step: index of the step just taken (0-based).
        runs: (K,) int, the runs that took it.
        broadcast_positions: (K, N, 2) float64, metres, at the start of the step.
        actions: (K, N, 2) float64, metres: broadcast position after the step minus before.
        present: (K, N) bool: real robots (False for padding).
        excluded: (K, N) bool: robots left out of the tessellation during this step.
        polygons: the K runs' polygons.
    """

    step: int
    runs: NDArray[np.int64]
    broadcast_positions: NDArray[np.float64]
    actions: NDArray[np.float64]
    present: NDArray[np.bool_]
    excluded: NDArray[np.bool_]
    polygons: tuple[ConvexPolygon, ...]


#: Called after every step; returns the (K, N) bool robots it flags now, or None for none.
StepHook = Callable[[StepView], ArrayLike | None]


def simulate(
    scenarios: Sequence[Scenario],
    config: SimulationConfig | None = None,
    step_hook: StepHook | None = None,
) -> SimulationResult:
    """Simulate every scenario with the deployment loop, all runs batched together.

    Args:
        scenarios: R runs' set-ups.
        config: the loop's settings, shared by all runs (defaults: SPEC §2).
        step_hook: called after every step with a :class:`StepView`; it returns the robots it
            currently flags. ``flagged_step`` records the first step each robot was flagged;
            with ``config.countermeasure`` the currently flagged robots are left out of the
            tessellation of the next step.

    Returns:
        The padded results of all runs, in the order given.

    Raises:
        InputError: no scenarios, or a hook that returns flags of the wrong shape.

    Example:
        >>> square = ConvexPolygon([[0, 0], [4, 0], [4, 4], [0, 4]])
        >>> starts = [[1.0, 1.0], [1.2, 1.0], [1.0, 1.2], [1.2, 1.2]]
        >>> from swarmguard.behaviours import Normal
        >>> config = SimulationConfig(dynamics="kinematic", convergence_threshold=0.001)
        >>> run = simulate([Scenario(square, starts, [Normal()] * 4)], config).run(0)
        >>> run.converged, np.round(run.true_positions[-1], 2).tolist()
        (True, [[1.0, 1.0], [3.0, 1.0], [1.0, 3.0], [3.0, 3.0]])
    """
    scenarios = tuple(scenarios)
    if not scenarios:
        raise InputError("scenarios: give at least one scenario")
    config = config or SimulationConfig()
    n_runs = len(scenarios)
    n_robots = np.array([s.n_robots for s in scenarios], dtype=np.int64)
    width, horizon = int(n_robots.max()), config.max_steps
    present = np.arange(width) < n_robots[:, None]
    polygon_vertices, polygon_counts = pad_polygons([s.polygon for s in scenarios])

    table, behaviour_index = _behaviour_table(scenarios, width)
    drives = present & np.array(
        [[b.drives for b in s.behaviours] + [False] * (width - s.n_robots) for s in scenarios]
    )
    speed_limits = config.max_speed_per_axis * _padded(
        scenarios, width, lambda s: s.variation.speed_limit_factors, 1.0, np.float64
    )
    gain_scales = _padded(scenarios, width, lambda s: s.variation.gain_scales, 1.0, np.float64)
    faulty_wheels = _padded(scenarios, width, lambda s: s.lagging_wheels, -1, np.int64)
    weak_wheels = _padded(scenarios, width, lambda s: s.variation.weak_wheels, -1, np.int64)
    weak_factors = _padded(scenarios, width, lambda s: s.variation.weak_wheel_factors, 1.0, float)
    lagging = np.where(faulty_wheels >= 0, faulty_wheels, weak_wheels)
    lag_factors = np.where(
        faulty_wheels >= 0, config.hera.wheel_lag_factor, np.nan_to_num(weak_factors, nan=1.0)
    )
    channel = BroadcastChannel(
        config.realism, [s.seed for s in scenarios], n_robots, config.control_intervals_per_step
    )
    motion = MotionPerturbation(config.realism, [s.seed for s in scenarios], n_robots)
    keeps_intervals = config.realism.broadcast_delay_max > 0
    true_positions = _padded(scenarios, width, lambda s: s.start_positions, np.nan, np.float64)
    true_positions = np.where(present[..., None], true_positions, polygon_vertices[:, :1])
    rois = _padded(scenarios, width, lambda s: s.rois, np.nan, np.float64)
    behaviour_states = [
        behaviour.initial_state(behaviour_index == code, true_positions)
        for code, behaviour in enumerate(table)
    ]
    targets_record = np.full((n_runs, horizon, width, 2), np.nan)
    model = config.dynamics_model()
    state = model.initial_state(true_positions)

    broadcast_record = np.full((n_runs, horizon + 1, width, 2), np.nan)
    true_record = np.full((n_runs, horizon + 1, width, 2), np.nan)
    n_steps = np.zeros(n_runs, dtype=np.int64)
    converged = np.zeros(n_runs, dtype=bool)
    excluded = np.zeros((n_runs, width), dtype=bool)
    flagged_step = np.full((n_runs, width), -1, dtype=np.int64)
    running = np.ones(n_runs, dtype=bool)
    sent, claimed = _broadcast(
        table, behaviour_index, BroadcastContext(0, true_positions, rois), behaviour_states
    )
    broadcast = channel.transmit(np.arange(n_runs), sent, claimed, None, None)

    for step in range(horizon):
        rows = np.flatnonzero(running)
        broadcast_record[rows, step] = broadcast[rows]
        true_record[rows, step] = true_positions[rows]
        run_states = [
            None if state is None else take_rows(state, rows) for state in behaviour_states
        ]
        run_broadcast, run_present = broadcast[rows], present[rows]
        participating = run_present & ~excluded[rows]
        cells = voronoi_cells(run_broadcast, polygon_vertices[rows], participating)
        context = PlanContext(
            step=step,
            broadcast_positions=run_broadcast,
            true_positions=true_positions[rows],
            cells=cells,
            centroids=cell_centroids(cells, run_broadcast),
            participating=participating,
            polygons=tuple(scenarios[i].polygon for i in rows),
            rois=rois[rows],
        )
        targets = _plan(table, behaviour_index[rows], context, run_states)
        targets_record[rows, step] = np.where(run_present[..., None], targets, np.nan)

        moving = np.zeros((n_runs, width), dtype=bool)
        moving[rows] = run_present
        robot_run = np.nonzero(moving)[0]
        robot_polygons, robot_counts = polygon_vertices[robot_run], polygon_counts[robot_run]
        robot_targets, robot_drives = targets[run_present], drives[moving]
        robot_state = take_rows(state, moving)
        start_positions = true_positions[rows] if config.realism.perturbs_motion else None
        interval_positions = [model.positions(robot_state)]
        for _ in range(config.control_intervals_per_step):
            positions = model.positions(robot_state)
            inside = points_in_polygons(
                positions[:, None], robot_polygons, robot_counts, strict=True
            )[:, 0]
            commands = np.where((inside & robot_drives)[:, None], robot_targets - positions, 0.0)
            robot_state = model.advance(
                robot_state,
                limit_speed(commands, speed_limits[moving]),
                config.control_interval,
                lagging_wheel=lagging[moving],
                gain_scale=gain_scales[moving],
                wheel_lag_factor=lag_factors[moving],
            )
            if keeps_intervals:
                interval_positions.append(model.positions(robot_state))
        put_rows(state, moving, robot_state)
        true_positions[moving] = model.positions(robot_state)
        if config.realism.perturbs_motion:
            true_positions[rows] = motion.perturb(
                rows, step, start_positions, true_positions[rows], run_present
            )
            model.positions(state)[moving] = true_positions[moving]

        sent, claimed = _broadcast(
            table,
            behaviour_index[rows],
            BroadcastContext(step + 1, true_positions[rows], rois[rows]),
            run_states,
        )
        new_broadcast = channel.transmit(
            rows,
            sent,
            claimed,
            _interval_grid(interval_positions, true_positions[rows], run_present)
            if keeps_intervals
            else None,
            run_broadcast,
        )
        for kept, part in zip(behaviour_states, run_states, strict=True):
            if kept is not None:
                put_rows(kept, rows, part)
        actions = new_broadcast - run_broadcast
        still = np.all(
            (np.abs(actions) < config.convergence_threshold) | ~run_present[..., None], axis=(1, 2)
        )
        broadcast[rows] = new_broadcast
        broadcast_record[rows, step + 1] = new_broadcast
        true_record[rows, step + 1] = true_positions[rows]
        n_steps[rows] += 1
        converged[rows] = still

        if step_hook is not None:
            view = StepView(
                step=step,
                runs=rows,
                broadcast_positions=run_broadcast,
                actions=actions,
                present=run_present,
                excluded=excluded[rows].copy(),
                polygons=context.polygons,
            )
            flags = _check_flags(step_hook(view), run_present.shape) & run_present
            first = flags & (flagged_step[rows] < 0)
            flagged_step[rows] = np.where(first, step, flagged_step[rows])
            if config.countermeasure:
                excluded[rows] = flags
        running[rows] = ~still
        if not running.any():
            break

    padding = ~present[:, None, :, None]
    broadcast_record[np.broadcast_to(padding, broadcast_record.shape)] = np.nan
    true_record[np.broadcast_to(padding, true_record.shape)] = np.nan
    final_true = true_record[np.arange(n_runs), n_steps]
    antagonist = present & np.array(
        [
            [b.is_antagonist for b in s.behaviours] + [False] * (width - s.n_robots)
            for s in scenarios
        ]
    )
    owns = nearest_site_owns(rois, np.nan_to_num(final_true), present & ~excluded)
    success = antagonist & ~excluded & owns
    return SimulationResult(
        scenarios=scenarios,
        n_steps=n_steps,
        n_robots=n_robots,
        converged=converged,
        broadcast_positions=broadcast_record,
        true_positions=true_record,
        targets=targets_record,
        behaviours=_padded(scenarios, width, lambda s: [b.name for b in s.behaviours], "", "U32"),
        labels=_final_labels(table, behaviour_index, behaviour_states),
        success=success,
        flagged_step=flagged_step,
        config=config,
    )


def _behaviour_table(
    scenarios: tuple[Scenario, ...], width: int
) -> tuple[list[Behaviour], NDArray[np.int64]]:
    """The distinct behaviours of all runs and each robot's index into them (-1: padding)."""
    table: list[Behaviour] = []
    lookup: dict[Behaviour, int] = {}
    index = np.full((len(scenarios), width), -1, dtype=np.int64)
    for run, scenario in enumerate(scenarios):
        for robot, behaviour in enumerate(scenario.behaviours):
            if behaviour not in lookup:
                lookup[behaviour] = len(table)
                table.append(behaviour)
            index[run, robot] = lookup[behaviour]
    return table, index


def _per_behaviour(
    table: list[Behaviour],
    behaviour_index: NDArray[np.int64],
    defaults: NDArray,
    decide: Callable[[int, Behaviour, NDArray[np.bool_]], NDArray],
) -> NDArray:
    """Start from ``defaults`` (R, N, ...) and let each behaviour (by its code) decide for its
    own robots."""
    result = defaults.copy()
    for code, behaviour in enumerate(table):
        robots = behaviour_index == code
        if robots.any():
            result[robots] = decide(code, behaviour, robots)
    return result


def _broadcast(
    table: list[Behaviour],
    behaviour_index: NDArray[np.int64],
    context: BroadcastContext,
    states: list[Any],
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """(R, N, 2) what every robot broadcasts, and (R, N) which of it is claimed, not measured
    (padding: its true position, measured)."""
    sent = context.true_positions.copy()
    claimed = np.zeros(sent.shape[:2], dtype=bool)
    for code, behaviour in enumerate(table):
        robots = behaviour_index == code
        if robots.any():
            message = behaviour.broadcast(context, robots, states[code])
            sent[robots] = message.positions
            claimed[robots] = message.claimed
    return sent, claimed


def _plan(
    table: list[Behaviour],
    behaviour_index: NDArray[np.int64],
    context: PlanContext,
    states: list[Any],
) -> NDArray[np.float64]:
    return _per_behaviour(
        table,
        behaviour_index,
        context.centroids,
        lambda code, b, robots: b.plan(context, robots, states[code]),
    )


def _final_labels(
    table: list[Behaviour], behaviour_index: NDArray[np.int64], states: list[Any]
) -> NDArray[np.int64]:
    return _per_behaviour(
        table,
        behaviour_index,
        np.full(behaviour_index.shape, -1, dtype=np.int64),
        lambda code, b, robots: b.final_label(robots, states[code]),
    )


def _check_flags(flags: ArrayLike | None, shape: tuple[int, int]) -> NDArray[np.bool_]:
    if flags is None:
        return np.zeros(shape, dtype=bool)
    flags = np.asarray(flags)
    if flags.shape != shape:
        raise InputError(f"step_hook returned flags of shape {flags.shape}; expected {shape}")
    return flags.astype(bool)


def _padded(
    scenarios: tuple[Scenario, ...],
    width: int,
    values: Callable[[Scenario], ArrayLike],
    fill: float | int | str,
    dtype: type | str,
) -> NDArray:
    """Stack one per-robot array per scenario into (R, width, ...), padding with ``fill``."""
    first = np.asarray(values(scenarios[0]), dtype=dtype)
    padded = np.full((len(scenarios), width, *first.shape[1:]), fill, dtype=dtype)
    for run, scenario in enumerate(scenarios):
        array = np.asarray(values(scenario), dtype=dtype)
        padded[run, : len(array)] = array
    return padded


def _interval_grid(
    interval_positions: list[NDArray[np.float64]],
    positions: NDArray[np.float64],
    present: NDArray[np.bool_],
) -> NDArray[np.float64]:
    """(K, I + 1, N, 2): the moving robots' positions at every control interval, laid out per
    run (padding holds ``positions``)."""
    grid = np.repeat(positions[:, None], len(interval_positions), axis=1)
    grid.transpose(1, 0, 2, 3)[:, present] = np.stack(interval_positions)
    return grid
