"""Detection while the swarm moves: a detector fed one step of broadcasts at a time.

An :class:`OnlineDetector` keeps, per swarm, the last boundary's broadcast positions and each
robot's log-likelihoods so far. Every :meth:`~OnlineDetector.update` with the positions of the
next boundary scores the action of every robot that broadcast at both boundaries, in the
context of the earlier one (exactly as offline scoring does), and decides with the detector's
calibrated criterion on each robot's actions so far: on a whole run its decisions equal
:meth:`swarmguard.detection.Detector.decide` on the same run (a dataset's missing broadcasts
included, see :func:`swarmguard.features.held_broadcasts`). Robots may miss a step (no
action is scored for it), join late or leave; a step that repeats or goes back is refused and
counted. The state is JSON-able (:meth:`~OnlineDetector.state`), so a restarted detector goes
on where it stopped, and the detector is a :data:`swarmguard.simulation.StepHook`.

A step costs time linear in the swarm and does not grow with the run: the memory is arrays
with a row per robot, and the criterion's statistic is advanced by the new action alone
(:class:`~swarmguard.detection.RunningStatistic`), the same to the bit as over the whole record.

With ``trust_from`` it also says how far it trusts each robot: fully while the robot's p-value
is at least ``trust_from`` times the level it is flagged at, falling log-linearly to 0 at that
level, and with ``trust_fall`` by at most that much a step (it recovers at once), so a normal
robot's brief dip costs it little while a robot that stays near the threshold loses its trust
over a few steps. A swarm that weighs its tessellation by trust
(``SimulationConfig.trust_weight``) gives a suspect less ground before it is flagged; the
detector then scores each action in the context of the power-weighted cells the swarm used
(``robot_weights``), as the robots drove.

With ``flag_below`` < 1 a robot is flagged only below that multiple of its level, and between
the two it loses its trust instead; with ``confirm`` as well, a second judge (another
detector, say the one-step residual's) decides beside it on the same broadcasts, and a robot
in that band is flagged once the second judge flags it too. On the same motion this flags
only robots that this detector alone flags at its level, so it adds no false positive to the
detector's own.

A detector of a :class:`~swarmguard.models.ResidualModel` scores each robot's one-step
residual instead: the swarm's robots drive one predicted step from what it saw
(:class:`~swarmguard.identification.OneStepPredictor`), each robot's wheels' state carried from
its last predicted step (kept in the state, so a restart goes on with it), and the model gives
the density of where the robot really landed; on a whole run without the countermeasure this
equals :func:`~swarmguard.detection.score_residuals`.
"""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, ClassVar

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray

from swarmguard.atomic import write_atomic
from swarmguard.detection.calibration import swarm_flags
from swarmguard.detection.criteria import RunningStatistic, running_statistic
from swarmguard.detection.detector import Detector, load_detector
from swarmguard.detection.envelope import OutsideEnvelopeWarning
from swarmguard.detection.residual import predicted_step_inputs, prediction_config
from swarmguard.errors import InputError
from swarmguard.features import HELD_BROADCAST_STEPS, SETTLE_STEPS, displaced_by_exclusion
from swarmguard.geometry import polygon_area_centroid
from swarmguard.identification import OneStepPredictor
from swarmguard.models import ModelInput, ResidualModel
from swarmguard.simulation import StepVerdict

if TYPE_CHECKING:
    from collections.abc import Mapping

    from swarmguard.simulation import StepView

__all__ = ["OnlineDetector", "OnlineUpdate"]

#: Version of :meth:`OnlineDetector.state`'s layout.
STATE_VERSION = 2


@dataclass(frozen=True)
class OnlineUpdate:
    """What the detector says after one boundary, for the M robots that broadcast at it.

    Attributes:
        step: the boundary (0 before the first action).
        accepted: False for a refused (repeated or earlier) step: then nothing else is set.
        robot_ids: (M,) int64, as given.
        log_likelihood: (M,) float64, log p of the action that ended here (NaN: none scored,
            the robot was not at the boundary before).
        statistic: (M,) float64, the criterion's running statistic over the robot's actions so
            far (lower = more anomalous; NaN while undecided).
        p_values: (M,) float64, its calibrated p-value (NaN while undecided).
        flagged: (M,) bool, what the detector holds now (anytime: flagged at this step or
            before; final: by this step's decision).
        first_flag_step: (M,) int64, the action (0-based) after which the robot was first
            flagged, -1 if never.
        trust: (M,) float64 in [0, 1]: how far the detector trusts each robot (1 without
            ``trust_from``, or while undecided; 0 once flagged).
    """

    step: int
    accepted: bool
    robot_ids: NDArray[np.int64]
    log_likelihood: NDArray[np.float64]
    statistic: NDArray[np.float64]
    p_values: NDArray[np.float64]
    flagged: NDArray[np.bool_]
    first_flag_step: NDArray[np.int64]
    trust: NDArray[np.float64]


