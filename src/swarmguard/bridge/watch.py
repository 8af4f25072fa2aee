"""The watcher beside a swarm: broadcasts in, an online detector's decisions out.

A :class:`Watcher` takes raw LCM messages (live from a bus, or from a log), assembles them into
step boundaries (:class:`~swarmguard.bridge.steps.StepAssembler`), runs an
:class:`~swarmguard.detection.OnlineDetector` on each and publishes its decisions as a
``swarmguard_lcm.flags_t`` on the flags channel. It keeps what it received, so that the run can
be written as a dataset when it stops; ``swarmguard evaluate`` on that dataset gives the same
decisions. With ``countermeasure``, it tells the detector that the swarm leaves every flagged
robot out of its tessellation from the next step on, as the robots do that obey the flags.
Without it, the watcher asks at every boundary after a flag whether the robots moved as if they
had left the flagged ones out (:meth:`~swarmguard.detection.OnlineDetector.exclusion_evidence`);
if they did, by more than :data:`OBEYED_EVIDENCE_NATS`, it judges them so from then on and warns
(:class:`ObeyedFlagsWarning`): a watcher that judged robots obeying its flags in cells they no
longer use would flag the honest ones too.

With ``trust`` (the trust defence, :class:`~swarmguard.detection.Trust`) it also
publishes, at every boundary, how far it trusts each robot and the power weight it asks each
robot taking part to take in the next step's tessellation (``swarmguard_lcm.trust_t`` on the trust
channel: ``−weight × (1 − trust) × A / N`` square metres, A the polygon's area and N the robots
taking part, as the simulator's ``SimulationConfig.trust_weight`` weighs them), and judges the
next step's actions in those weighted cells.
"""

from __future__ import annotations

import hashlib
import math
import time
import warnings
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from swarmguard.bridge.area import LabSetup
from swarmguard.bridge.lcmtypes import flags_t, trust_t
from swarmguard.bridge.messages import (
    DEFAULT_LAYOUT,
    Broadcast,
    BroadcastLayout,
    MalformedMessageError,
)
from swarmguard.bridge.steps import Boundary, StepAssembler
from swarmguard.data import DatasetTables, DatasetWriter
from swarmguard.data.observed import observed_run_tables
from swarmguard.detection import (
    Detector,
    OnlineDetector,
    OnlineUpdate,
    OutsideEnvelopeWarning,
    Trust,
)
from swarmguard.errors import InputError, KeywordFix
from swarmguard.models import ResidualModel
from swarmguard.pretrained import online_detector
from swarmguard.simulation import trust_power_weights

__all__ = [
    "FLAGS_CHANNEL",
    "OBEYED_EVIDENCE_NATS",
    "TRUST_CHANNEL",
    "ObeyedFlagsWarning",
    "RobotStatus",
    "Watcher",
]

#: The channel our decisions go on.
FLAGS_CHANNEL = "/swarmguard/flags"

#: The channel the trust defence's trust and power weights go on.
TRUST_CHANNEL = "/swarmguard/trust"

#: Nats by which the swarm's actions must be likelier with the flagged robots left out for a
#: watcher not told of the countermeasure to infer it. Chosen on 40 simulated `hera-lab`
#: swarms each way (seeds 0-39): at the first boundary after a flag, swarms that obeyed the
#: flags gave 8.1 nats and more (`hera-lab-residual`; `hera-lab`: 13.7), and swarms that did
#: not, −3.9 and less at every boundary after a flag. On 40 fresh ones (seeds 1000-1039) the
#: first boundary fell short in 1 of 31 obeying swarms (1 of 29 with `hera-lab`), each
#: inferred at a later boundary, and no boundary of the swarms that did not obey reached 1 nat
#: (`default` on `sim` swarms: 27.3 and more, against −21.6 and less).
OBEYED_EVIDENCE_NATS = 5.0


class ObeyedFlagsWarning(UserWarning):
    """The robots obey the flags although the watcher was not told so (it now judges them as
    leaving the flagged robots out)."""


class UnmeasuredDefenceWarning(UserWarning):
    """The trust defence's lower bar beside a detector it was not measured to hold with: the
    red team measured it with a detector of the one-step residual (``hera-lab-residual``);
    beside a flow (``hera-lab``) it let brute force through (docs/redteam.md)."""


#: Publishes one message: ``publish(channel, data)`` (``lcm.LCM.publish``).
Publish = Callable[[str, bytes], None]

