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
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from numpy.typing import NDArray

from swarmguard.behaviours import PlanContext
from swarmguard.checks import check_count, check_positive
from swarmguard.detection import Detector
from swarmguard.errors import ConfigurationError
from swarmguard.geometry import pad_polygons
from swarmguard.models import ModelInput, ResidualModel

__all__ = ["DetectorGuard"]

#: Model samples whose median log-likelihood stands for a normal action in the look-ahead.
_TYPICAL_SAMPLES = 16


@dataclass
class _Record:
    """One guarded robot: its log-likelihoods so far, and its context and broadcast at the
    last boundary it planned at (to score the action that ends at the next)."""

    log_likelihood: list[float] = field(default_factory=list)
    inputs: ModelInput | None = None
    broadcast: NDArray[np.float64] | None = None


class DetectorGuard:
    """An :class:`~swarmguard.behaviours.ActionGuard` that knows ``detector``.

    Args:
        detector: the detector the attacker knows.
        margin: a candidate is allowed while the robot's p-value stays >= ``margin`` times the
            level the detector flags it at (1: up to the threshold itself).
        samples: the model's samples proposed per robot and step.
        seed: of the samples.

    Raises:
        ConfigurationError: a margin that is not positive, fewer than one sample, or a detector
            of the one-step residual (the attackers screen actions with a flow of actions in
            their context; one that knows the residual is not built).

    Example:
        >>> from swarmguard.pretrained import default_detector
        >>> DetectorGuard(default_detector(), margin=2.0).margin
        2.0
    """

    def __init__(
        self, detector: Detector, *, margin: float = 1.0, samples: int = 8, seed: int = 0
    ) -> None:
        check_positive("margin", margin)
        check_count("samples", samples)
        if isinstance(detector.model, ResidualModel):
            raise ConfigurationError(
                "detector: a residual detector scores the one-step residual, and the red "
                "team's attackers know flow detectors only; give a flow detector (hera-lab, "
                "default)"
            )
        self.detector, self.margin, self.samples = detector, float(margin), samples
        self._generator = torch.Generator().manual_seed(seed)
        self._records: dict[tuple[int, int], _Record] = {}
        self._inputs: ModelInput | None = None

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
            inputs = ModelInput.concatenate([records[k].inputs for k in earlier])
            realised = np.stack([broadcasts[k] - records[k].broadcast for k in earlier])
            with torch.no_grad():
                scored = (
                    self.detector.model.log_score(
                        inputs, torch.as_tensor(realised, dtype=torch.float32)
                    )[0]
                    .double()
                    .numpy()
                )
            for k, value in zip(earlier, scored.tolist(), strict=True):
                records[k].log_likelihood.append(value)
        self._inputs = self._encode(context, robots)
        for k, record in enumerate(records):
            record.inputs, record.broadcast = self._inputs[k], broadcasts[k].copy()

    def record(self, run: int, robot: int) -> NDArray[np.float64]:
        """The log-likelihoods the guard holds of robot ``robot`` of run ``run`` (its index in
        the simulation), one per action it scored; empty for a robot it never guarded."""
        found = self._records.get((run, robot))
        return np.asarray([] if found is None else found.log_likelihood, dtype=np.float64)

    def _encode(self, context: PlanContext, robots: NDArray[np.bool_]) -> ModelInput:
        """The K robots' contexts at this boundary, as the detector encodes them."""
        run_rows = np.flatnonzero(robots.any(axis=1))
        vertices, counts = pad_polygons([context.polygons[row] for row in run_rows])
        asking = robots[run_rows]
        taking_part = context.participating[run_rows] | asking  # each asker sees itself
        positions = np.where(taking_part[..., None], context.broadcast_positions[run_rows], 0.0)
        weights = None if context.power_weights is None else context.power_weights[run_rows]
        batch = self.detector.model.encoder.encode(
            positions, taking_part, vertices, counts, include=asking, weights=weights
        )
        return ModelInput.from_context(batch)

    def _current(self, n_robots: int) -> ModelInput:
        if self._inputs is None or len(self._inputs) != n_robots:
            raise RuntimeError("DetectorGuard: call observe() at every step before it is asked")
        return self._inputs

    def proposals(
        self, context: PlanContext, robots: NDArray[np.bool_], run_index: NDArray[np.int64]
    ) -> NDArray[np.float64]:
        """(K, S, 2) float64, metres: the model's samples at each robot's context."""
        del context, run_index
        with torch.no_grad():
            drawn = self.detector.model.sample(
                self._current(int(robots.sum())), self.samples, self._generator
            )
        return drawn.double().numpy().transpose(1, 0, 2)

    def judge(
        self,
        context: PlanContext,
        robots: NDArray[np.bool_],
        run_index: NDArray[np.int64],
        actions: NDArray[np.float64],
    ) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
        """Whether each of the K robots' C candidate actions (K, C, 2) keeps it unflagged with
        the margin, and its suspicion (1 − p-value)."""
        n_robots, n_candidates = actions.shape[:2]
        inputs = self._current(n_robots)
        model = self.detector.model
        with torch.no_grad():
            repeated = inputs[torch.arange(n_robots).repeat_interleave(n_candidates)]
            candidate_log_p = (
                model.log_score(
                    repeated, torch.as_tensor(actions.reshape(-1, 2), dtype=torch.float32)
                )[0]
                .double()
                .numpy()
                .reshape(n_robots, n_candidates)
            )
            samples = model.sample(inputs, _TYPICAL_SAMPLES, self._generator)  # (S, K, 2)
            typical = (
                model.log_score(
                    inputs[torch.arange(n_robots).repeat(_TYPICAL_SAMPLES)], samples.reshape(-1, 2)
                )[0]
                .double()
                .numpy()
                .reshape(_TYPICAL_SAMPLES, n_robots)
            )
        typical_log_p = np.median(typical, axis=0)
        rows, columns = np.nonzero(robots)
        sizes = context.participating[rows].sum(axis=1)
        histories = [
            self._records[(int(run), int(robot))].log_likelihood
            for run, robot in zip(run_index, columns, strict=True)
        ]
        flagged = self._flagged(histories, sizes)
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
        levels = {size: self.detector.calibration.flag_level(int(size)) for size in set(sizes)}
        bar = np.minimum(1.0, self.margin * np.array([levels[size] for size in sizes]))
        allowed = (p_values >= bar[:, None]) | flagged[:, None]  # flagged: nothing to hide
        return allowed, 1.0 - p_values

    def _flagged(self, histories: list[list[float]], sizes: NDArray[np.int64]) -> NDArray:
        """(K,) bool: the robot is flagged for good already (an anytime detector's flag
        stands)."""
        calibration = self.detector.calibration
        width = max((len(history) for history in histories), default=0)
        if calibration.mode != "anytime" or width == 0:
            return np.zeros(len(histories), dtype=bool)
        values = np.zeros((len(histories), width))
        valid = np.arange(width) < np.array([len(h) for h in histories])[:, None]
        for k, history in enumerate(histories):
            values[k, : len(history)] = history
        return calibration.flags(values, valid, sizes).any(axis=1)
