"""Rerun recordings of a swarm, live or of a stored run (the optional extra ``view``).

A :class:`SwarmRecording` logs one swarm boundary by boundary, on a ``step`` timeline and, where
the time is known, a ``time`` timeline in seconds:

- ``map/area``: the polygon; ``map/cells``: the Voronoi cells of the robots taking part (their
  power cells where power weights are given: the trust defence);
- ``map/robots``: each robot's broadcast position, coloured by its state (flagged: red and
  large, excluded: dark grey and small, otherwise by its behaviour where known, else by its
  id); ``map/trails``: the broadcast trails; ``map/true``: the true positions, where known and
  not the broadcast ones;
- ``map/rois``: the antagonists' regions of interest; ``map/lloyd_targets``: the centroid of
  each robot's cell; ``map/expected``: the action the model expects, as arrows;
- ``series/log_p/robot_<id>``, ``series/statistic/robot_<id>`` and
  ``series/p_value/robot_<id>``, with the flag level in ``series/p_value/flag_level``; with
  ``trust_series``, ``series/trust/robot_<id>``, the detector's trust in it (0 to 1).

A blueprint lays the map beside the series. The recording goes to an ``.rrd`` file
(written under a temporary name and moved into place by :meth:`SwarmRecording.close`, so an
interrupted job leaves no half-written recording), to a viewer (:func:`launch_viewer`), or both.

Rerun's usage analytics stay off. Every Rerun program swarmguard starts (the native viewer, or
the web viewer's server) runs in :func:`private_environment`: Rerun reads a configuration of
swarmguard's own there, with analytics disabled, instead of the user's. The SDK in this process
only writes files and sends to that viewer, on 127.0.0.1.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarmguard.atomic import write_atomic
from swarmguard.checks import import_extra
from swarmguard.errors import ConfigurationError, InputError
from swarmguard.geometry import ConvexPolygon, cell_centroids, voronoi_cells
from swarmguard.viz.animation import optional_array
from swarmguard.viz.scenario import BEHAVIOUR_COLOURS, EXCLUDED_COLOUR, FLAGGED_COLOUR

__all__ = [
    "ROBOT_COLOURS",
    "TRAIL_STEPS",
    "SwarmRecording",
    "Viewer",
    "launch_viewer",
    "private_environment",
    "require_rerun",
]

#: Each robot's colour in the series (by id, cycling), and on the map where its behaviour is
#: not known.
ROBOT_COLOURS = (
    "#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b",
    "#e377c2", "#bcbd22", "#17becf", "#393b79", "#637939",
)  # fmt: skip
#: A radius of -r draws r points on the screen, whatever the zoom (Rerun's convention).
_UI_POINTS = -1.0
#: The boundaries a trail reaches back.
TRAIL_STEPS = 200


def require_rerun() -> ModuleType:
    """The ``rerun`` module (the ``view`` extra).

    Raises:
        ConfigurationError: it is not installed; the message says how to install it.
    """
    return import_extra("rerun", "view", "the Rerun view", package="rerun-sdk")


def private_environment() -> dict[str, str]:
    """The environment swarmguard starts Rerun programs in: this process's, with Rerun's
    configuration moved to a folder of swarmguard's own whose ``rerun/analytics.json`` disables
    usage analytics, with ``CI`` set (Rerun's other switch for them) and without the variables
    that would force them on or send traces.

    Example:
        >>> environment = private_environment()
        >>> environment["CI"], "FORCE_RERUN_ANALYTICS" in environment
        ('1', False)
    """
    cache = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    folder = Path(cache) / "swarmguard" / "rerun-config"
    config = folder / "rerun" / "analytics.json"
    config.parent.mkdir(parents=True, exist_ok=True)
    settings = {
        "analytics_enabled": False,
        "analytics_id": "0" * 32,
        "metadata": {},
        "config_file_path": str(config),
        "data_dir_path": str(folder / "analytics"),
    }
    text = json.dumps(settings)
    write_atomic(config, lambda handle: handle.write(text.encode()))
    environment = {
        key: value
        for key, value in os.environ.items()
        if key not in ("FORCE_RERUN_ANALYTICS", "TELEMETRY_ENABLED") and not key.startswith("OTEL_")
    }
    environment |= {"XDG_CONFIG_HOME": str(folder), "CI": "1"}
    return environment


@dataclass
class Viewer:
    """A Rerun viewer swarmguard started, on 127.0.0.1.

    Attributes:
        process: the viewer's process. grpc_url: where a recording is sent.
        web_url: the page to open in a browser (None for the native viewer).
    """

    process: subprocess.Popen[bytes]
    grpc_url: str
    web_url: str | None

    @property
    def where(self) -> str:
        """Where to look, for a message: the page to open (or the native window) and the pid
        that stops it."""
        return f"{self.web_url or 'a native window'} (Rerun, pid {self.process.pid}"

    def close(self) -> None:
        """Stop the viewer (a native one the user closes stops by itself)."""
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.process.kill()


def launch_viewer(
    recordings: Sequence[str | os.PathLike[str]] = (),
    *,
    web: bool | None = None,
    headless: bool = False,
    timeout_s: float = 20.0,
) -> Viewer:
    """Start a Rerun viewer on 127.0.0.1 in :func:`private_environment`, and wait until it
    listens.

    Args:
        recordings: ``.rrd`` files for it to show.
        web: serve the web viewer (a page to open in a browser) instead of opening the native
            one; None: the native one where there is a display, else the web one.
        headless: run the native viewer without a window (for tests).
        timeout_s: how long to wait for it to listen.

    Raises:
        ConfigurationError: the ``view`` extra is not installed.
        InputError: the viewer exited or did not listen in time (its last output is quoted).
    """
    require_rerun()
    files = [Path(path) for path in recordings]
    for path in files:
        if path.suffix != ".rrd" or not path.is_file():
            raise InputError(f"recordings: expected an existing .rrd file, got {path}")
    if web is None:
        web = not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    grpc_port = _free_port()
    command = [_rerun_program(), "--bind", "127.0.0.1", "--port", str(grpc_port)]
    web_url = None
    if web:
        web_port = _free_port()
        command += ["--serve-web", "--web-viewer-port", str(web_port)]
        grpc_url = f"rerun+http://127.0.0.1:{grpc_port}/relay"
        web_url = f"http://127.0.0.1:{web_port}/?url={_quoted(grpc_url)}"
    else:
        command += ["--hide-welcome-screen", "--expect-data-soon"]
        command += ["--headless"] if headless else []
        grpc_url = f"rerun+http://127.0.0.1:{grpc_port}/proxy"
    command += [str(path.resolve()) for path in files]
    with tempfile.TemporaryFile() as log:  # the viewer's output, quoted if it fails to start
        process = subprocess.Popen(
            command,
            env=private_environment(),
            stdin=subprocess.DEVNULL,
            stdout=log,
            stderr=log,
            start_new_session=True,  # a Ctrl-C that stops swarmguard leaves the viewer open
        )
        deadline = time.monotonic() + timeout_s
        while not _listening(grpc_port) or (web_url is not None and not _listening(web_port)):
            if process.poll() is not None or time.monotonic() > deadline:
                Viewer(process, grpc_url, web_url).close()
                log.seek(0)
                said = log.read().decode(errors="replace").strip().splitlines()[-3:]
                raise InputError(
                    f"view: the Rerun viewer did not start ({' / '.join(said) or 'no output'})"
                )
            time.sleep(0.05)
    return Viewer(process, grpc_url, web_url)


def _rerun_program() -> str:
    """The Rerun program the ``rerun-sdk`` wheel ships (run directly, so that stopping it stops
    the viewer)."""
    import rerun_cli

    folder = Path(rerun_cli.__file__).parent
    suffix = ".exe" if sys.platform.startswith("win") else ""
    for candidate in (folder / "Rerun.app" / "Contents" / "MacOS" / "Rerun", folder / "rerun"):
        program = candidate.with_name(candidate.name + suffix)
        if program.is_file():
            return str(program)
    raise ConfigurationError(f"view: the rerun-sdk wheel has no Rerun program in {folder}")


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def _listening(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.settimeout(0.2)
        return probe.connect_ex(("127.0.0.1", port)) == 0


def _quoted(url: str) -> str:
    from urllib.parse import quote

    return quote(url, safe="")


@dataclass
class _Robot:
    """What the recording remembers of one robot."""

    colour: str
    trail: deque[tuple[float, float]] = field(default_factory=lambda: deque(maxlen=TRAIL_STEPS))
    styled: set[str] = field(default_factory=set)  # the series given its name and colour


class SwarmRecording:
    """A Rerun recording of one swarm, boundary by boundary (see the module's docstring).

    Args:
        polygon: (V, 2) float64, metres, the area.
        path: the ``.rrd`` file to write (at :meth:`close`), or None.
        viewer: a viewer to send to as it goes (:func:`launch_viewer`), or None.
        behaviours: each robot's behaviour by id, where known (colours the map).
        rois: each antagonist's region of interest by id, (2,) metres.
        flag_level: the p-value a robot is flagged at, drawn as the threshold; None: none.
        name: the recording's id, shown by the viewer.
        trust_series: lay out a series of each robot's trust (the trust defence).

    Raises:
        ConfigurationError: the ``view`` extra is not installed.
        InputError: neither a path nor a viewer, or a path that is not ``.rrd``.
        GeometryError: a polygon that is not convex (V, 2) finite metres.

    Example (with the ``view`` extra)::

        with SwarmRecording(square, path="run.rrd", flag_level=0.01) as recording:
            recording.log_boundary(0, [1, 2], [[1.0, 1.0], [3.0, 1.0]])
    """

    def __init__(
        self,
        polygon: ArrayLike,
        *,
        path: str | os.PathLike[str] | None = None,
        viewer: Viewer | None = None,
        behaviours: Mapping[int, str] | None = None,
        rois: Mapping[int, ArrayLike] | None = None,
        flag_level: float | None = None,
        name: str = "swarm",
        trust_series: bool = False,
    ) -> None:
        rr = require_rerun()
        self.trust_series = trust_series
        self._rr = rr
        self.polygon = ConvexPolygon(polygon).vertices  # counter-clockwise, as cells need
        if path is None and viewer is None:
            raise InputError("view: give an .rrd path to record to, a viewer, or both")
        self.path = None if path is None else Path(path)
        if self.path is not None and self.path.suffix != ".rrd":
            raise InputError(f"rerun: expected an .rrd file, got {self.path}")
        self.behaviours = dict(behaviours or {})
        self.flag_level = flag_level
        self._robots: dict[int, _Robot] = {}
        extent = float(np.max(self.polygon.max(axis=0) - self.polygon.min(axis=0)))
        self._radius = 0.012 * extent
        self._stream = rr.RecordingStream("swarmguard", recording_id=name, send_properties=False)
        sinks: list[Any] = []
        self._partial: Path | None = None
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._partial = self.path.with_name(f".{self.path.stem}.{uuid.uuid4().hex}.tmp.rrd")
            sinks.append(rr.FileSink(self._partial))
        if viewer is not None:
            sinks.append(rr.GrpcSink(viewer.grpc_url))
        self._stream.set_sinks(*sinks, default_blueprint=self.blueprint())
        self._log_static(rois or {})

    def blueprint(self) -> Any:
        """The layout: the map on the left, the p-value, statistic and log p series (and the
        trust, with ``trust_series``) stacked on the right."""
        import rerun.blueprint as rrb

        kinds = [
            ("p_value", "p-value (flagged at the red line)"),
            ("statistic", "the criterion's statistic"),
            ("log_p", "log p of each action"),
        ]
        if self.trust_series:
            kinds.append(("trust", "trust (below 1 a robot cedes ground)"))
        series = [rrb.TimeSeriesView(origin=f"/series/{kind}", name=title) for kind, title in kinds]
        return rrb.Blueprint(
            rrb.Horizontal(
                rrb.Spatial2DView(origin="/map", name="swarm"),
                rrb.Vertical(*series),
                column_shares=[3, 2],
            ),
            rrb.TimePanel(timeline="step", state="collapsed"),
            collapse_panels=True,
        )

    def _log_static(self, rois: Mapping[int, ArrayLike]) -> None:
        rr = self._rr
        outline = np.vstack([self.polygon, self.polygon[:1]])
        self._stream.log("map/area", rr.LineStrips2D([outline], colors=[0, 0, 0]), static=True)
        ids = sorted(robot for robot, roi in rois.items() if np.all(np.isfinite(roi)))
        if ids:
            self._stream.log(
                "map/rois",
                rr.Points2D(
                    [np.asarray(rois[robot], dtype=np.float64) for robot in ids],
                    radii=2.0 * self._radius,
                    colors=[_rgb(self._colour(robot)) for robot in ids],
                    labels=[f"ROI of {robot}" for robot in ids],
                ),
                static=True,
            )
        if self.flag_level is not None:
            self._stream.log(
                "series/p_value/flag_level",
                rr.SeriesLines(colors=_rgb(FLAGGED_COLOUR), names="flag level", widths=2.0),
                static=True,
            )

    def _colour(self, robot: int) -> str:
        behaviour = self.behaviours.get(robot)
        if behaviour is None:
            return ROBOT_COLOURS[robot % len(ROBOT_COLOURS)]
        return BEHAVIOUR_COLOURS.get(behaviour, "#333333")

    def log_boundary(
        self,
        step: int,
        robot_ids: ArrayLike,
        broadcast: ArrayLike,
        *,
        time_s: float | None = None,
        true: ArrayLike | None = None,
        excluded: ArrayLike | None = None,
        flagged: ArrayLike | None = None,
        log_likelihood: ArrayLike | None = None,
        statistic: ArrayLike | None = None,
        p_values: ArrayLike | None = None,
        expected_actions: ArrayLike | None = None,
        trust: ArrayLike | None = None,
        power_weights: ArrayLike | None = None,
    ) -> None:
        """Log one boundary of the M robots that broadcast at it.

        Args:
            step: the boundary (0 before the first action). robot_ids: (M,) int.
            broadcast: (M, 2) float64, metres. time_s: seconds since the run began, or None.
            true: (M, 2) float64, metres, the true positions (None: not known).
            excluded: (M,) bool, left out of the tessellation here. flagged: (M,) bool.
            log_likelihood, statistic, p_values: (M,) float64, of the action that ended here
                and after it (NaN: none).
            expected_actions: (M, 2) float64, metres, the action the model expects next, as a
                displacement from the broadcast position (NaN: none).
            trust: (M,) float64 in [0, 1], the detector's trust in each robot (NaN: none).
            power_weights: (M,) float64, square metres, the weights of the robots' next
                tessellation (None: Voronoi cells).

        Raises:
            InputError: shapes that disagree, or non-finite broadcast positions.
        """
        rr, stream = self._rr, self._stream
        ids = np.asarray(robot_ids, dtype=np.int64).reshape(-1)
        count = len(ids)
        positions = optional_array(broadcast, (count, 2), np.nan, np.float64, "broadcast")
        if not np.all(np.isfinite(positions)):
            raise InputError("broadcast: NaN or inf positions; log only the robots that broadcast")
        left_out = optional_array(excluded, (count,), False, bool, "excluded")
        marked = optional_array(flagged, (count,), False, bool, "flagged")
        actual = optional_array(true, (count, 2), np.nan, np.float64, "true")
        action = optional_array(
            expected_actions, (count, 2), np.nan, np.float64, "expected_actions"
        )
        series = {
            kind: optional_array(values, (count,), np.nan, np.float64, name)
            for kind, name, values in (
                ("log_p", "log_likelihood", log_likelihood),
                ("statistic", "statistic", statistic),
                ("p_value", "p_values", p_values),
                ("trust", "trust", trust),
            )
        }
        weights = (
            None
            if power_weights is None
            else optional_array(power_weights, (count,), 0.0, np.float64, "power_weights")[None]
        )
        stream.set_time("step", sequence=int(step))
        if time_s is not None and np.isfinite(time_s):
            stream.set_time("time", duration=float(time_s))
        for robot, position in zip(ids.tolist(), positions.tolist(), strict=True):
            self._robots.setdefault(robot, _Robot(self._colour(robot)))
            self._robots[robot].trail.append((position[0], position[1]))
        colours = [
            _rgb(EXCLUDED_COLOUR if out else FLAGGED_COLOUR if flag else self._robots[r].colour)
            for r, out, flag in zip(ids.tolist(), left_out, marked, strict=True)
        ]
        labels = [
            f"{r} excluded" if out else f"{r} flagged" if flag else str(r)
            for r, out, flag in zip(ids.tolist(), left_out, marked, strict=True)
        ]
        radii = np.where(left_out, 0.6, np.where(marked, 1.6, 1.0)) * self._radius
        stream.log("map/robots", rr.Points2D(positions, radii=radii, colors=colours, labels=labels))
        stream.log(
            "map/trails",
            rr.LineStrips2D(
                [np.array(self._robots[r].trail) for r in ids.tolist()],
                colors=colours,
                radii=_UI_POINTS * 1.2,
            ),
        )
        self._log_cells(positions, left_out, colours, weights)
        if true is not None:
            apart = np.all(np.isfinite(actual), axis=1) & (
                np.linalg.norm(actual - positions, axis=1) > 1e-9
            )
            stream.log(
                "map/true",
                rr.Points2D(
                    actual[apart],
                    radii=0.7 * self._radius,
                    colors=[colours[k] for k in np.flatnonzero(apart)],
                    labels=[f"{ids[k]} true" for k in np.flatnonzero(apart)],
                ),
            )
        if expected_actions is not None:
            known = np.all(np.isfinite(action), axis=1) & ~left_out
            stream.log(
                "map/expected",
                rr.Arrows2D(
                    origins=positions[known],
                    vectors=action[known],
                    colors=[0, 120, 0],
                    radii=_UI_POINTS * 1.2,
                ),
            )
        if self.flag_level is not None:
            stream.log("series/p_value/flag_level", rr.Scalars(self.flag_level))
        for kind, values in series.items():
            for robot, value in zip(ids.tolist(), values.tolist(), strict=True):
                if np.isfinite(value):
                    self._log_series(kind, robot, value)

    def _log_cells(
        self,
        positions: NDArray[np.float64],
        left_out: NDArray[np.bool_],
        colours: list[Any],
        weights: NDArray[np.float64] | None,
    ) -> None:
        rr = self._rr
        taking_part = ~left_out
        if not taking_part.any():
            return
        cells = voronoi_cells(positions[None], self.polygon, taking_part[None], weights=weights)
        targets = cell_centroids(cells, positions[None])[0]
        outlines = [
            np.vstack([cells.polygon(0, k), cells.polygon(0, k)[:1]])
            for k in np.flatnonzero(taking_part)
            if cells.counts[0, k] > 2
        ]
        self._stream.log(
            "map/cells", rr.LineStrips2D(outlines, colors=[170, 170, 170], radii=_UI_POINTS * 0.8)
        )
        self._stream.log(
            "map/lloyd_targets",
            rr.Points2D(
                targets[taking_part],
                radii=0.5 * self._radius,
                colors=[colours[k] for k in np.flatnonzero(taking_part)],
            ),
        )

    def _log_series(self, kind: str, robot: int, value: float) -> None:
        entity = f"series/{kind}/robot_{robot}"
        state = self._robots[robot]
        if kind not in state.styled:
            self._stream.log(
                entity,
                self._rr.SeriesLines(
                    colors=_rgb(ROBOT_COLOURS[robot % len(ROBOT_COLOURS)]), names=f"robot {robot}"
                ),
                static=True,
            )
            state.styled.add(kind)
        self._stream.log(entity, self._rr.Scalars(value))

    def close(self) -> Path | None:
        """Flush everything, and move the file into place; returns it (None: no file)."""
        self._stream.flush()
        self._stream.disconnect()
        if self._partial is None or self.path is None:
            return None
        os.replace(self._partial, self.path)
        self._partial = None
        return self.path

    def discard(self) -> None:
        """Stop without writing the file (a failed job)."""
        self._stream.disconnect()
        if self._partial is not None:
            self._partial.unlink(missing_ok=True)
            self._partial = None

    def __enter__(self) -> SwarmRecording:
        return self

    def __exit__(self, kind: object, error: object, traceback: object) -> None:
        if kind is None:
            self.close()
        else:
            self.discard()


def _rgb(colour: str) -> tuple[int, int, int]:
    """'#rrggbb' as (r, g, b) 0-255."""
    value = colour.lstrip("#")
    return (int(value[0:2], 16), int(value[2:4], 16), int(value[4:6], 16))