#: Hears of each decision: ``observe(boundary, update, excluded_ids)``, the robots the swarm
#: left out of its tessellation during the step that ended at the boundary (with the trust
#: defence, the watcher's ``power_weights`` are then those it asks for the next step).
Observe = Callable[[Boundary, OnlineUpdate, list[int]], None]


@dataclass(frozen=True)
class RobotStatus:
    """One robot as the live table shows it.

    Attributes:
        robot: its id. last_seen_s: when its last broadcast arrived (the watcher's clock).
        log_likelihood: log p of its last scored action (NaN: none). p_value: of its statistic
        (NaN: undecided). flagged_since: the boundary it was first flagged at (-1: never).
        trust: with the trust defence, its trust at the last boundary, 0 to 1 (NaN: without
        it, or undecided). power_weight_m2: the power weight asked of it for the next step.
    """

    robot: int
    last_seen_s: float
    log_likelihood: float
    p_value: float
    flagged_since: int
    trust: float = math.nan
    power_weight_m2: float = math.nan


def _warm_up(detector: Detector, setup: LabSetup) -> None:
    """Decide one made-up step, so the first real decision does not wait for compilation."""
    centre = setup.polygon.vertices.mean(axis=0)
    starts = np.stack([centre, 0.5 * (centre + setup.polygon.vertices[0])])
    online = OnlineDetector(detector)
    with warnings.catch_warnings():  # a made-up swarm of two: outside any envelope, unsaid
        warnings.simplefilter("ignore", OutsideEnvelopeWarning)
        online.update(0, [0, 1], starts, setup.polygon.vertices)
        online.update(1, [0, 1], starts + 0.01, setup.polygon.vertices)


