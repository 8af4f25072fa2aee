"""``swarmguard watch``, ``lab-sim`` and ``import-lcm``: the lab bridge from the command line."""

from __future__ import annotations

import math
import time
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from rich.console import Console
from rich.live import Live
from rich.table import Table

from swarmguard.atomic import write_atomic
from swarmguard.bridge import (
    DEFAULT_LAYOUT,
    FLAGS_CHANNEL,
    TRUST_CHANNEL,
    BroadcastLayout,
    Watcher,
    load_lab_setup,
)
from swarmguard.bridge.bus import LogRecorder, open_bus, read_log
from swarmguard.bridge.labsim import LabSimulation
from swarmguard.bridge.steps import Boundary
from swarmguard.detection import OnlineUpdate, Trust, expected_actions
from swarmguard.errors import InputError
from swarmguard.pretrained import load_named_detector
from swarmguard.simulation import RunRecord, load_preset
from swarmguard.simulation.presets import override_preset

if TYPE_CHECKING:
    from swarmguard.viz.rerun_view import SwarmRecording

__all__ = ["WatchOptions", "describe_run", "import_lcm", "run_lab_sim", "status_table", "watch"]


@dataclass(frozen=True)
class WatchOptions:
    """What ``swarmguard watch`` was asked to do (see its ``--help``)."""

    area: Path
    out: Path
    detector: str = "hera-lab-residual"
    lcm: str | None = None
    log: Path | None = None
    record: Path | None = None
    countermeasure: bool = False
    trust: Trust | None = None
    layout: BroadcastLayout = DEFAULT_LAYOUT
    flags_channel: str = FLAGS_CHANNEL
    trust_channel: str = TRUST_CHANNEL
    duration_s: float | None = None
    steps: int | None = None
    overwrite: bool = False
    rerun: Path | None = None
    view: bool = False


def status_table(watcher: Watcher) -> Table:
    """The live table: each robot's last broadcast, log p, p-value and first flag, and with the
    trust defence its trust and the power weight asked of it."""
    table = Table(title="swarmguard watch", caption=_faults(watcher))
    columns = ["robot", "last seen", "log p", "p-value", "flagged since"]
    if watcher.trust is not None:
        columns += ["trust", "weight m²"]
    for column in columns:
        table.add_column(column, justify="right")
    now = time.monotonic()
    for status in watcher.statuses():
        flagged = status.flagged_since >= 0
        row = [
            str(status.robot),
            f"{now - status.last_seen_s:.1f} s ago" if status.last_seen_s <= now else "-",
            _number(status.log_likelihood, ".2f"),
            _number(status.p_value, ".3f"),
            f"[red]step {status.flagged_since}[/red]" if flagged else "-",
        ]
        if watcher.trust is not None:
            row += [_number(status.trust, ".2f"), _number(status.power_weight_m2, ".3f")]
        table.add_row(*row)
    return table


def _number(value: float, spec: str) -> str:
    return "-" if math.isnan(value) else format(value, spec)


def _faults(watcher: Watcher) -> str:
    faults = watcher.faults
    kinds = (
        "missing",
        "malformed",
        "unknown_senders",
        "duplicates",
        "reordered",
        "late",
        "refused",
    )
    steps = len(watcher.boundaries)
    return f"{steps} steps; " + ", ".join(f"{kind} {faults[kind]}" for kind in kinds)


