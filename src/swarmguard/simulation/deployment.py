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

from collections.abc import Callable, Iterator, Sequence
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

__all__ = [
    "Deployment",
    "DeploymentState",
    "StepHook",
    "StepVerdict",
    "StepView",
    "simulate",
    "trust_power_weights",
]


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
        power_weights: (K, N) float64, square metres: each robot's power weight in the
            tessellation of this step (0: a Voronoi cell; see ``SimulationConfig.trust_weight``).
    """

    step: int
    runs: NDArray[np.int64]
    broadcast_positions: NDArray[np.float64]
    actions: NDArray[np.float64]
    present: NDArray[np.bool_]
    excluded: NDArray[np.bool_]
    polygons: tuple[ConvexPolygon, ...]
    power_weights: NDArray[np.float64]


@dataclass(frozen=True)
class StepVerdict:
    """What a step hook holds of every robot after a step.

    Attributes:
        flags: (K, N) bool, the robots it flags now.
        trust: (K, N) float64 in [0, 1], how far it trusts each (1: fully); with the
            countermeasure and a ``trust_weight``, a robot of less trust cedes ground.
    """

    flags: NDArray[np.bool_]
    trust: NDArray[np.float64]


#: Called after every step; returns the (K, N) bool robots it flags now, a
#: :class:`StepVerdict`, or None for none.
StepHook = Callable[[StepView], "ArrayLike | StepVerdict | None"]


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
            currently flags (or a :class:`StepVerdict`). ``flagged_step`` records the first
            step each robot was flagged; with ``config.countermeasure`` the currently flagged
            robots are left out of the tessellation of the next step, and with its
            ``trust_weight`` the robots it distrusts cede ground in it.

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
    deployment = Deployment(scenarios, config)
    while deployment.running:
        view = deployment.step()
        if step_hook is not None:
            deployment.flag(view, step_hook(view))
    return deployment.result()


@dataclass(eq=False)
class DeploymentState:
    """Everything that changes as R runs of up to N robots advance, step by step.

    Attributes:
        step: the next step to take (0-based).
        true_positions: (R, N, 2) float64, metres.
        broadcast: (R, N, 2) float64, metres: what the swarm received at the last boundary.
        dynamics: the dynamics model's state of every robot (R × N robots).
        behaviour_states: one per distinct behaviour of the runs: its own state
            (:meth:`swarmguard.behaviours.Behaviour.initial_state`), or None.
        excluded: (R, N) bool: left out of the tessellation of the next step.
        power_weights: (R, N) float64, square metres: the robots' power weights in the
            tessellation of the next step (0: Voronoi cells).
        flagged_step: (R, N) int64: the first step a hook flagged each robot, -1 if never.
        running: (R,) bool: the run has neither converged nor reached ``max_steps``.
        n_steps: (R,) int64: steps taken. converged: (R,) bool.
        broadcast_record, true_record: (R, T + 1, N, 2) float64, metres, at every boundary.
        targets_record: (R, T, N, 2) float64, metres: every robot's target at every step.
    """

    step: int
    true_positions: NDArray[np.float64]
    broadcast: NDArray[np.float64]
    dynamics: Any
    behaviour_states: list[Any]
    excluded: NDArray[np.bool_]
    power_weights: NDArray[np.float64]
    flagged_step: NDArray[np.int64]
    running: NDArray[np.bool_]
    n_steps: NDArray[np.int64]
    converged: NDArray[np.bool_]
    broadcast_record: NDArray[np.float64]
    true_record: NDArray[np.float64]
    targets_record: NDArray[np.float64]


class Deployment:
    """R runs advancing together one deployment step at a time: what :func:`simulate` loops
    over, for callers that act between steps (an online detector, a simulated lab on a bus).

    Example:
        >>> square = ConvexPolygon([[0, 0], [4, 0], [4, 4], [0, 4]])
        >>> from swarmguard.behaviours import Normal
        >>> starts = [[1.0, 1.0], [1.2, 1.0], [1.0, 1.2]]
        >>> deployment = Deployment([Scenario(square, starts, [Normal()] * 3)],
        ...                         SimulationConfig(dynamics="kinematic"))
        >>> view = deployment.step()
        >>> view.step, view.actions.shape, deployment.state.step
        (0, (1, 3, 2), 1)
    """

    def __init__(self, scenarios: Sequence[Scenario], config: SimulationConfig | None = None):
        """Set up every run at its start positions, with the first broadcast sent.

        Raises:
            InputError: no scenarios.
        """
        scenarios = tuple(scenarios)
        if not scenarios:
            raise InputError("scenarios: give at least one scenario")
        config = config or SimulationConfig()
        self.scenarios, self.config = scenarios, config
        n_runs = len(scenarios)
        self.n_robots = np.array([s.n_robots for s in scenarios], dtype=np.int64)
        width, horizon = int(self.n_robots.max()), config.max_steps
        self.present = np.arange(width) < self.n_robots[:, None]
        self.polygon_vertices, self.polygon_counts = pad_polygons([s.polygon for s in scenarios])
        self.polygon_areas = np.array([s.polygon.area for s in scenarios])  # (R,) m²
        self.table, self.behaviour_index = _behaviour_table(scenarios, width)
        self.drives = self.present & np.array(
            [[b.drives for b in s.behaviours] + [False] * (width - s.n_robots) for s in scenarios]
        )
        self.speed_limits = config.max_speed_per_axis * _padded(
            scenarios, width, lambda s: s.variation.speed_limit_factors, 1.0, np.float64
        )
        self.gain_scales = _padded(
            scenarios, width, lambda s: s.variation.gain_scales, 1.0, np.float64
        )
        faulty_wheels = _padded(scenarios, width, lambda s: s.lagging_wheels, -1, np.int64)
        weak_wheels = _padded(scenarios, width, lambda s: s.variation.weak_wheels, -1, np.int64)
        weak_factors = _padded(
            scenarios, width, lambda s: s.variation.weak_wheel_factors, 1.0, float
        )
        self.lagging = np.where(faulty_wheels >= 0, faulty_wheels, weak_wheels)
        self.lag_factors = np.where(
            faulty_wheels >= 0, config.hera.wheel_lag_factor, np.nan_to_num(weak_factors, nan=1.0)
        )
        seeds = [s.seed for s in scenarios]
        self.channel = BroadcastChannel(
            config.realism, seeds, self.n_robots, config.control_intervals_per_step
        )
        self.motion = MotionPerturbation(config.realism, seeds, self.n_robots)
        self.model = config.dynamics_model()
        self.rois = _padded(scenarios, width, lambda s: s.rois, np.nan, np.float64)
        true_positions = _padded(scenarios, width, lambda s: s.start_positions, np.nan, np.float64)
        true_positions = np.where(
            self.present[..., None], true_positions, self.polygon_vertices[:, :1]
        )
        behaviour_states = [
            behaviour.initial_state(self.behaviour_index == code, true_positions)
            for code, behaviour in enumerate(self.table)
        ]
        sent, claimed = _broadcast(
            self.table,
            self.behaviour_index,
            BroadcastContext(0, true_positions, self.rois),
            behaviour_states,
        )
        self.state = DeploymentState(
            step=0,
            true_positions=true_positions,
            broadcast=self.channel.transmit(np.arange(n_runs), sent, claimed, None, None),
            dynamics=self.model.initial_state(true_positions),
            behaviour_states=behaviour_states,
            excluded=np.zeros((n_runs, width), dtype=bool),
            power_weights=np.zeros((n_runs, width)),
            flagged_step=np.full((n_runs, width), -1, dtype=np.int64),
            running=np.ones(n_runs, dtype=bool),
            n_steps=np.zeros(n_runs, dtype=np.int64),
            converged=np.zeros(n_runs, dtype=bool),
            broadcast_record=np.full((n_runs, horizon + 1, width, 2), np.nan),
            true_record=np.full((n_runs, horizon + 1, width, 2), np.nan),
            targets_record=np.full((n_runs, horizon, width, 2), np.nan),
        )

    @property
    def running(self) -> bool:
        """Whether any run still takes steps."""
        return bool(self.state.running.any()) and self.state.step < self.config.max_steps

    def step(self) -> StepView:
        """Advance every running run by one deployment step.

        Returns:
            What a detector sees of the step just taken.

        Raises:
            InputError: no run is running any more.
        """
        if not self.running:
            raise InputError("step: every run has ended; read result()")
        state, config, step = self.state, self.config, self.state.step
        rows = np.flatnonzero(state.running)
        state.broadcast_record[rows, step] = state.broadcast[rows]
        state.true_record[rows, step] = state.true_positions[rows]
        run_states = [
            None if kept is None else take_rows(kept, rows) for kept in state.behaviour_states
        ]
        run_broadcast, run_present = state.broadcast[rows], self.present[rows]
        participating = run_present & ~state.excluded[rows]
        power_weights = state.power_weights[rows]
        cells = voronoi_cells(
            run_broadcast, self.polygon_vertices[rows], participating, weights=power_weights
        )
        context = PlanContext(
            step=step,
            broadcast_positions=run_broadcast,
            true_positions=state.true_positions[rows],
            cells=cells,
            centroids=cell_centroids(cells, run_broadcast),
            participating=participating,
            polygons=tuple(self.scenarios[i].polygon for i in rows),
            rois=self.rois[rows],
            predict_positions=self._predictor(rows),
            power_weights=power_weights,
        )
        targets = _plan(self.table, self.behaviour_index[rows], context, run_states)
        state.targets_record[rows, step] = np.where(run_present[..., None], targets, np.nan)
        interval_positions = self._drive(rows, targets)
        sent, claimed = _broadcast(
            self.table,
            self.behaviour_index[rows],
            BroadcastContext(step + 1, state.true_positions[rows], self.rois[rows]),
            run_states,
        )
        new_broadcast = self.channel.transmit(
            rows,
            sent,
            claimed,
            None
            if interval_positions is None
            else _interval_grid(interval_positions, state.true_positions[rows], run_present),
            run_broadcast,
        )
        for kept, part in zip(state.behaviour_states, run_states, strict=True):
            if kept is not None:
                put_rows(kept, rows, part)
        actions = new_broadcast - run_broadcast
        still = np.all(
            (np.abs(actions) < config.convergence_threshold) | ~run_present[..., None], axis=(1, 2)
        )
        state.broadcast[rows] = new_broadcast
        state.broadcast_record[rows, step + 1] = new_broadcast
        state.true_record[rows, step + 1] = state.true_positions[rows]
        state.n_steps[rows] += 1
        state.converged[rows] = still
        state.running[rows] = ~still
        state.step = step + 1
        return StepView(
            step=step,
            runs=rows,
            broadcast_positions=run_broadcast,
            actions=actions,
            present=run_present,
            excluded=state.excluded[rows].copy(),
            polygons=context.polygons,
            power_weights=power_weights.copy(),
        )

    def flag(self, view: StepView, flags: ArrayLike | StepVerdict | None) -> None:
        """Take a detector's flags after the step ``view`` shows: (K, N) bool, a
        :class:`StepVerdict`, or None for none. The first flag of each robot is recorded; with
        the countermeasure, the robots flagged now are left out of everyone's tessellation from
        the next step on, and with its ``trust_weight`` the robots trusted less cede ground.

        Raises:
            InputError: flags or trust of the wrong shape, trust outside [0, 1].
        """
        state = self.state
        verdict = flags if isinstance(flags, StepVerdict) else None
        flagged = (
            _check_flags(flags if verdict is None else verdict.flags, view.present.shape)
            & view.present
        )
        rows = view.runs
        first = flagged & (state.flagged_step[rows] < 0)
        state.flagged_step[rows] = np.where(first, view.step, state.flagged_step[rows])
        if not self.config.countermeasure:
            return
        state.excluded[rows] = flagged
        if verdict is not None and self.config.trust_weight > 0:
            trust = _check_trust(verdict.trust, view.present.shape)
            state.power_weights[rows] = trust_power_weights(
                trust, view.present & ~flagged, self.polygon_areas[rows], self.config.trust_weight
            )

    def result(self) -> SimulationResult:
        """The padded results of all runs so far, in the order given."""
        state, scenarios, present = self.state, self.scenarios, self.present
        n_runs, width = present.shape
        broadcast_record, true_record = state.broadcast_record.copy(), state.true_record.copy()
        padding = ~present[:, None, :, None]
        broadcast_record[np.broadcast_to(padding, broadcast_record.shape)] = np.nan
        true_record[np.broadcast_to(padding, true_record.shape)] = np.nan
        final_true = true_record[np.arange(n_runs), state.n_steps]
        antagonist = present & np.array(
            [
                [b.is_antagonist for b in s.behaviours] + [False] * (width - s.n_robots)
                for s in scenarios
            ]
        )
        owns = nearest_site_owns(self.rois, np.nan_to_num(final_true), present & ~state.excluded)
        return SimulationResult(
            scenarios=scenarios,
            n_steps=state.n_steps.copy(),
            n_robots=self.n_robots,
            converged=state.converged.copy(),
            broadcast_positions=broadcast_record,
            true_positions=true_record,
            targets=state.targets_record.copy(),
            behaviours=_padded(
                scenarios, width, lambda s: [b.name for b in s.behaviours], "", "U32"
            ),
            labels=_final_labels(self.table, self.behaviour_index, state.behaviour_states),
            success=antagonist & ~state.excluded & owns,
            flagged_step=state.flagged_step.copy(),
            config=self.config,
        )

    def _drive(
        self, rows: NDArray[np.int64], targets: NDArray[np.float64]
    ) -> list[NDArray[np.float64]] | None:
        """Drive the robots of the running runs ``rows`` to ``targets`` (K, N, 2) for one step,
        then perturb where they land; returns every control interval's positions when the
        broadcast channel needs them (it delays broadcasts), else None."""
        state, config, model = self.state, self.config, self.model
        run_present = self.present[rows]
        moving = np.zeros(self.present.shape, dtype=bool)
        moving[rows] = run_present
        perturbs = config.realism.perturbs_motion
        start_positions = state.true_positions[rows] if perturbs else None
        keeps_intervals = config.realism.broadcast_delay_max > 0
        robot_state, interval_positions = self._advance(
            take_rows(state.dynamics, moving),
            np.flatnonzero(moving),
            targets[run_present],
            keeps_intervals,
        )
        put_rows(state.dynamics, moving, robot_state)
        state.true_positions[moving] = model.positions(robot_state)
        if perturbs:
            state.true_positions[rows] = self.motion.perturb(
                rows, state.step, start_positions, state.true_positions[rows], run_present
            )
            model.positions(state.dynamics)[moving] = state.true_positions[moving]
        return interval_positions if keeps_intervals else None

    def _advance(
        self,
        robot_state: Any,
        robots: NDArray[np.int64],
        targets: NDArray[np.float64],
        keeps_intervals: bool = False,
    ) -> tuple[Any, list[NDArray[np.float64]]]:
        """Drive M robots for one step's control intervals: ``robot_state`` their dynamics,
        ``robots`` (M,) their flat indices into (runs, robots) (one may repeat), ``targets``
        (M, 2) metres; returns their new state and, with ``keeps_intervals``, the positions
        after every interval (else only the first)."""
        config, model, width = self.config, self.model, self.present.shape[1]
        robot_run = robots // width

        def own(values: NDArray) -> NDArray:
            return values.reshape(-1, *values.shape[2:])[robots]

        robot_polygons = self.polygon_vertices[robot_run]
        robot_counts = self.polygon_counts[robot_run]
        robot_drives = own(self.drives)
        interval_positions = [model.positions(robot_state)]
        for _ in range(config.control_intervals_per_step):
            positions = model.positions(robot_state)
            inside = points_in_polygons(
                positions[:, None], robot_polygons, robot_counts, strict=True
            )[:, 0]
            commands = np.where((inside & robot_drives)[:, None], targets - positions, 0.0)
            robot_state = model.advance(
                robot_state,
                limit_speed(commands, own(self.speed_limits)),
                config.control_interval,
                lagging_wheel=own(self.lagging),
                gain_scale=own(self.gain_scales),
                wheel_lag_factor=own(self.lag_factors),
            )
            if keeps_intervals:
                interval_positions.append(model.positions(robot_state))
        return robot_state, interval_positions

    def _predictor(
        self, rows: NDArray[np.int64]
    ) -> Callable[[NDArray[np.bool_], NDArray[np.float64]], NDArray[np.float64]]:
        """The :attr:`~swarmguard.behaviours.PlanContext.predict_positions` of a step of the
        running runs ``rows``: where selected robots would end it driving to candidate
        targets, from their state now, without the realism's perturbations."""

        def predict(robots: NDArray[np.bool_], targets: NDArray[np.float64]) -> NDArray:
            selected = np.zeros(self.present.shape, dtype=bool)
            selected[rows] = robots
            flat = np.flatnonzero(selected)
            n_robots, n_targets = targets.shape[:2]
            repeated = np.repeat(np.arange(n_robots), n_targets)
            robot_state = take_rows(take_rows(self.state.dynamics, selected), repeated)
            robot_state, _ = self._advance(robot_state, flat[repeated], targets.reshape(-1, 2))
            return self.model.positions(robot_state).reshape(n_robots, n_targets, 2)

        return predict