@dataclass
class _Swarm:
    """One swarm's memory, in arrays: every robot ever heard is a row, in id order.

    Attributes:
        step: the last accepted boundary (-1: none yet).
        robot_ids: (M,) int64, the robots heard there, as given; positions: (M, 2) float64,
            metres, their broadcasts; polygon: (V, 2) float64, metres.
        known: (K,) int64, sorted, the id of each row.
        history: (K, C) float64, each row's log-likelihoods so far in its first ``lengths``
            entries (C grows by doubling, so appending a step costs O(K)).
        lengths: (K,) int64. first_flag: (K,) int64, the action after which the robot was
            first flagged (-1: never). worst: (K,) float64, the lowest statistic so far (inf:
            none yet). last_xy: (K, 2) float64, metres, and last_step: (K,) int64, each
            robot's last broadcast. trust: (K,) float64, at the last decision (1 before).
            current: (K,) float64, the statistic after each robot's last action (NaN:
            undecided).
        running: the criterion's :class:`~swarmguard.detection.RunningStatistic` of every row
            (None for a criterion without one: the statistic is then recomputed over each
            record).
        excluded: ids left out of the tessellation during the last step. settling: id →
            actions still unscored after an exclusion displaced the robot. outside: the ways
            out of the envelope warned of. wheels: id → the state a residual detector's
            prediction carries for the robot (:meth:`~swarmguard.identification.
            OneStepPredictor.robot_state`).
    """

    step: int = -1
    robot_ids: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    positions: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))
    polygon: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))
    known: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    history: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 8)))
    lengths: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    first_flag: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    worst: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    last_xy: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))
    last_step: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    trust: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    current: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    running: RunningStatistic | None = None
    excluded: list[int] = field(default_factory=list)
    settling: dict[int, int] = field(default_factory=dict)
    outside: set[str] = field(default_factory=set)
    wheels: dict[int, dict[str, list[float] | float]] = field(default_factory=dict)

    #: Each per-row array's value for a robot not heard before.
    _FRESH: ClassVar[dict[str, float]] = {
        "history": np.nan,
        "lengths": 0,
        "first_flag": -1,
        "worst": np.inf,
        "last_xy": np.nan,
        "last_step": -1,
        "trust": 1.0,
        "current": np.nan,
    }

    def rows_of(self, ids: NDArray[np.int64]) -> NDArray[np.int64]:
        """The rows of ``ids``, adding a fresh row for each robot not heard before."""
        new = np.setdiff1d(ids, self.known)
        if len(new):
            merged = np.union1d(self.known, new)
            kept = np.searchsorted(merged, self.known)
            for name, fresh in self._FRESH.items():
                before = getattr(self, name)
                grown = np.full((len(merged), *before.shape[1:]), fresh, dtype=before.dtype)
                grown[kept] = before
                setattr(self, name, grown)
            if self.running is not None:
                self.running.grow(kept, len(merged))
            self.known = merged
        return np.searchsorted(self.known, ids)

    def append(self, rows: NDArray[np.int64], values: NDArray[np.float64]) -> None:
        """Add one log-likelihood to each of ``rows`` (distinct)."""
        self._reserve(int(self.lengths[rows].max(initial=0)) + 1)
        self.history[rows, self.lengths[rows]] = values
        self.lengths[rows] += 1

    def append_record(self, row: int, values: list[float]) -> None:
        """Set one row's whole record (a restored state's), replacing what it held."""
        self._reserve(len(values))
        self.history[row, : len(values)] = values
        self.lengths[row] = len(values)

    def _reserve(self, width: int) -> None:
        """Make room for ``width`` log-likelihoods a row, at least doubling when it grows."""
        if width > self.history.shape[1]:
            wider = np.full((len(self.known), max(width, 2 * self.history.shape[1])), np.nan)
            wider[:, : self.history.shape[1]] = self.history
            self.history = wider

    def records(self, rows: NDArray[np.int64]) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """(R, T) log-likelihoods of ``rows`` and which are real (T: the longest record)."""
        lengths = self.lengths[rows]
        values = self.history[rows, : int(lengths.max(initial=0))]
        return values, np.arange(values.shape[1]) < lengths[:, None]


