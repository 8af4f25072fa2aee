"""The evasive antagonists: they gain what ground on their region of interest a detector lets
them (:class:`Evasive`), or lie in a way it cannot see (:class:`EvasiveSpoofer`).

It knows a detector (white-box, or a model of its own: grey-box) through an
:class:`ActionGuard`, which proposes the model's own samples at the robot's context and says
which candidate actions would leave the robot unflagged. At every step the
robot weighs its candidates: the model's samples, steps of graded lengths towards its ROI, and
blends of the two; it takes the allowed one that ends nearest its ROI, and when none is
allowed, the one the guard finds least suspicious. It knows its own drive: each candidate is
a step to realise, and the robot sets the target that realises it: all candidates are
screened on the kinematic rule of SPEC §2, and a shortlist of the best again on its own
dynamics (:attr:`PlanContext.predict_positions`), from which it chooses; the guard judges the
step it expects to realise. It broadcasts the truth. This module knows
nothing of models: the guard does (:mod:`swarmguard.redteam`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Protocol

import numpy as np
from numpy.typing import NDArray

from swarmguard.behaviours.base import Behaviour, Broadcast, BroadcastContext, PlanContext
from swarmguard.behaviours.sampling import uniform_in_reach
from swarmguard.behaviours.spoofing import Spoofing
from swarmguard.checks import check_count, check_positive
from swarmguard.geometry import ConvexPolygon

__all__ = [
    "BLENDS",
    "ActionGuard",
    "Evasive",
    "EvasiveSpoofer",
    "EvasiveSpooferState",
    "EvasiveState",
    "candidate_actions",
    "kinematic_step",
]

#: Fractions of the way from a model sample to the full step towards the ROI that are weighed
#: (a normal step is predictable to about a centimetre, so the finest bias is that small).
BLENDS = (0.0, 1 / 128, 1 / 64, 1 / 32, 1 / 16, 1 / 8, 1 / 4, 1 / 2, 1.0)


class ActionGuard(Protocol):
    """What an evasive antagonist knows of the detector that watches it. K robots are asked
    about at once: those of ``robots`` (R, N) bool in the running runs of ``context``, each
    with its run's index in the simulation, ``run_index`` (K,) int64 (with its robot index,
    the key of its record). Every step the robots call :meth:`observe` first. ``margin`` is
    how far above the flag level it keeps a robot's p-value unless told otherwise."""

    margin: float

    def observe(
        self, context: PlanContext, robots: NDArray[np.bool_], run_index: NDArray[np.int64]
    ) -> None:
        """Take in the step's boundary: the actions the robots realised since they last
        planned, as the detector saw them."""
        ...

    def proposals(
        self, context: PlanContext, robots: NDArray[np.bool_], run_index: NDArray[np.int64]
    ) -> NDArray[np.float64]:
        """(K, S, 2) float64, metres: actions the guard's model expects of each robot now."""
        ...

    def judge(
        self,
        context: PlanContext,
        robots: NDArray[np.bool_],
        run_index: NDArray[np.int64],
        actions: NDArray[np.float64],
        margins: NDArray[np.float64] | None = None,
    ) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
        """What the detector would make of each of C candidate actions (K, C, 2) metres:
        ``allowed`` (K, C) bool, taking it keeps the robot unflagged with the guard's margin
        (or each robot's of ``margins``, (K,)); ``suspicion`` (K, C) float64, lower is less
        suspicious (for when none is allowed)."""
        ...


@dataclass(frozen=True)
class EvasiveState:
    """Each evasive robot's run in the simulation, and what a late spender watches.

    Attributes:
        run_index: (R, N) int64, the row's run index (the swarm key of the guard's watcher).
        last_broadcast: (R, N, 2) float64, metres, every robot's broadcast when it last
            planned (NaN before its first plan).
        late: (R, N) bool, the robot spends its margin now (it saw the others settle).
    """

    run_index: NDArray[np.int64]
    last_broadcast: NDArray[np.float64]
    late: NDArray[np.bool_]


def _run_index(robots: NDArray[np.bool_]) -> NDArray[np.int64]:
    """(R, N) int64: each row's run index, the key of the robots' records in their guard."""
    return np.repeat(np.arange(robots.shape[0], dtype=np.int64)[:, None], robots.shape[1], axis=1)


def kinematic_step(
    commands: NDArray[np.float64], speed_limit_m_s: float, interval_s: float, intervals: int
) -> NDArray[np.float64]:
    """(..., 2) metres: how far a robot at rest gets in one step towards targets ``commands``
    (..., 2) metres away, with the velocity command of SPEC §2 (target − position, scaled to
    the per-axis speed limit, recomputed every interval).

    Example:
        >>> kinematic_step(np.array([[0.1, 0.0], [5.0, 0.0]]), 0.4, 0.2, 15).round(3).tolist()
        [[0.096, 0.0], [1.2, 0.0]]
    """
    travelled = np.zeros_like(commands)
    for _ in range(intervals):
        velocity = commands - travelled
        fastest = np.abs(velocity).max(axis=-1, keepdims=True)
        velocity = velocity * np.minimum(1.0, speed_limit_m_s / np.maximum(fastest, 1e-12))
        travelled = travelled + velocity * interval_s
    return travelled