def watch(options: WatchOptions, console: Console) -> tuple[Path, Watcher]:
    """Run a watcher live on a bus or on a log, then write the run received as a dataset."""
    setup = load_lab_setup(options.area)
    detector = load_named_detector(options.detector)
    if options.log is not None and options.record is not None:
        raise InputError("--record: a replay of --log records nothing; record while live")
    if options.log is None and options.lcm is None:
        raise InputError("watch: give --lcm URL (live) or --log FILE (a replay)")
    _refuse_other_dataset(options.out, options.overwrite)
    bus = open_bus(options.lcm) if options.lcm is not None else None
    watcher = Watcher(
        detector,
        setup,
        layout=options.layout,
        flags_channel=options.flags_channel,
        countermeasure=options.countermeasure,
        trust=options.trust,
        trust_channel=options.trust_channel,
        publish=None if bus is None else bus.publish,
    )
    view = _WatchView.open(options, watcher, console)
    watcher.observe = view
    try:
        if options.log is not None:
            _replay(watcher, read_log(options.log), options.steps)
        else:
            _live(watcher, bus, options, console)
    except BaseException:
        if view is not None:
            view.recording.discard()
        raise
    if view is not None:
        recorded = view.recording.close()
        if recorded is not None:
            console.print(f"recording: {recorded}")
    job = {"command": "swarmguard watch", "source": str(options.log or options.lcm)}
    if options.trust is not None:  # the cells were power-weighted: offline scoring refuses it
        job["trust"] = asdict(options.trust)
    path = watcher.write_dataset(options.out, job, overwrite=True)
    console.print(status_table(watcher))
    return path, watcher


class _WatchView:
    """Draws each decision of ``watch`` into a Rerun recording (``--rerun``, ``--view``)."""

    def __init__(self, recording: SwarmRecording, watcher: Watcher) -> None:
        assert watcher.online is not None  # watch always watches with a detector
        self.recording, self.watcher = recording, watcher
        self.detector = watcher.online.detector
        self.polygon = watcher.setup.polygon.vertices
        self.started_s: float | None = None

    @classmethod
    def open(cls, options: WatchOptions, watcher: Watcher, console: Console) -> _WatchView | None:
        """The view ``options`` ask for, of what ``watcher`` decides, with its viewer started
        (None: neither asked)."""
        setup = watcher.setup
        if options.rerun is None and not options.view:
            return None
        from swarmguard.viz.rerun_view import SwarmRecording, launch_viewer

        viewer = None
        if options.view:
            viewer = launch_viewer()
            console.print(
                f"viewer: {viewer.where}; it stays open after watch stops: close it, or kill "
                "that pid)",
                soft_wrap=True,
            )
        size = None if setup.robots is None else len(setup.robots)
        recording = SwarmRecording(
            setup.polygon.vertices,
            path=options.rerun,
            viewer=viewer,
            flag_level=watcher.online.detector.calibration.flag_level(size),
            name=f"swarmguard watch {options.log or options.lcm}",
            trust_series=watcher.trust is not None,
        )
        return cls(recording, watcher)

    def __call__(self, boundary: Boundary, update: OnlineUpdate, excluded: list[int]) -> None:
        ids = update.robot_ids
        positions = np.array([[boundary.broadcasts[r].x, boundary.broadcasts[r].y] for r in ids])
        left_out = np.isin(ids, excluded)
        expected = np.full(positions.shape, np.nan)
        if (~left_out).any():
            expected[~left_out] = expected_actions(
                self.detector.model, self.polygon, positions[~left_out], seed=update.step
            )
        if self.started_s is None:
            self.started_s = boundary.opened_s
        self.recording.log_boundary(
            update.step,
            ids,
            positions,
            time_s=boundary.opened_s - self.started_s,
            excluded=left_out,
            flagged=update.flagged,
            log_likelihood=update.log_likelihood,
            statistic=update.statistic,
            p_values=update.p_values,
            expected_actions=expected,
            **self._trust(update),
        )

    def _trust(self, update: OnlineUpdate) -> dict[str, Any]:
        """With the trust defence, each robot's trust and the power weights of the cells they
        move in next (those the watcher asks of them now)."""
        if self.watcher.trust is None:
            return {}
        weights = self.watcher.power_weights
        return {
            "trust": update.trust,
            "power_weights": [weights[r] for r in update.robot_ids.tolist()],
        }


def _refuse_other_dataset(out: Path, overwrite: bool) -> None:
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise InputError(f"{out}: not empty; give another --out or --overwrite to replace it")


def _replay(
    watcher: Watcher, events: Iterable[tuple[str, bytes, float]], steps: int | None
) -> None:
    for channel, data, time_s in events:
        watcher.tick(time_s)
        watcher.receive(channel, data, time_s)
        if steps is not None and len(watcher.boundaries) >= steps:
            return
    watcher.finish()