class Watcher:
    """An online detector fed by a swarm's broadcasts (see the module's docstring).

    Args:
        detector: the detector (``load_named_detector("hera-lab-residual")``); None only records.
        setup: the lab's polygon, robots and interval.
        layout: where the broadcasts are and what they hold.
        flags_channel: where decisions are published.
        countermeasure: the swarm excludes the robots flagged (the detector is told so);
            without it the watcher infers it, should the robots move so.
        trust: the trust defence the swarm takes part in (it needs ``countermeasure``: robots
            that obey the flags and weigh their cells by the published power weights); None:
            flags only.
        trust_channel: where the trust and power weights are published.
        publish: sends a message (``lcm.LCM(url).publish``); None publishes nothing.
        observe: called with every decision (a view that draws them), or None.

    Attributes:
        decisions: every boundary's :class:`~swarmguard.detection.OnlineUpdate`, in order.
        power_weights: the power weights asked of the robots at the last boundary, by id
            (square metres; empty without ``trust``).
        countermeasure_inferred_at: the boundary from which the watcher judged the robots as
            obeying the flags it was not told they obey (None: it was told, or they do not).
        faults: counts of malformed, unknown, duplicate, reordered, late and refused messages.
    """

    def __init__(
        self,
        detector: Detector | None,
        setup: LabSetup,
        *,
        layout: BroadcastLayout = DEFAULT_LAYOUT,
        flags_channel: str = FLAGS_CHANNEL,
        countermeasure: bool = False,
        trust: Trust | None = None,
        trust_channel: str = TRUST_CHANNEL,
        publish: Publish | None = None,
        observe: Observe | None = None,
    ) -> None:
        if trust is not None and not countermeasure:
            raise InputError(
                "trust: the trust defence needs robots that obey the watcher's flags",
                fix=KeywordFix("countermeasure", True, "to say that they do"),
            )
        self.setup, self.layout, self.flags_channel = setup, layout, flags_channel
        self.countermeasure, self.publish, self.observe = countermeasure, publish, observe
        self.trust, self.trust_channel = trust, trust_channel
        self.power_weights: dict[int, float] = {}
        self._trust_given: dict[int, float] = {}
        self.online = None if detector is None else online_detector(detector, trust)
        if (
            trust is not None
            and trust.flag_below < 1
            and trust.confirm is None
            and detector is not None
            and not isinstance(detector.model, ResidualModel)
        ):
            warnings.warn(
                f"the trust defence's lower bar (flag below {trust.flag_below:g} times the "
                "level; watch --trust-flag-below) was measured with a detector of the one-step "
                "residual (hera-lab-residual); beside a flow such as this one (hera-lab) it let "
                "brute force through (docs/redteam.md): give 1 to flag at the level, or a "
                "second judge (--trust-confirm hera-lab-residual)",
                UnmeasuredDefenceWarning,
                stacklevel=2,
            )
        if self.online is not None:
            _warm_up(detector, setup)
            if self.online.confirming is not None:
                _warm_up(self.online.confirming.detector, setup)
        self.assembler = StepAssembler(setup.interval_s, setup.robots)
        self.boundaries: list[Boundary] = []
        self.decisions: list[OnlineUpdate] = []
        self._malformed = 0
        self._flagged_at: dict[int, int] = {}
        self._last_seen: dict[int, float] = {}
        self._latest: dict[int, tuple[float, float]] = {}  # robot: last scored log p, p-value
        self.countermeasure_inferred_at: int | None = None

    @property
    def faults(self) -> Counter[str]:
        """Every fault counted so far, by kind."""
        counts = Counter(self.assembler.faults)
        counts["malformed"] += self._malformed
        counts["refused"] += self.online.refused if self.online is not None else 0
        return counts

    def receive(self, channel: str, data: bytes, time_s: float | None = None) -> list[OnlineUpdate]:
        """Take one message received on ``channel`` at ``time_s`` (default: now); returns the
        decisions of the boundaries it closed."""
        if channel != self.layout.channel:
            return []
        now = time.monotonic() if time_s is None else time_s
        try:
            broadcast = Broadcast.decode(data, self.layout)
        except MalformedMessageError:
            self._malformed += 1
            return []
        if self.setup.robots is None or broadcast.sender in self.setup.robots:
            self._last_seen[broadcast.sender] = now
        return self._decide(self.assembler.offer(broadcast, now))

    def tick(self, time_s: float | None = None) -> list[OnlineUpdate]:
        """Close a boundary that has waited half an interval; call it between messages."""
        return self._decide(self.assembler.tick(time.monotonic() if time_s is None else time_s))

    def finish(self) -> list[OnlineUpdate]:
        """Decide the boundary still open (the stream ended)."""
        return self._decide(self.assembler.finish())

    def _decide(self, boundaries: list[Boundary]) -> list[OnlineUpdate]:
        if self.online is None:
            self.boundaries += boundaries
            return []
        updates = []
        for boundary in boundaries:
            ids = np.array(sorted(boundary.broadcasts), dtype=np.int64)
            positions = np.array(
                [[boundary.broadcasts[r].x, boundary.broadcasts[r].y] for r in ids]
            ).reshape(-1, 2)
            flagged = [r for r, at in self._flagged_at.items() if at < boundary.step]
            if flagged and not self.countermeasure:
                self._infer_countermeasure(boundary, ids, positions, flagged)
            excluded = flagged if self.countermeasure else []
            update = self.online.update(
                boundary.step,
                ids,
                positions,
                self.setup.polygon.vertices,
                excluded_ids=excluded,
                robot_weights=self.power_weights,
            )
            if not update.accepted:
                continue
            for robot in ids[update.flagged].tolist():
                self._flagged_at.setdefault(robot, boundary.step)
            self.boundaries.append(boundary)
            self.decisions.append(update)
            for robot, log_p, p in zip(
                update.robot_ids.tolist(),
                update.log_likelihood.tolist(),
                update.p_values.tolist(),
                strict=True,
            ):
                previous = self._latest.get(robot, (np.nan, np.nan))[0]
                self._latest[robot] = (log_p if np.isfinite(log_p) else previous, p)
            updates.append(update)
            if self.trust is not None:
                self._ask_power_weights(update)
            if self.observe is not None:
                self.observe(boundary, update, excluded)
            if self.publish is not None:
                self.publish(self.flags_channel, self._message(update, boundary))
                if self.trust is not None:
                    self.publish(self.trust_channel, self._trust_message(update, boundary))
        return updates

    def _ask_power_weights(self, update: OnlineUpdate) -> None:
        """Keep the power weights of the next step from this boundary's trust, for judging
        that step: ``−weight × (1 − trust) × A / N`` for the robots taking part, 0 for the
        flagged ones."""
        assert self.trust is not None
        ids = update.robot_ids.tolist()
        taking_part = np.array([[robot not in self._flagged_at for robot in ids]])
        weights = trust_power_weights(
            update.trust[None, :],
            taking_part,
            np.array([self.setup.polygon.area]),
            self.trust.weight,
        )[0].tolist()
        self.power_weights = dict(zip(ids, weights, strict=True))
        self._trust_given = dict(zip(ids, update.trust.tolist(), strict=True))

    def _trust_message(self, update: OnlineUpdate, boundary: Boundary) -> bytes:
        ids = update.robot_ids.tolist()
        message = trust_t()
        message.utime = time.time_ns() // 1000
        message.step = update.step
        message.n_robots = len(ids)
        message.robot_ids = ids
        message.sequences = [boundary.broadcasts[r].sequence for r in ids]
        message.trust = update.trust.tolist()
        message.power_weights = [self.power_weights[r] for r in ids]
        return message.encode()

    def _infer_countermeasure(
        self,
        boundary: Boundary,
        ids: NDArray[np.int64],
        positions: NDArray[np.float64],
        flagged: list[int],
    ) -> None:
        """Take the countermeasure on from this boundary if the robots' actions into it are
        likelier by more than :data:`OBEYED_EVIDENCE_NATS` with the ``flagged`` robots left
        out of their tessellation."""
        evidence = self.online.exclusion_evidence(boundary.step, ids, positions, flagged)
        if not evidence > OBEYED_EVIDENCE_NATS:
            return
        self.countermeasure = True
        self.countermeasure_inferred_at = boundary.step
        warnings.warn(
            f"step {boundary.step}: the robots moved as if they left the flagged robots "
            f"{sorted(flagged)} out of their cells ({evidence:.1f} nats likelier so), so they "
            "obey the flags: from now on the watcher judges them so (give --countermeasure to "
            "say it from the start)",
            ObeyedFlagsWarning,
            stacklevel=2,
        )

    def _message(self, update: OnlineUpdate, boundary: Boundary) -> bytes:
        message = flags_t()
        message.utime = time.time_ns() // 1000
        message.step = update.step
        message.n_robots = len(update.robot_ids)
        message.robot_ids = update.robot_ids.tolist()
        message.sequences = [boundary.broadcasts[r].sequence for r in update.robot_ids.tolist()]
        message.log_likelihood = update.log_likelihood.tolist()
        message.p_values = update.p_values.tolist()
        message.flagged = update.flagged.tolist()
        message.flagged_since = [self._flagged_at.get(r, -1) for r in update.robot_ids.tolist()]
        faults = self.faults
        message.duplicates, message.reordered = faults["duplicates"], faults["reordered"]
        message.malformed, message.unknown_senders = faults["malformed"], faults["unknown_senders"]
        return message.encode()

    def statuses(self) -> list[RobotStatus]:
        """Every robot seen, for the live table."""
        return [
            RobotStatus(
                robot,
                seen,
                *self._latest.get(robot, (np.nan, np.nan)),
                self._flagged_at.get(robot, -1),
                self._trust_given.get(robot, math.nan),
                self.power_weights.get(robot, math.nan),
            )
            for robot, seen in sorted(self._last_seen.items())
        ]

    def dataset_tables(self, run_id: int = 0) -> DatasetTables:
        """The run received so far as dataset tables: one robot per sender (in id order, its
        id in ``hardware_id``), NaN where a robot's broadcast of a boundary did not arrive, and
        the step after which the detector first flagged it (``flagged_step``).

        """
        senders = sorted({r for boundary in self.boundaries for r in boundary.broadcasts})
        steps = self.boundaries[-1].step + 1 if self.boundaries else 0
        broadcast = np.full((steps, len(senders), 2), np.nan)
        times = np.full(steps, np.nan)
        for boundary in self.boundaries:
            times[boundary.step] = boundary.opened_s
            for column, robot in enumerate(senders):
                if robot in boundary.broadcasts:
                    message = boundary.broadcasts[robot]
                    broadcast[boundary.step, column] = (message.x, message.y)
        first = times[np.isfinite(times)][0] if np.isfinite(times).any() else 0.0
        return observed_run_tables(
            run_id=run_id,
            polygon=self.setup.polygon.vertices,
            broadcast=broadcast,
            robot_ids=np.array(senders, dtype=np.int64),
            times_s=times - first,
            interval_s=self.setup.interval_s,
            countermeasure=self.countermeasure,
            flagged_step=[self._flagged_at.get(robot, 0) - 1 for robot in senders],
        )

    def write_dataset(
        self, path: str | Path, job: dict | None = None, *, overwrite: bool = False
    ) -> Path:
        """Write the run received so far as a dataset folder (atomically); returns it.

        Raises:
            InputError: nothing received, or ``path`` holds another dataset (and not
                ``overwrite``).
        """
        if not self.boundaries:
            raise InputError("watch: no step was received, so there is no run to write")
        tables = self.dataset_tables()
        content = hashlib.sha256()
        for column in ("broadcast_x", "broadcast_y", "time_s"):
            content.update(tables.steps.column(column).to_numpy().tobytes())
        job = {**(job or {"command": "swarmguard watch"}), "content_sha256": content.hexdigest()}
        writer = DatasetWriter(path, job, overwrite=overwrite)
        if 0 not in writer.completed_shards():  # else: this very run is there already
            writer.write_shard(0, tables)
        return writer.finish()