def candidate_actions(
    samples: NDArray[np.float64], towards_roi: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Every blend of each model sample with the full step towards the ROI.

    Args:
        samples: (K, S, 2) float64, metres, actions the model expects of each robot.
        towards_roi: (K, 2) float64, metres.

    Returns:
        (K, S · len(BLENDS), 2) float64: sample + f · (towards_roi − sample) for every f of
        :data:`BLENDS`, the samples' blends in turn.

    Example:
        >>> actions = candidate_actions(np.zeros((1, 1, 2)), np.array([[1.28, 0.0]]))
        >>> actions[0, :, 0].round(4).tolist()
        [0.0, 0.01, 0.02, 0.04, 0.08, 0.16, 0.32, 0.64, 1.28]
    """
    fractions = np.asarray(BLENDS)[None, None, :, None]
    blended = samples[:, :, None] + fractions * (towards_roi[:, None, None] - samples[:, :, None])
    return blended.reshape(len(samples), -1, 2)


@dataclass(frozen=True)
class Evasive(Behaviour):
    """An antagonist that evades the detector its guard knows (label 9).

    Args:
        guard: what it knows of the detector (compared by identity).
        reach: metres; its ROI is drawn uniformly in the polygon within this distance of the
            start, as a Weibull antagonist's (a red-team experiment gives it the scripted
            antagonist's ROI instead).
        max_step_m: metres, the longest step it plans towards its ROI (a step moves at most
            1.2 m per axis, SPEC §2).
        lengths: graded steps straight towards the ROI it also weighs, up to ``max_step_m``.
        shortlist: candidates, the best on the kinematic rule, judged again on the robot's own
            dynamics before it chooses.
        speed_limit_m_s, control_interval_s, control_intervals: the drive it expects
            (SPEC §2: 0.4 m/s per axis, a command every 0.2 s, 15 commands a step).
        late_margin: a late spender: it keeps the guard's margin until every other robot of
            its swarm moved less than ``settled_m`` per axis since it last planned (the swarm
            is about to stop), then this margin for the rest of the run, spending
            at the end what a trust that falls slowly cannot take back in time (None: one
            margin throughout).
        settled_m: metres per axis, the others' steps it takes for settling: about twice the
            loop's convergence threshold (0.05 m in the lab), so that it turns late before the
            swarm would stop.

    Raises:
        ConfigurationError: a non-positive reach, step, speed, interval, late margin or
            settling step, fewer than one length or interval.
    """

    name: ClassVar[str] = "evasive"
    label: ClassVar[int] = 9
    is_antagonist: ClassVar[bool] = True

    guard: ActionGuard
    reach: float = 4.0
    max_step_m: float = 1.2
    lengths: int = 8
    shortlist: int = 6
    speed_limit_m_s: float = 0.4
    control_interval_s: float = 0.2
    control_intervals: int = 15
    late_margin: float | None = None
    settled_m: float = 0.1

    def __post_init__(self) -> None:
        for field_name in ("reach", "max_step_m", "speed_limit_m_s", "control_interval_s"):
            check_positive(f"evasive.{field_name}", getattr(self, field_name))
        check_positive("evasive.settled_m", self.settled_m)
        if self.late_margin is not None:
            check_positive("evasive.late_margin", self.late_margin)
        check_count("evasive.lengths", self.lengths)
        check_count("evasive.shortlist", self.shortlist)
        check_count("evasive.control_intervals", self.control_intervals)

    def sample_roi(
        self, rng: np.random.Generator, polygon: ConvexPolygon, start: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        return uniform_in_reach(rng, polygon, start, self.reach)

    def initial_state(
        self, robots: NDArray[np.bool_], start_positions: NDArray[np.float64]
    ) -> EvasiveState:
        return EvasiveState(
            _run_index(robots), np.full((*robots.shape, 2), np.nan), np.zeros(robots.shape, bool)
        )

    def _margins(
        self, context: PlanContext, robots: NDArray[np.bool_], state: EvasiveState
    ) -> NDArray[np.float64] | None:
        """(K,) each robot's margin this step (None: the guard's): a late spender turns late
        once every other robot of its swarm settled since it last planned."""
        if self.late_margin is None:
            return None
        now = context.broadcast_positions
        moved = np.abs(now - state.last_broadcast).max(axis=-1)  # NaN before the first plan
        others = context.participating & ~robots
        settled = np.where(others, moved < self.settled_m, True).all(axis=1)
        rows = np.nonzero(robots)[0]
        state.late[robots] |= settled[rows] & np.isfinite(state.last_broadcast[robots]).all(-1)
        state.last_broadcast[:] = now
        return np.where(state.late[robots], self.late_margin, self.guard.margin)

    def _drive_for(
        self,
        context: PlanContext,
        robots: NDArray[np.bool_],
        wanted: NDArray[np.float64],
        own_drive: bool,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Targets (K, C, 2) metres that realise the ``wanted`` steps (K, C, 2) as nearly as
        the robots' drives allow, and the steps they realise: by the kinematic rule, then, with
        ``own_drive`` and a context that predicts it, corrected on the robots' own dynamics."""
        positions = context.true_positions[robots][:, None]
        limits = (self.speed_limit_m_s, self.control_interval_s, self.control_intervals)
        commands = wanted.copy()
        for _ in range(6):
            commands = commands + wanted - kinematic_step(commands, *limits)
        reached = kinematic_step(commands, *limits)
        if own_drive and context.predict_positions is not None:
            for _ in range(2):
                reached = context.predict_positions(robots, positions + commands) - positions
                commands = commands + wanted - reached
            reached = context.predict_positions(robots, positions + commands) - positions
        return positions + commands, reached

    def plan(
        self, context: PlanContext, robots: NDArray[np.bool_], state: EvasiveState
    ) -> NDArray[np.float64]:
        positions, rois = context.true_positions[robots], context.rois[robots]
        run_index = state.run_index[robots]
        self.guard.observe(context, robots, run_index)
        margins = self._margins(context, robots, state)
        offset = rois - positions
        distance = np.linalg.norm(offset, axis=-1, keepdims=True)
        towards = offset * np.minimum(1.0, self.max_step_m / np.maximum(distance, 1e-12))
        fractions = np.arange(1, self.lengths + 1) / self.lengths
        wanted = np.concatenate(
            [
                candidate_actions(self.guard.proposals(context, robots, run_index), towards),
                towards[:, None] * fractions[None, :, None],
            ],
            axis=1,
        )
        rows = np.arange(len(wanted))[:, None]
        for own_drive in (False, True):  # screen all on the kinematic rule, the best on its own
            targets, actions = self._drive_for(context, robots, wanted, own_drive)
            allowed, suspicion = self.guard.judge(context, robots, run_index, actions, margins)
            remaining = np.linalg.norm(positions[:, None] + actions - rois[:, None], axis=-1)
            preference = np.where(allowed, remaining, np.inf)
            order = np.lexsort((suspicion, preference), axis=1)
            wanted = wanted[rows, order[:, : self.shortlist]]
        return targets[rows[:, 0], order[:, 0]]