def _live(watcher: Watcher, bus: Any, options: WatchOptions, console: Console) -> None:
    recorder = None if options.record is None else LogRecorder(options.record)

    def received(channel: str, data: bytes) -> None:
        if recorder is not None:
            recorder.write(channel, data, time.time())
        watcher.receive(channel, data)

    subscription = bus.subscribe(options.layout.channel, received)
    started = time.monotonic()
    try:
        with Live(status_table(watcher), console=console, refresh_per_second=4) as live:
            while options.duration_s is None or time.monotonic() - started < options.duration_s:
                bus.handle_timeout(50)
                watcher.tick()
                live.update(status_table(watcher))
                if options.steps is not None and len(watcher.boundaries) >= options.steps:
                    break
    except KeyboardInterrupt:
        console.print("stopped")
    finally:
        bus.unsubscribe(subscription)
        watcher.finish()
        if recorder is not None:
            console.print(f"log: {recorder.close()}")


def import_lcm(
    log: Path, area: Path, out: Path, layout: BroadcastLayout, overwrite: bool
) -> tuple[Path, Watcher]:
    """Turn an LCM log of broadcasts into a dataset (no detector runs)."""
    _refuse_other_dataset(out, overwrite)
    watcher = Watcher(None, load_lab_setup(area), layout=layout)
    _replay(watcher, read_log(log), None)
    job = {"command": "swarmguard import-lcm", "source": str(log)}
    return watcher.write_dataset(out, job, overwrite=True), watcher


def run_lab_sim(
    url: str,
    preset_name: str,
    antagonist: str,
    robots: int | None,
    seed: int,
    *,
    speed: float,
    countermeasure: bool,
    flags_timeout_s: float,
    layout: BroadcastLayout,
    flags_channel: str,
    trust_weight: float = 0.0,
    trust_channel: str = TRUST_CHANNEL,
    area_out: Path | None = None,
    start_delay_s: float = 0.0,
) -> RunRecord:
    """Simulate one run of a preset on the bus ``url`` (see :class:`LabSimulation`); with
    ``area_out``, first write the run's area file there (what ``watch --area`` reads) and wait
    ``start_delay_s`` for a watcher to start."""
    preset = load_preset(preset_name)
    if robots is not None:
        preset = override_preset(preset, [f"robots=[{robots}, {robots}]"])
    antagonists = () if antagonist == "none" else (antagonist,)
    scenario = preset.sample(seed, antagonists=antagonists)
    simulation = LabSimulation(
        scenario,
        preset.simulation_config(),
        layout=layout,
        flags_channel=flags_channel,
        countermeasure=countermeasure,
        trust_weight=trust_weight,
        trust_channel=trust_channel,
        speed=speed,
        flags_timeout_s=flags_timeout_s,
    )
    bus = open_bus(url)
    if area_out is not None:
        text = area_toml(
            scenario.polygon.vertices,
            simulation.robot_ids.tolist(),
            simulation.config.communication_interval,
        )
        write_atomic(area_out, lambda handle: handle.write(text.encode()))
    time.sleep(start_delay_s)
    return simulation.run(bus)


def area_toml(vertices: Any, robot_ids: list[int], interval_s: float) -> str:
    """An area file for ``watch --area``."""
    points = ", ".join(f"[{x!r}, {y!r}]" for x, y in vertices.tolist())
    return (
        f"vertices = [{points}]\ncommunication_ids = {robot_ids}\nts_communicate = {interval_s!r}\n"
    )


def describe_run(run: RunRecord, robot_ids: Iterable[int] | None = None) -> list[str]:
    """Lines saying who did what in a simulated lab run."""
    ids = list(robot_ids or range(1, len(run.behaviours) + 1))
    lines = [f"{run.n_steps} steps, {'converged' if run.converged else 'step limit'}"]
    for index, (robot, behaviour) in enumerate(zip(ids, run.behaviours.tolist(), strict=True)):
        flag = run.flagged_step[index]
        lines.append(
            f"robot {robot}: {behaviour}"
            + (f", flagged after step {flag}" if flag >= 0 else "")
            + (", got its ROI" if run.success[index] else "")
        )
    return lines
