"""What an attacker who has read the detector knows: a guard that screens candidate actions.

A :class:`DetectorGuard` holds a detector (the one that judges the swarm: white-box; or one
the attacker built itself: grey-box) and keeps, for every robot it guards, the record the
detector keeps of it: each step it scores the action the robot just realised, in the context
of the boundary before, as the detector scores it from the broadcasts. For a candidate action
it scores the action in the robot's current context, appends it to that record and asks the
detector's criterion whether the robot would be flagged, now or over the next few actions if
it went on with actions as likely as the model's own samples (so a bias spent before the
criterion decides is not forgiven later): a candidate is allowed while the robot's lowest
p-value stays at least ``margin`` times the level it is flagged at. A first action is judged
as if a typical one came before it: a criterion may skip it, but a robot that spends it far
from its centroid finds no normal-looking action from there (measured: charging on the first
step gets the robot flagged on the second).

A flow detector scores an action in the robot's encoded context; a residual detector scores
what is left of it once our simulator predicted the step from the broadcasts, the wheels'
state carried on (:class:`~swarmguard.identification.OneStepPredictor`). The guard of a
residual detector carries each guarded robot's predicted wheels' state as the judge does, so
it too holds the judge's record of the robot, and its model's samples are the predicted step
plus drawn residuals.

A judge with a lower bar (an ``OnlineDetector``'s ``flag_below``) and a second judge beside it
(its ``confirm``) flags a robot below the lower bar, or between it and the level once the
second judge flags it too; the guard of such a judge (``confirm``) keeps a second guard of the
second judge, and allows a candidate while the robot stays above the lower bar and, with the
margin, above the level or unflagged by the second judge.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import torch
from numpy.typing import NDArray

from swarmguard.behaviours import PlanContext
from swarmguard.checks import check_count, check_positive
from swarmguard.detection import Detector, prediction_config
from swarmguard.errors import ConfigurationError
from swarmguard.geometry import nearest_other_distances, pad_polygons
from swarmguard.identification import OneStepPredictor
from swarmguard.models import ModelInput, ResidualModel, residual_inputs
from swarmguard.models.residual import residual_from_frame

__all__ = ["DetectorGuard"]

#: Model samples whose median log-likelihood stands for a normal action in the look-ahead.
_TYPICAL_SAMPLES = 16


@dataclass(frozen=True)
class _PredictedStep:
    """What a residual detector scores a robot's next action against: the step predicted
    from the boundary it starts at (metres), the nearest other robot's distance there
    (metres) and the action's index (0 = the first, from rest)."""

    step: NDArray[np.float64]
    nearest_m: float
    index: int


@dataclass
class _Record:
    """One guarded robot: its log-likelihoods so far, its context and broadcast at the last
    boundary it planned at (to score the action that ends at the next), and, for a residual
    detector, its predicted wheels' state."""

    log_likelihood: list[float] = field(default_factory=list)
    inputs: ModelInput | _PredictedStep | None = None
    broadcast: NDArray[np.float64] | None = None
    wheels: dict[str, list[float] | float] | None = None


class _ActionScores(Protocol):
    """How a detector's model scores K guarded robots' actions at one boundary."""

    def take(self, context: PlanContext, robots: NDArray[np.bool_], records: list[_Record]) -> None:
        """Take the K robots' contexts at this boundary (and keep each in its record)."""
        ...

    def realised(self, records: list[_Record], actions: NDArray[np.float64]) -> NDArray:
        """(M,) float64: log p of the actions (M, 2) metres that M robots realised from the
        contexts their records keep."""
        ...

    def sample(self, n: int, generator: torch.Generator) -> NDArray[np.float64]:
        """(n, K, 2) float64, metres: actions the model draws at the K contexts."""
        ...

    def log_p(self, actions: NDArray[np.float64]) -> NDArray[np.float64]:
        """(K, C) float64: log p of C candidate actions (K, C, 2) metres per context."""
        ...