class OnlineDetector:
    """A calibrated detector deciding step by step on one or more swarms.

    Args:
        detector: a :class:`Detector` (a shipped one: ``load_named_detector("hera-lab")``), or
            a detector file's path.
        settle_steps: actions left unscored for the robots an exclusion displaced.
        trust_from: the p-value, as a multiple (> 1) of the level a robot is flagged at,
            below which its trust falls (log-linearly, to 0 at the level); None: full trust
            until flagged, and as a step hook it returns flags only.
        trust_fall: the most a robot's trust may fall in one step, in (0, 1] (1: no limit);
            it rises again at once.
        flag_below: with ``trust_from``, a robot is flagged only once its p-value is at or
            below this multiple, in (0, 1], of the level it would be flagged at (1: there);
            between the two its trust falls to 0 (by at most ``trust_fall`` a step), so it comes
            to cede the most ground, and it stays in the swarm.
        confirm: with ``flag_below`` < 1, a second judge (a :class:`Detector` or a detector
            file's path; say the one-step residual's) that decides beside this one on the same
            broadcasts: a robot between the lower bar and the level is flagged too once the
            second judge flags it. None: the lower bar alone.

    Attributes:
        refused: steps refused so far (repeated or earlier than the swarm's last).
        latest: each swarm's last accepted :class:`OnlineUpdate`, by swarm (what a hook's
            caller reads to see the p-values behind the flags).
        confirming: the second judge's own plain :class:`OnlineDetector` (None without
            ``confirm``); its ``latest`` says whom it flags.

    Example:
        >>> from swarmguard.pretrained import default_detector
        >>> online = OnlineDetector(default_detector())
        >>> square = [[0, 0], [6, 0], [6, 6], [0, 6]]
        >>> _ = online.update(0, [7, 8, 9], [[1.0, 1.0], [3.0, 1.0], [3.0, 5.0]], square)
        >>> update = online.update(1, [7, 8, 9], [[1.2, 1.1], [3.0, 1.4], [3.0, 4.6]], square)
        >>> update.log_likelihood.shape, update.flagged.tolist(), online.update(1, [7], [[1, 1]],
        ...     square).accepted
        ((3,), [False, False, False], False)
    """

    def __init__(
        self,
        detector: Detector | str | os.PathLike[str],
        *,
        settle_steps: int = SETTLE_STEPS,
        trust_from: float | None = None,
        trust_fall: float = 1.0,
        flag_below: float = 1.0,
        confirm: Detector | str | os.PathLike[str] | None = None,
    ) -> None:
        self.detector = detector if isinstance(detector, Detector) else load_detector(detector)
        self._prediction = None
        if isinstance(self.detector.model, ResidualModel):
            self._prediction = prediction_config(self.detector.model)
            if self._prediction is None:
                raise InputError(
                    "detector: its residual model keeps no prediction settings, so a live "
                    "swarm's steps cannot be predicted; fit it with prediction=... (swarmguard "
                    "train --model residual records the dataset's)"
                )
        if isinstance(settle_steps, bool) or not isinstance(settle_steps, int) or settle_steps < 0:
            raise InputError(f"settle_steps: expected an integer >= 0, got {settle_steps!r}")
        if trust_from is not None and not (
            isinstance(trust_from, int | float) and 1 < trust_from < np.inf
        ):
            raise InputError(
                f"trust_from: expected a multiple of the flag level > 1 (or None), got "
                f"{trust_from!r}"
            )
        if not (isinstance(trust_fall, int | float) and 0 < trust_fall <= 1):
            raise InputError(
                f"trust_fall: expected the most trust may fall in a step, in (0, 1], got "
                f"{trust_fall!r}"
            )
        if not (isinstance(flag_below, int | float) and 0 < flag_below <= 1):
            raise InputError(
                f"flag_below: expected a multiple of the flag level in (0, 1], got {flag_below!r}"
            )
        if flag_below < 1 and (trust_from is None or self.detector.calibration.swarm_fdr):
            raise InputError(
                "flag_below: flagging below the level needs trust (trust_from), which takes "
                "the ground of the robots it spares, and a detector without a swarm-wise FDR"
            )
        if confirm is not None and flag_below >= 1:
            raise InputError(
                "confirm: a second judge decides only between the lower bar and the level; "
                "give flag_below < 1 (the lab's 0.75), or no second judge"
            )
        self.confirming = (
            None if confirm is None else OnlineDetector(confirm, settle_steps=settle_steps)
        )
        if self.confirming is not None:  # it flags only robots this detector flags at its
            self.confirming._warns_outside = False  # level: this one's envelope holds the rate
        self._warns_outside = True
        self.flag_below = float(flag_below)
        self.settle_steps = settle_steps
        self.trust_fall = float(trust_fall)
        self.trust_from = None if trust_from is None else float(trust_from)
        self.refused = 0
        self.latest: dict[int, OnlineUpdate] = {}
        self._swarms: dict[int, _Swarm] = {}

    def update(
        self,
        step: int,
        robot_ids: ArrayLike,
        broadcast_positions: ArrayLike,
        polygon: ArrayLike,
        *,
        swarm: int = 0,
        excluded_ids: ArrayLike = (),
        robot_weights: Mapping[int, float] | None = None,
    ) -> OnlineUpdate:
        """Take the broadcasts of boundary ``step`` and decide.

        Args:
            step: the boundary's index (0 before the first action); one more than the last
                accepted step scores actions, a later one only starts anew from here.
            robot_ids: (M,) int, the robots that broadcast (any order, each once).
            broadcast_positions: (M, 2) float64, metres.
            polygon: (V, 2) float64, metres, the deployment area.
            swarm: which swarm (one detector may watch several).
            excluded_ids: robots the swarm left out of its tessellation during the step that
                ends here (the countermeasure): they are in no one's context, as in no one's
                cell, and no action of theirs is scored (their flag stands).
            robot_weights: the robots' power weights (square metres, by id; missing: 0) in
                the swarm's tessellation during that step, where it weighs its cells by trust.

        Warns:
            OutsideEnvelopeWarning: once per swarm and way, when the swarm leaves the sizes,
                run length or area per robot the detector was calibrated on (this detector's
                envelope; a second judge's is not, since it adds no flag beyond this one's).

        Raises:
            InputError: ids and positions of different lengths, a repeated id, NaN or inf
                positions, or a bad polygon.
        """
        ids = np.asarray(robot_ids, dtype=np.int64).reshape(-1)
        positions = np.asarray(broadcast_positions, dtype=np.float64).reshape(-1, 2)
        vertices = np.asarray(polygon, dtype=np.float64)
        if len(ids) != len(positions):
            raise InputError(
                f"robot_ids ({len(ids)}) and broadcast_positions ({len(positions)}): one each"
            )
        if len(np.unique(ids)) != len(ids):
            raise InputError(f"robot_ids: each robot once per step, got {ids.tolist()}")
        if not np.all(np.isfinite(positions)):
            raise InputError("broadcast_positions: NaN or inf; leave a robot out instead")
        if vertices.ndim != 2 or vertices.shape[0] < 3 or vertices.shape[1] != 2:
            raise InputError(f"polygon: expected (V >= 3, 2) metres, got {vertices.shape}")
        if swarm not in self._swarms:
            self._swarms[swarm] = self._new_swarm()
        state = self._swarms[swarm]
        if step <= state.step:
            self.refused += 1
            empty = np.zeros(0)
            return OnlineUpdate(
                step,
                False,
                ids,
                empty,
                empty,
                empty,
                np.zeros(0, bool),
                np.zeros(0, np.int64),
                empty,
            )
        confirmed = self._confirmed(
            step, ids, positions, vertices, swarm, excluded_ids, robot_weights
        )
        scored = np.full(len(ids), np.nan)
        left_out = np.asarray(excluded_ids, dtype=np.int64).reshape(-1)
        if step == state.step + 1 and len(state.robot_ids):
            self._note_exclusions(state, left_out)
            scored = self._score(state, ids, positions, left_out, robot_weights or {})
            for robot in ids[np.isin(ids, list(state.settling))].tolist():
                scored[ids == robot] = np.nan
                state.settling[robot] -= 1
                if state.settling[robot] <= 0:
                    del state.settling[robot]
        state.excluded = sorted(set(left_out.tolist()))
        rows = state.rows_of(ids)
        finite = np.isfinite(scored)
        state.append(rows[finite], scored[finite])
        if state.running is not None:
            state.current[rows[finite]] = state.running.advance(rows[finite], scored[finite])
        state.last_xy[rows] = positions
        state.last_step[rows] = step
        self._warn_outside(state, swarm, len(ids), step, vertices)
        state.step = step
        state.robot_ids = ids.copy()
        state.positions = positions.copy()
        state.polygon = vertices.copy()
        self.latest[swarm] = self._decide(state, step, ids, rows, scored, confirmed)
        return self.latest[swarm]

    def _confirmed(
        self,
        step: int,
        ids: NDArray[np.int64],
        positions: NDArray[np.float64],
        vertices: NDArray[np.float64],
        swarm: int,
        excluded_ids: ArrayLike,
        robot_weights: Mapping[int, float] | None,
    ) -> NDArray[np.bool_]:
        """(M,) bool: the robots the second judge holds flagged after this boundary, given it
        as this detector is (all False without one)."""
        if self.confirming is None:
            return np.zeros(len(ids), dtype=bool)
        second = self.confirming.update(
            step,
            ids,
            positions,
            vertices,
            swarm=swarm,
            excluded_ids=excluded_ids,
            robot_weights=robot_weights,
        )
        return second.flagged if second.accepted else np.zeros(len(ids), dtype=bool)

    def exclusion_evidence(
        self,
        step: int,
        robot_ids: ArrayLike,
        broadcast_positions: ArrayLike,
        candidates: ArrayLike,
        *,
        swarm: int = 0,
        excluded_ids: ArrayLike = (),
        robot_weights: Mapping[int, float] | None = None,
    ) -> float:
        """How much likelier the robots' actions that end at boundary ``step`` are had the
        swarm also left the ``candidates`` out of its tessellation during the step: in nats,
        summed over the robots scored both ways (the candidates not counted). Positive: they
        moved as if the candidates were left out (say, robots obeying flags the detector was
        not told they obey). It changes nothing of what the detector remembers; call it before
        :meth:`update` with the same boundary.

        Args:
            step, robot_ids, broadcast_positions, swarm, excluded_ids, robot_weights: as
                :meth:`update` takes them.
            candidates: ids the swarm may have left out as well.

        Returns:
            The nats; NaN where nothing compares (not the boundary after the swarm's last, or
            no robot scored both ways).
        """
        state = self._swarms.get(swarm)
        ids = np.asarray(robot_ids, dtype=np.int64).reshape(-1)
        positions = np.asarray(broadcast_positions, dtype=np.float64).reshape(-1, 2)
        left_out = np.asarray(excluded_ids, dtype=np.int64).reshape(-1)
        also = np.setdiff1d(np.asarray(candidates, dtype=np.int64).reshape(-1), left_out)
        if state is None or step != state.step + 1 or not len(state.robot_ids) or not also.size:
            return float("nan")
        weights = robot_weights or {}
        wheels = dict(state.wheels)  # a residual detector's scoring drives the wheels on
        as_told = self._score(state, ids, positions, left_out, weights)
        state.wheels = dict(wheels)
        as_if = self._score(state, ids, positions, np.union1d(left_out, also), weights)
        state.wheels = wheels
        both = np.isfinite(as_told) & np.isfinite(as_if) & ~np.isin(ids, also)
        return float((as_if - as_told)[both].sum()) if both.any() else float("nan")

    def _warn_outside(
        self, state: _Swarm, swarm: int, robots: int, step: int, vertices: NDArray[np.float64]
    ) -> None:
        # either orientation: the lab's area files and the published runs go clockwise
        area_m2 = max(float(polygon_area_centroid(v)[0]) for v in (vertices, vertices[::-1]))
        if not self._warns_outside:
            return
        said = self.detector.outside_envelope(n_robots=robots, n_steps=step, area_m2=area_m2)
        for way, line in said.items():
            if way in state.outside:
                continue
            state.outside.add(way)
            warnings.warn(
                f"swarm {swarm} at step {step}: {line}; the false-positive rate is not "
                "promised there",
                OutsideEnvelopeWarning,
                stacklevel=3,
            )

    def _note_exclusions(self, state: _Swarm, excluded: NDArray[np.int64]) -> None:
        """Robots the newly excluded ones displaced (:func:`swarmguard.features.
        displaced_by_exclusion`) settle: their next ``settle_steps`` actions go unscored."""
        new = np.setdiff1d(excluded, state.excluded)
        if self.settle_steps == 0 or len(new) == 0:
            return
        before_ids, seen, _ = self._seen(state)
        vertices = state.polygon[None]
        earlier = ~np.isin(before_ids, state.excluded)[None]
        now = ~np.isin(before_ids, excluded)[None]
        moved = before_ids[
            displaced_by_exclusion(seen[None], earlier, now, vertices, [vertices.shape[1]])[0]
        ]
        for robot in moved.tolist():
            state.settling[robot] = self.settle_steps

    @staticmethod
    def _seen(state: _Swarm) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.bool_]]:
        """What the swarm saw at the last boundary, by robot id: its broadcasts, and the last
        broadcast of each robot missing there for at most ``HELD_BROADCAST_STEPS`` boundaries
        (the robots keep the last message they received); and which of them arrived there."""
        missing_for = state.step - state.last_step
        held = (missing_for > 0) & (missing_for <= HELD_BROADCAST_STEPS)
        ids = np.concatenate([state.robot_ids, state.known[held]])
        positions = np.concatenate([state.positions, state.last_xy[held]])
        order = np.argsort(ids, kind="stable")
        real = np.arange(len(ids)) < len(state.robot_ids)
        return ids[order], positions[order], real[order]

    def _score(
        self,
        state: _Swarm,
        ids: NDArray[np.int64],
        positions: NDArray[np.float64],
        excluded: NDArray[np.int64],
        robot_weights: Mapping[int, float],
    ) -> NDArray[np.float64]:
        """log p of the actions from the last boundary to this one, in its context (without the
        ``excluded`` robots, with the swarm's power weights)."""
        before_ids, before, real = self._seen(state)
        vertices = state.polygon
        taking_part = ~np.isin(before_ids, excluded)
        where = np.minimum(np.searchsorted(before_ids, ids), len(before_ids) - 1)
        both = (before_ids[where] == ids) & taking_part[where] & real[where]
        scored = np.full(len(ids), np.nan)
        weights = np.zeros(len(before_ids))
        if robot_weights:
            weights[:] = [float(robot_weights.get(robot, 0.0)) for robot in before_ids.tolist()]
        if self._prediction is not None:
            scored[both] = self._residual_log_densities(
                state, before_ids, before, taking_part, weights, where[both], positions[both]
            )
            return scored
        if not both.any():
            return scored
        rows = where[both]
        include = np.zeros((1, len(before_ids)), dtype=bool)
        include[0, rows] = True
        model = self.detector.model
        batch = model.encoder.encode(
            before[None],
            taking_part[None],
            vertices[None],
            [len(vertices)],
            include=include,
            weights=weights[None],
        )
        order = np.argsort(rows)  # the encoder emits the included robots in index order
        actions = positions[both][order] - before[rows[order]]
        with torch.no_grad():
            density, _ = model.log_score(
                ModelInput.from_context(batch), torch.as_tensor(actions, dtype=torch.float32)
            )
        values = np.empty(len(rows))
        values[order] = density.double().numpy()
        scored[both] = values
        return scored

    def _residual_log_densities(
        self,
        state: _Swarm,
        before_ids: NDArray[np.int64],
        before: NDArray[np.float64],
        taking_part: NDArray[np.bool_],
        weights: NDArray[np.float64],
        rows: NDArray[np.int64],
        after: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        """A residual detector's log density of the actions of the robots at ``rows`` of what
        the swarm saw at the last boundary, which ended at ``after``: every robot seen there
        drives one predicted step from it, its wheels' state carried from its last one (at
        rest when first seen), in the cells of the robots taking part."""
        predictor = OneStepPredictor(self._prediction, before[None])
        for slot, robot in enumerate(before_ids.tolist()):
            if robot in state.wheels:
                predictor.set_robot_state(0, slot, state.wheels[robot])
        landed = before.copy()
        landed[rows] = after
        features, target, _ = predicted_step_inputs(
            predictor,
            before,
            landed,
            state.polygon,
            state.step,
            participating=taking_part,
            weights=weights,
        )
        for slot, robot in enumerate(before_ids.tolist()):
            state.wheels[robot] = predictor.robot_state(0, slot)
        if len(rows) == 0:
            return np.zeros(0)
        with torch.no_grad():
            return self.detector.model.log_prob(features[rows], target[rows]).double().numpy()

    def _decide(
        self,
        state: _Swarm,
        step: int,
        ids: NDArray[np.int64],
        rows: NDArray[np.int64],
        scored: NDArray[np.float64],
        confirmed: NDArray[np.bool_],
    ) -> OnlineUpdate:
        calibration = self.detector.calibration
        lengths = state.lengths[rows]
        if state.running is not None:
            statistic = state.current[rows]
        else:  # a criterion of another kind: over every record again
            running = calibration.statistic(*state.records(rows))
            decided = lengths > 0
            statistic = np.full(len(ids), np.nan)
            statistic[decided] = running[np.flatnonzero(decided), lengths[decided] - 1]
        # a running statistic's earlier values stay as they were: fold in the new one
        state.worst[rows] = np.fmin(state.worst[rows], statistic)
        swarm_sizes = np.full(len(ids), len(ids))  # the robots heard from at this step
        p_values = calibration.p_values_of(statistic[:, None], swarm_sizes)[:, 0]
        if calibration.swarm_fdr is None:
            current = statistic < calibration.thresholds(swarm_sizes, len(ids))
            if self.flag_below < 1:
                level = calibration.flag_level(len(ids))
                current &= (p_values <= self.flag_below * level) | ((p_values <= level) & confirmed)
        else:
            tested = p_values
            if calibration.mode == "anytime":  # each robot's lowest p-value so far
                tested = calibration.p_values_of(state.worst[rows, None], swarm_sizes)[:, 0]
            current = swarm_flags(
                tested[:, None],
                np.ones((len(ids), 1), bool),
                np.zeros(len(ids)),
                calibration.swarm_fdr,
            )[:, 0]
        newly = current & (state.first_flag[rows] < 0)
        state.first_flag[rows[newly]] = lengths[newly] - 1
        first = state.first_flag[rows]
        flagged = first >= 0 if calibration.mode == "anytime" else current
        return OnlineUpdate(
            trust=self._trust(state, rows, p_values, flagged),
            step=step,
            accepted=True,
            robot_ids=ids,
            log_likelihood=scored,
            statistic=statistic,
            p_values=p_values,
            flagged=flagged,
            first_flag_step=first,
        )

    def _trust(
        self,
        state: _Swarm,
        rows: NDArray[np.int64],
        p_values: NDArray[np.float64],
        flagged: NDArray[np.bool_],
    ) -> NDArray[np.float64]:
        """(M,) how far each robot is trusted: log-linear in its p-value between the flag
        level (0) and ``trust_from`` times it (1), falling by at most ``trust_fall`` since the
        last decision; 1 while undecided, 0 once flagged."""
        if self.trust_from is None:
            return np.where(flagged, 0.0, 1.0)
        level = self.detector.calibration.flag_level(len(rows))
        with np.errstate(divide="ignore"):
            trust = np.log(np.maximum(p_values, 0.0) / level) / np.log(self.trust_from)
        trust = np.clip(np.nan_to_num(trust, nan=1.0, neginf=0.0), 0.0, 1.0)
        if self.trust_fall < 1:
            trust = np.maximum(trust, state.trust[rows] - self.trust_fall)
        trust = np.where(flagged, 0.0, trust)
        state.trust[rows] = trust
        return trust

    def robot_record(self, robot: int, *, swarm: int = 0) -> tuple[NDArray[np.float64], int, int]:
        """What the detector holds of one robot: the log-likelihoods of its actions scored so
        far, the action after which it was first flagged (-1: never) and how many robots its
        swarm heard at the last boundary (empty, -1 and 0 for a robot or swarm not seen).

        Example:
            >>> from swarmguard.pretrained import default_detector
            >>> OnlineDetector(default_detector()).robot_record(3, swarm=1)
            (array([], dtype=float64), -1, 0)
        """
        state = self._swarms.get(swarm)
        if state is None:
            return np.zeros(0), -1, 0
        row = int(np.searchsorted(state.known, robot))
        if row == len(state.known) or state.known[row] != robot:
            return np.zeros(0), -1, len(state.robot_ids)
        values = state.history[row, : state.lengths[row]].copy()
        return values, int(state.first_flag[row]), len(state.robot_ids)

    def __call__(self, view: StepView) -> NDArray[np.bool_] | StepVerdict:
        """As a :data:`swarmguard.simulation.StepHook`: every run of the view is a swarm (by its
        run index), its robots are its padding-free indices; returns the (K, N) robots held
        flagged now (with ``trust_from``, a :class:`~swarmguard.simulation.StepVerdict` with
        the robots' trust too)."""
        flags = np.zeros(view.present.shape, dtype=bool)
        trust = np.ones(view.present.shape)
        for k, run in enumerate(view.runs.tolist()):
            robots = np.flatnonzero(view.present[k])
            polygon = view.polygons[k].vertices
            start = view.broadcast_positions[k, robots]
            if run not in self._swarms:
                self.update(view.step, robots, start, polygon, swarm=run)
            end = start + view.actions[k, robots]
            left_out = np.flatnonzero(view.excluded[k] & view.present[k])
            weights = view.power_weights[k, robots]
            update = self.update(
                view.step + 1,
                robots,
                end,
                polygon,
                swarm=run,
                excluded_ids=left_out,
                robot_weights=dict(zip(robots.tolist(), weights.tolist(), strict=True)),
            )
            flags[k, robots] = update.flagged
            trust[k, robots] = update.trust
        return flags if self.trust_from is None else StepVerdict(flags, trust)

    def state(self) -> dict[str, object]:
        """Everything the detector remembers, JSON-able (see :meth:`restore`); with a second
        judge, its state under ``"confirming"``."""
        state: dict[str, object] = {
            "version": STATE_VERSION,
            "refused": self.refused,
            "swarms": {str(key): _swarm_state(swarm) for key, swarm in self._swarms.items()},
        }
        if self.confirming is not None:
            state["confirming"] = self.confirming.state()
        return state

    def restore(self, state: dict[str, object]) -> None:
        """Go on from what :meth:`state` returned.

        Raises:
            InputError: a state of another version or layout, or one saved with a second
                judge by a detector without one (or the other way round).
        """
        if not isinstance(state, dict) or state.get("version") != STATE_VERSION:
            raise InputError(f"state: expected an online detector state of version {STATE_VERSION}")
        if ("confirming" in state) != (self.confirming is not None):
            saved = "with" if "confirming" in state else "without"
            raise InputError(
                f"state: saved by a detector {saved} a second judge (confirm); restore it into "
                f"one {saved} a second judge"
            )
        if self.confirming is not None:
            self.confirming.restore(state["confirming"])  # type: ignore[arg-type]
        try:
            swarms = {
                int(key): self._swarm_from(value)
                for key, value in state["swarms"].items()  # type: ignore[union-attr]
            }
        except (KeyError, TypeError, ValueError, AttributeError) as error:
            raise InputError(f"state: not an online detector state ({error})") from None
        self._swarms = swarms
        self.latest = {}
        self.refused = int(state.get("refused", 0))  # type: ignore[arg-type]

    def _new_swarm(self, **memory: object) -> _Swarm:
        """A swarm's memory, empty but for ``memory``, with the criterion's running statistic."""
        running = running_statistic(self.detector.calibration.criterion, robots=0)
        return _Swarm(running=running, **memory)  # type: ignore[arg-type]

    def _swarm_from(self, value: dict) -> _Swarm:
        """A swarm's memory from its part of :meth:`state`."""
        swarm = self._new_swarm(
            step=int(value["step"]),
            robot_ids=np.array([int(r) for r in value["robot_ids"]], dtype=np.int64),
            positions=np.array(value["positions"], dtype=np.float64).reshape(-1, 2),
            polygon=np.array(value["polygon"], dtype=np.float64).reshape(-1, 2),
            excluded=[int(r) for r in value["excluded"]],
            settling={int(r): int(v) for r, v in value["settling"].items()},
            wheels={int(r): dict(v) for r, v in value.get("wheels", {}).items()},
        )
        seen = {int(r): (float(x), float(y), int(t)) for r, (x, y, t) in value["last_seen"].items()}
        histories = {int(r): [float(x) for x in v] for r, v in value["log_likelihood"].items()}
        flags = {int(r): int(v) for r, v in value["first_flag_step"].items()}
        trust = {int(r): float(v) for r, v in value.get("trust", {}).items()}
        ids = np.array(sorted({*seen, *histories, *flags, *trust}), dtype=np.int64)
        rows = dict(zip(ids.tolist(), swarm.rows_of(ids).tolist(), strict=True))
        for robot, (x, y, at) in seen.items():
            swarm.last_xy[rows[robot]] = x, y
            swarm.last_step[rows[robot]] = at
        for robot, values in histories.items():
            swarm.append_record(rows[robot], values)
        for robot, first in flags.items():
            swarm.first_flag[rows[robot]] = first
        for robot, level in trust.items():
            swarm.trust[rows[robot]] = level
        values, valid = swarm.records(np.arange(len(ids)))
        if swarm.running is None:
            statistic = self.detector.calibration.statistic(values, valid)
        else:  # replayed action by action, as they came
            statistic = np.full(values.shape, np.nan)
            for action in range(values.shape[1]):
                robots = np.flatnonzero(valid[:, action])
                statistic[robots, action] = swarm.running.advance(robots, values[robots, action])
            last = np.flatnonzero(swarm.lengths)
            swarm.current[last] = statistic[last, swarm.lengths[last] - 1]
        swarm.worst = np.fmin.reduce(np.where(valid, statistic, np.nan), axis=1, initial=np.inf)
        return swarm

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write :meth:`state` to a JSON file, atomically."""
        text = json.dumps(self.state())
        return write_atomic(Path(path), lambda handle: handle.write(text.encode()))

    def load(self, path: str | os.PathLike[str]) -> None:
        """Go on from a file :meth:`save` wrote.

        Raises:
            InputError: a missing, unreadable or foreign file.
        """
        try:
            state = json.loads(Path(path).read_text())
        except (OSError, ValueError) as error:
            raise InputError(f"{path}: not a readable online detector state: {error}") from None
        self.restore(state)


def _swarm_state(swarm: _Swarm) -> dict[str, object]:
    """One swarm's part of :meth:`OnlineDetector.state` (the layout of version 2)."""
    ids = swarm.known.tolist()
    return {
        "step": swarm.step,
        "robot_ids": swarm.robot_ids.tolist(),
        "positions": swarm.positions.tolist(),
        "polygon": swarm.polygon.tolist(),
        "log_likelihood": {
            str(robot): swarm.history[row, :length].tolist()
            for row, (robot, length) in enumerate(zip(ids, swarm.lengths.tolist(), strict=True))
            if length > 0
        },
        "first_flag_step": {
            str(robot): first
            for robot, first in zip(ids, swarm.first_flag.tolist(), strict=True)
            if first >= 0
        },
        "excluded": swarm.excluded,
        "settling": {str(robot): left for robot, left in swarm.settling.items()},
        "last_seen": {
            str(robot): [x, y, at]
            for robot, (x, y), at in zip(
                ids, swarm.last_xy.tolist(), swarm.last_step.tolist(), strict=True
            )
        },
        "trust": {str(robot): t for robot, t in zip(ids, swarm.trust.tolist(), strict=True)},
        "wheels": {str(robot): values for robot, values in swarm.wheels.items()},
    }