def trust_power_weights(
    trust: NDArray[np.float64],
    taking_part: NDArray[np.bool_],
    polygon_areas_m2: NDArray[np.float64],
    trust_weight: float,
) -> NDArray[np.float64]:
    """The power weights the trust defence gives the robots' next tessellation:
    ``−trust_weight × (1 − trust) × A / N`` square metres for each robot taking part (A its
    polygon's area, N the robots taking part), 0 for the rest.

    Args:
        trust: (runs, robots) float64 in [0, 1], the detector's trust in each robot.
        taking_part: (runs, robots) bool, the robots present and not flagged.
        polygon_areas_m2: (runs,) float64, square metres.
        trust_weight: the ground a robot of no trust cedes, in polygon areas per robot.

    Returns:
        (runs, robots) float64, square metres.

    Example:
        >>> trust_power_weights(np.array([[1.0, 0.5, 0.0]]), np.array([[True, True, False]]),
        ...                     np.array([4.0]), 0.5).tolist()
        [[0.0, -0.5, 0.0]]
    """
    per_robot = polygon_areas_m2 / np.maximum(taking_part.sum(axis=1), 1)
    ceded = np.where(taking_part, trust_weight * (1.0 - trust) * per_robot[:, None], 0.0)
    return 0.0 - ceded  # 0.0 - 0.0 is +0.0: full trust asks no ground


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