class _FlowActions:
    """A flow's scores: p(action | the robot's encoded context)."""

    def __init__(self, detector: Detector) -> None:
        self.model = detector.model
        self._inputs: ModelInput | None = None

    def take(self, context: PlanContext, robots: NDArray[np.bool_], records: list[_Record]) -> None:
        run_rows = np.flatnonzero(robots.any(axis=1))
        vertices, counts = pad_polygons([context.polygons[row] for row in run_rows])
        asking = robots[run_rows]
        taking_part = context.participating[run_rows] | asking  # each asker sees itself
        positions = np.where(taking_part[..., None], context.broadcast_positions[run_rows], 0.0)
        weights = None if context.power_weights is None else context.power_weights[run_rows]
        batch = self.model.encoder.encode(
            positions, taking_part, vertices, counts, include=asking, weights=weights
        )
        self._inputs = ModelInput.from_context(batch)
        for k, record in enumerate(records):
            record.inputs = self._inputs[k]

    def realised(self, records: list[_Record], actions: NDArray[np.float64]) -> NDArray:
        inputs = ModelInput.concatenate([record.inputs for record in records])
        return self._score(inputs, actions)

    def _score(self, inputs: ModelInput, actions: NDArray[np.float64]) -> NDArray[np.float64]:
        with torch.no_grad():
            density = self.model.log_score(inputs, torch.as_tensor(actions, dtype=torch.float32))
        return density[0].double().numpy()

    def sample(self, n: int, generator: torch.Generator) -> NDArray[np.float64]:
        with torch.no_grad():
            return self.model.sample(self._inputs, n, generator).double().numpy()

    def log_p(self, actions: NDArray[np.float64]) -> NDArray[np.float64]:
        n_robots, n_candidates = actions.shape[:2]
        repeated = self._inputs[torch.arange(n_robots).repeat_interleave(n_candidates)]
        return self._score(repeated, actions.reshape(-1, 2)).reshape(n_robots, n_candidates)