@dataclass(frozen=True)
class EvasiveSpooferState:
    """What an evasive spoofer remembers.

    Attributes:
        run_index: (R, N) int64, the row's run index (the swarm key of the guard's record).
        claim: (R, N, 2) float64, metres, the position it will claim at the next boundary.
    """

    run_index: NDArray[np.int64]
    claim: NDArray[np.float64]


@dataclass(frozen=True)
class EvasiveSpoofer(Behaviour):
    """A spoofer whose claims look normal to the detector its guard knows (label 10).

    It drives straight to its ROI (near a polygon corner, as the scripted spoofer's) while it
    broadcasts a made-up trajectory: from its true start, each claim is its last claim plus the
    action the guard finds least suspicious among the model's samples at the claimed context,
    the motion of a normal robot where it claims to be. It never owns up. From broadcasts alone
    it looks normal; only a check of the claims against something other than the robot's own
    word (neighbours measuring their range to it, a camera) can catch it.

    Args:
        guard: what it knows of the detector (compared by identity).
        reach, offset: of its ROI, as :class:`~swarmguard.behaviours.Spoofing`'s.
    """

    name: ClassVar[str] = "evasive_spoofer"
    label: ClassVar[int] = 10
    is_antagonist: ClassVar[bool] = True

    guard: ActionGuard
    reach: float = 12.0
    offset: float = 1.0

    def __post_init__(self) -> None:
        for field_name in ("reach", "offset"):
            check_positive(f"evasive_spoofer.{field_name}", getattr(self, field_name))

    def sample_roi(
        self, rng: np.random.Generator, polygon: ConvexPolygon, start: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        return Spoofing(reach=self.reach, offset=self.offset).sample_roi(rng, polygon, start)

    def initial_state(
        self, robots: NDArray[np.bool_], start_positions: NDArray[np.float64]
    ) -> EvasiveSpooferState:
        return EvasiveSpooferState(_run_index(robots), start_positions.copy())

    def broadcast(
        self, context: BroadcastContext, robots: NDArray[np.bool_], state: EvasiveSpooferState
    ) -> Broadcast:
        """Its claim (its true position before the first step)."""
        if context.targets_so_far == 0:
            return Broadcast.measured(context.true_positions[robots])
        return Broadcast(state.claim[robots].copy(), np.ones(int(robots.sum()), dtype=bool))

    def plan(
        self, context: PlanContext, robots: NDArray[np.bool_], state: EvasiveSpooferState
    ) -> NDArray[np.float64]:
        run_index = state.run_index[robots]
        self.guard.observe(context, robots, run_index)
        samples = self.guard.proposals(context, robots, run_index)
        _, suspicion = self.guard.judge(context, robots, run_index, samples)
        calmest = samples[np.arange(len(samples)), np.argmin(suspicion, axis=1)]
        state.claim[robots] = context.broadcast_positions[robots] + calmest
        return context.rois[robots]