def _groups(
    table: list[Behaviour], behaviour_index: NDArray[np.int64]
) -> Iterator[tuple[int, Behaviour, NDArray[np.bool_]]]:
    """(code, behaviour, its (R, N) robots) of every behaviour that has robots here."""
    for code, behaviour in enumerate(table):
        robots = behaviour_index == code
        if robots.any():
            yield code, behaviour, robots


def _per_behaviour(
    table: list[Behaviour],
    behaviour_index: NDArray[np.int64],
    defaults: NDArray,
    decide: Callable[[int, Behaviour, NDArray[np.bool_]], NDArray],
) -> NDArray:
    """Start from ``defaults`` (R, N, ...) and let each behaviour (by its code) decide for its
    own robots."""
    result = defaults.copy()
    for code, behaviour, robots in _groups(table, behaviour_index):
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
    for code, behaviour, robots in _groups(table, behaviour_index):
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


def _check_trust(trust: ArrayLike, shape: tuple[int, int]) -> NDArray[np.float64]:
    values = np.asarray(trust, dtype=np.float64)
    if values.shape != shape:
        raise InputError(
            f"trust: expected shape {shape} (runs of the step, robots), got {values.shape}"
        )
    if not np.all((values >= 0) & (values <= 1)):
        raise InputError("trust: expected values in [0, 1] (1: fully trusted)")
    return values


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