class _ResidualActions:
    """A residual model's scores: p(action − the predicted step | the predicted step)."""

    def __init__(self, detector: Detector) -> None:
        self.model: ResidualModel = detector.model
        config = prediction_config(self.model)
        if config is None:
            raise ConfigurationError(
                "detector: its residual model keeps no prediction settings, so the guard cannot "
                "predict a robot's step as the judge does; fit it with prediction=..."
            )
        self.config = config
        self._current: list[_PredictedStep] = []

    def take(self, context: PlanContext, robots: NDArray[np.bool_], records: list[_Record]) -> None:
        """Drive every guarded robot one predicted step from the broadcasts, its wheels' state
        carried from its last (at rest when first seen), in the cells of the robots taking
        part, as the judge does."""
        run_rows = np.flatnonzero(robots.any(axis=1))
        asking = robots[run_rows]
        positions = context.broadcast_positions[run_rows]
        taking_part = context.participating[run_rows]
        predictor = OneStepPredictor(self.config, positions)
        slots = list(zip(*np.nonzero(asking), strict=True))
        for (row, robot), record in zip(slots, records, strict=True):
            if record.wheels is not None:
                predictor.set_robot_state(int(row), int(robot), record.wheels)
        vertices, counts = pad_polygons([context.polygons[row] for row in run_rows])
        weights = None if context.power_weights is None else context.power_weights[run_rows]
        predicted = predictor.predict(
            positions, asking, vertices, counts, participating=taking_part, weights=weights
        )
        steps = (predicted - positions)[asking]
        nearest = nearest_other_distances(positions, taking_part)[asking]
        self._current = []
        for k, ((row, robot), record) in enumerate(zip(slots, records, strict=True)):
            record.wheels = predictor.robot_state(int(row), int(robot))
            record.inputs = _PredictedStep(steps[k], float(nearest[k]), context.step)
            self._current.append(record.inputs)

    def _score(
        self, predicted: list[_PredictedStep], actions: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """(M,) log p of actions (M, 2) metres, one against each of M predicted steps."""
        steps = np.stack([p.step for p in predicted])
        features, target = residual_inputs(
            steps,
            actions - steps,
            np.array([p.nearest_m for p in predicted]),
            np.array([p.index for p in predicted]),
        )
        with torch.no_grad():
            return self.model.log_prob(features, target).double().numpy()

    def realised(self, records: list[_Record], actions: NDArray[np.float64]) -> NDArray:
        return self._score([record.inputs for record in records], actions)

    def sample(self, n: int, generator: torch.Generator) -> NDArray[np.float64]:
        steps = np.stack([p.step for p in self._current])
        features, _ = residual_inputs(
            steps,
            np.zeros_like(steps),
            np.array([p.nearest_m for p in self._current]),
            np.array([p.index for p in self._current]),
        )
        with torch.no_grad():
            drawn = self.model.sample(features, n, generator).double().numpy()
        return steps + residual_from_frame(steps, drawn)

    def log_p(self, actions: NDArray[np.float64]) -> NDArray[np.float64]:
        n_robots, n_candidates = actions.shape[:2]
        repeated = [p for p in self._current for _ in range(n_candidates)]
        return self._score(repeated, actions.reshape(-1, 2)).reshape(n_robots, n_candidates)


class DetectorGuard:
    """An :class:`~swarmguard.behaviours.ActionGuard` that knows ``detector``.

    Args:
        detector: the detector the attacker knows: of a flow, or of the one-step residual
            (whose model keeps its prediction settings, as every shipped one does).
        margin: a candidate is allowed while the robot's p-value stays >= ``margin`` times the
            level the detector flags it at (1: up to the threshold itself).
        samples: the model's samples proposed per robot and step.
        seed: of the samples.
        flag_below: the judge flags only at or below this multiple, in (0, 1], of the
            detector's flag level (an ``OnlineDetector``'s ``flag_below``); the margin is of
            that lower level.
        confirm: with ``flag_below`` < 1, the judge's second judge (an ``OnlineDetector``'s
            ``confirm``), which flags a robot between the lower bar and the level; the margin
            is of the level there, and of the second judge's own level.

    Raises:
        ConfigurationError: a margin that is not positive, fewer than one sample, a
            residual model without prediction settings, or a second judge without a lower
            bar.

    Example:
        >>> from swarmguard.pretrained import default_detector
        >>> DetectorGuard(default_detector(), margin=2.0).margin
        2.0
    """

    def __init__(
        self,
        detector: Detector,
        *,
        margin: float = 1.0,
        samples: int = 8,
        seed: int = 0,
        flag_below: float = 1.0,
        confirm: Detector | None = None,
    ) -> None:
        check_positive("margin", margin)
        check_count("samples", samples)
        if not 0 < flag_below <= 1:
            raise ConfigurationError(f"flag_below: expected a value in (0, 1], got {flag_below!r}")
        if confirm is not None and flag_below >= 1:
            raise ConfigurationError(
                "confirm: a second judge flags only between the lower bar and the level; give "
                "flag_below < 1"
            )
        self.confirm = (
            None
            if confirm is None
            else DetectorGuard(confirm, margin=margin, samples=samples, seed=seed + 1)
        )
        self.detector, self.margin, self.samples = detector, float(margin), samples
        self.flag_below = float(flag_below)
        self._scores: _ActionScores = (
            _ResidualActions(detector)
            if isinstance(detector.model, ResidualModel)
            else _FlowActions(detector)
        )
        self._generator = torch.Generator().manual_seed(seed)
        self._records: dict[tuple[int, int], _Record] = {}
        self._asked = -1

    def observe(
        self, context: PlanContext, robots: NDArray[np.bool_], run_index: NDArray[np.int64]
    ) -> None:
        """Score the action each robot realised since it last planned (in the context it had
        then), and take its context now, for :meth:`proposals` and :meth:`judge`."""
        rows, columns = np.nonzero(robots)
        keys = list(zip(run_index.tolist(), columns.tolist(), strict=True))
        records = [self._records.setdefault(key, _Record()) for key in keys]
        broadcasts = context.broadcast_positions[rows, columns]
        earlier = [k for k, record in enumerate(records) if record.inputs is not None]
        if earlier:
            realised = np.stack([broadcasts[k] - records[k].broadcast for k in earlier])
            scored = self._scores.realised([records[k] for k in earlier], realised)
            for k, value in zip(earlier, scored.tolist(), strict=True):
                records[k].log_likelihood.append(value)
        self._scores.take(context, robots, records)
        for k, record in enumerate(records):
            record.broadcast = broadcasts[k].copy()
        self._asked = len(records)
        if self.confirm is not None:
            self.confirm.observe(context, robots, run_index)

    def record(self, run: int, robot: int) -> NDArray[np.float64]:
        """The log-likelihoods the guard holds of robot ``robot`` of run ``run`` (its index in
        the simulation), one per action it scored; empty for a robot it never guarded."""
        found = self._records.get((run, robot))
        return np.asarray([] if found is None else found.log_likelihood, dtype=np.float64)

    def _check_observed(self, n_robots: int) -> None:
        if self._asked != n_robots:
            raise RuntimeError("DetectorGuard: call observe() at every step before it is asked")

    def proposals(
        self, context: PlanContext, robots: NDArray[np.bool_], run_index: NDArray[np.int64]
    ) -> NDArray[np.float64]:
        """(K, S, 2) float64, metres: the model's samples at each robot's context."""
        del context, run_index
        self._check_observed(int(robots.sum()))
        return self._scores.sample(self.samples, self._generator).transpose(1, 0, 2)

    def judge(
        self,
        context: PlanContext,
        robots: NDArray[np.bool_],
        run_index: NDArray[np.int64],
        actions: NDArray[np.float64],
        margins: NDArray[np.float64] | None = None,
    ) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
        """Whether each of the K robots' C candidate actions (K, C, 2) keeps it unflagged with
        the margin (or each robot's of ``margins``, (K,)), and its suspicion (1 − p-value, or
        with a second judge 1 − the p-value the lower bar alone would take for the same
        slack)."""
        margin = self.margin if margins is None else np.asarray(margins, dtype=np.float64)
        p_values, levels, steps_below = self._assess(context, robots, run_index, actions)
        low = self.flag_below * levels
        keeps_low = p_values >= np.minimum(1.0, margin * low)[:, None]
        if self.confirm is None:
            flagged = steps_below[1].any(axis=1)
            return keeps_low | flagged[:, None], 1.0 - p_values  # flagged: nothing to hide
        second_p, second_levels, second_below = self.confirm._assess(
            context, robots, run_index, actions
        )
        confirmed = np.logical_or.accumulate(second_below[0], axis=1)  # its flags stand
        steps = min(confirmed.shape[1], steps_below[0].shape[1])
        in_band = steps_below[0][:, :steps] & confirmed[:, :steps]
        flagged = steps_below[1].any(axis=1) | in_band.any(axis=1)
        confirmed_now = confirmed[:, -1] if confirmed.shape[1] else np.zeros(len(levels), bool)
        second_p = np.where(confirmed_now[:, None], 0.0, second_p)
        above_level = p_values >= np.minimum(1.0, margin * levels)[:, None]
        unconfirmed = second_p >= np.minimum(1.0, margin * second_levels)[:, None]
        allowed = keeps_low & (above_level | unconfirmed)
        slack = np.minimum(
            p_values / low[:, None],
            np.maximum(p_values / levels[:, None], second_p / second_levels[:, None]),
        )
        return allowed | flagged[:, None], 1.0 - np.minimum(1.0, slack * low[:, None])

    def _assess(
        self,
        context: PlanContext,
        robots: NDArray[np.bool_],
        run_index: NDArray[np.int64],
        actions: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], tuple[NDArray, NDArray]]:
        """What the detector makes of each of the K robots' C candidate actions (K, C, 2): the
        p-value (K, C) of the robot's lowest statistic from the candidate on over the look-ahead
        (1: undecided), the level (K,) it is flagged at in its swarm, and after each action so
        far (K, T) bool, whether the detector flagged it at that level and at the lower bar."""
        n_robots, n_candidates = actions.shape[:2]
        self._check_observed(n_robots)
        candidate_log_p = self._scores.log_p(actions)
        samples = self._scores.sample(_TYPICAL_SAMPLES, self._generator)  # (S, K, 2)
        typical_log_p = np.median(self._scores.log_p(samples.transpose(1, 0, 2)), axis=1)
        rows, columns = np.nonzero(robots)
        sizes = context.participating[rows].sum(axis=1)
        histories = [
            self._records[(int(run), int(robot))].log_likelihood
            for run, robot in zip(run_index, columns, strict=True)
        ]
        levels = {size: self.detector.calibration.flag_level(int(size)) for size in set(sizes)}
        robot_levels = np.array([levels[size] for size in sizes], dtype=np.float64)
        below = self._flag_steps(histories, sizes, robot_levels)
        # a first action is judged as if a typical one came before it
        lengths = np.array([max(len(history), 1) for history in histories])
        look_ahead = self.detector.calibration.min_actions + 2
        width = int(lengths.max()) + 1 + look_ahead
        values = np.repeat(typical_log_p[:, None], width, axis=1)
        for k, history in enumerate(histories):
            values[k, : len(history)] = history
        values = np.repeat(values, n_candidates, axis=0)  # (K·C, width)
        at = np.repeat(lengths, n_candidates)
        values[np.arange(len(values)), at] = candidate_log_p.reshape(-1)
        steps = np.arange(width)
        valid = steps < (at + 1 + look_ahead)[:, None]
        running = self.detector.calibration.statistic(values, valid)
        ahead = np.where(valid & (steps >= at[:, None]), running, np.nan)
        worst = np.fmin.reduce(ahead, axis=1)  # NaN: never decided
        row_sizes = np.repeat(sizes, n_candidates)
        p_values = self.detector.calibration.p_values_of(worst[:, None], row_sizes)[:, 0]
        p_values = np.where(np.isfinite(worst), p_values, 1.0).reshape(n_robots, n_candidates)
        return p_values, robot_levels, below

    def _flag_steps(
        self, histories: list[list[float]], sizes: NDArray[np.int64], levels: NDArray
    ) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        """(K, T) bool each, T the longest history: after each action so far, whether the
        detector flags the robot at its level, and at the lower bar (``flag_below`` times it);
        all False for a detector whose flags do not stand (not anytime)."""
        calibration = self.detector.calibration
        width = max((len(history) for history in histories), default=0)
        if calibration.mode != "anytime" or width == 0:
            nothing = np.zeros((len(histories), width), dtype=bool)
            return nothing, nothing
        values = np.zeros((len(histories), width))
        valid = np.arange(width) < np.array([len(h) for h in histories])[:, None]
        for k, history in enumerate(histories):
            values[k, : len(history)] = history
        at_level = calibration.flags(values, valid, sizes)
        if self.flag_below >= 1:
            return at_level, at_level
        p_values = calibration.p_values(values, valid, sizes)
        return at_level, at_level & (p_values <= self.flag_below * levels[:, None])
