"""The Rerun view: recordings of simulated, imported and watched runs read back with Rerun's own
tools, the viewers on 127.0.0.1 with analytics off, and the errors."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from swarmguard.cli import app
from swarmguard.cli.bridge import area_toml
from swarmguard.data import read_dataset
from swarmguard.detection import OnlineDetector
from swarmguard.errors import ConfigurationError, GeometryError, InputError
from swarmguard.pretrained import load_named_detector

rr = pytest.importorskip("rerun", reason="the view extra (rerun-sdk) is not installed")
from rerun.chunk import RrdReader  # noqa: E402

from swarmguard.viz.rerun_view import (  # noqa: E402
    SwarmRecording,
    launch_viewer,
    private_environment,
    require_rerun,
)

runner = CliRunner()
SQUARE = [[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]]
CLOCKWISE_SQUARE = SQUARE[::-1]


@pytest.fixture(autouse=True)
def _private_home(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Each test's Rerun state (configuration, analytics files) in its own home."""
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "home" / ".cache"))
    monkeypatch.setenv("FORCE_RERUN_ANALYTICS", "1")  # swarmguard must override even this


def _rerun_cli(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", "rerun_cli", *args]
    return subprocess.run(command, capture_output=True, text=True, env=env, timeout=120)


def _verified(path: Path) -> None:
    done = _rerun_cli("rrd", "verify", str(path), env=private_environment())
    assert done.returncode == 0, done.stderr
    assert "verified without error" in done.stderr + done.stdout


def _animate(data: Path, run: int, detector: str, out: Path) -> str:
    """``swarmguard animate DATA --run RUN --detector D --rerun OUT``, its output; the recording
    verified."""
    args = ["animate", str(data), "--run", str(run), "--detector", detector, "--rerun", str(out)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    _verified(out)
    return result.output


def _read(path: Path) -> dict[str, list[dict]]:
    """Every entity's rows (the columns of each chunk as Python values), by entity path."""
    rows: dict[str, list[dict]] = {}
    for chunk in RrdReader(path).stream():
        table = chunk.to_record_batch().to_pydict()
        columns = [name for name in table if name != "rerun.controls.RowId"]
        for values in zip(*(table[name] for name in columns), strict=True):
            rows.setdefault(chunk.entity_path, []).append(dict(zip(columns, values, strict=True)))
    return rows


def _series(rows: dict[str, list[dict]], entity: str) -> dict[int, float]:
    return {
        row["step"]: row["Scalars:scalars"][0]
        for row in rows[entity]
        if row.get("step") is not None and row.get("Scalars:scalars") is not None
    }


def test_analytics_are_off_for_every_rerun_program_swarmguard_starts() -> None:
    environment = private_environment()
    assert environment["CI"] == "1" and "FORCE_RERUN_ANALYTICS" not in environment
    said = _rerun_cli("analytics", "config", env=environment)
    assert said.returncode == 0, said.stderr
    settings = json.loads(said.stdout[said.stdout.index("{") :])
    assert settings["analytics_enabled"] is False
    assert settings["config_file_path"].startswith(environment["XDG_CONFIG_HOME"])
    assert not (Path(os.environ["HOME"]) / ".config" / "rerun").exists()  # the user's: untouched


def test_a_simulated_run_recorded_by_animate_reads_back_with_positions_and_p_values(
    tmp_path: Path,
) -> None:
    data = tmp_path / "sim"
    made = runner.invoke(
        app,
        ["simulate", "--runs", "1", "--antagonists", "spoofing", "--preset", "hera-lab",
         "--seed", "3", "--out", str(data)],
    )  # fmt: skip
    assert made.exit_code == 0, made.output
    out = tmp_path / "run.rrd"
    assert f"recording: {out}" in _animate(data, 0, "hera-lab", out)
    run = read_dataset(data).arrays(0)
    rows = _read(out)
    robots = {row["step"]: row["Points2D:positions"] for row in rows["/map/robots"]}
    assert sorted(robots) == list(range(len(run.broadcast)))
    for step, positions in robots.items():
        np.testing.assert_allclose(positions, run.broadcast[step], atol=1e-5)
    detector = load_named_detector("hera-lab")
    online = OnlineDetector(detector)
    ids = np.arange(len(run.behaviours))
    p_values: dict[int, dict[int, float]] = {int(r): {} for r in ids}
    for step, positions in enumerate(run.broadcast):
        update = online.update(step, ids, positions, run.polygon)
        for robot, p in zip(ids.tolist(), update.p_values.tolist(), strict=True):
            if np.isfinite(p):
                p_values[robot][step] = p
    for robot in ids.tolist():
        recorded = _series(rows, f"/series/p_value/robot_{robot}")
        assert recorded.keys() == p_values[robot].keys()
        np.testing.assert_allclose(list(recorded.values()), list(p_values[robot].values()))
    level = _series(rows, "/series/p_value/flag_level")
    assert set(level.values()) == {detector.calibration.flag_level(len(ids))}
    spoofer = int(np.flatnonzero(run.labels > 0)[0])
    true_rows = [row for row in rows["/map/true"] if row.get("Points2D:labels")]
    assert true_rows and all(row["Points2D:labels"] == [f"{spoofer} true"] for row in true_rows)
    assert "/map/cells" in rows and "/map/expected" in rows and "/map/lloyd_targets" in rows
    assert "/map/rois" in rows and "/series/log_p/robot_0" in rows
    assert "/series/statistic/robot_0" in rows
    assert {row["time"].total_seconds() for row in rows["/map/robots"]} == set(run.time_s)
    blueprints = RrdReader(out).blueprints()
    assert len(blueprints) == 1


def test_an_imported_lab_run_records_with_the_lab_ids_and_cells_of_its_clockwise_polygon(
    reference_sample: Path, tmp_path: Path
) -> None:
    imported = runner.invoke(app, ["import-reference", str(reference_sample), str(tmp_path)])
    assert imported.exit_code == 0, imported.output
    out = tmp_path / "lab.rrd"
    said = _animate(tmp_path / "hardware", 200, "hera-lab", out)
    assert "m² per robot" not in said  # its clockwise polygon has its area
    rows = _read(out)
    cells = [row["LineStrips2D:strips"] for row in rows["/map/cells"] if row.get("step") == 0]
    run = read_dataset(tmp_path / "hardware").arrays(200)
    assert len(cells[0]) == len(run.behaviours)  # every robot has a cell
    assert any(name.startswith("/series/p_value/robot_") for name in rows)


def test_a_watched_log_records_live_and_its_dataset_records_again(tmp_path: Path) -> None:
    from swarmguard.bridge import Broadcast
    from swarmguard.bridge.bus import LogRecorder
    from swarmguard.simulation import PRESETS, simulate

    pytest.importorskip("lcm", reason="the lcm extra is not installed")
    sim = PRESETS["sim"]
    run = simulate([sim.sample(5, antagonists=("weibull",))], sim.simulation_config()).run(0)
    log = tmp_path / "run.lcmlog"
    with LogRecorder(log) as recorder:
        for step, positions in enumerate(run.broadcast_positions):
            for robot, (x, y) in enumerate(positions.tolist()):
                if (step, robot) != (2, 1):  # one broadcast lost
                    data = Broadcast(robot + 1, step, x, y).encode()
                    recorder.write("/robot/euler", data, 1e9 + 3 * step)
    area = tmp_path / "area.toml"
    ids = list(range(1, len(run.behaviours) + 1))
    area.write_text(area_toml(run.scenario.polygon.vertices, ids, 3.0))
    live = tmp_path / "watch.rrd"
    args = ["watch", "--log", str(log), "--area", str(area), "--detector", "default"]
    result = runner.invoke(app, [*args, "--out", str(tmp_path / "watched"), "--rerun", str(live)])
    assert result.exit_code == 0, result.output
    assert "recording:" in result.output
    _verified(live)
    rows = _read(live)
    robots = {row["step"]: row["Points2D:labels"] for row in rows["/map/robots"]}
    assert len(robots) == run.n_steps + 1
    assert [label.split()[0] for label in robots[2]] == [str(r) for r in ids if r != 2]
    assert any(name.startswith("/series/p_value/robot_") for name in rows)
    again = tmp_path / "again.rrd"
    _animate(tmp_path / "watched", 0, "default", again)
    replayed = _read(again)
    for robot in ids:
        np.testing.assert_allclose(
            list(_series(replayed, f"/series/p_value/robot_{robot}").values()),
            list(_series(rows, f"/series/p_value/robot_{robot}").values()),
        )


def test_the_web_viewer_serves_on_loopback_with_analytics_off_and_takes_a_recording() -> None:
    viewer = launch_viewer(web=True)
    try:
        assert viewer.web_url is not None and viewer.web_url.startswith("http://127.0.0.1:")
        assert "127.0.0.1" in viewer.grpc_url
        page = urllib.request.urlopen(viewer.web_url.split("?")[0], timeout=10).read().decode()
        assert re.findall(r'<meta name="rerun-analytics" content="(\w+)"', page) == ["off"]
        with SwarmRecording(SQUARE, viewer=viewer) as recording:
            recording.log_boundary(0, [1, 2], [[1.0, 1.0], [3.0, 1.0]], p_values=[0.5, 0.1])
        assert viewer.process.poll() is None
    finally:
        viewer.close()
    assert not (Path(os.environ["HOME"]) / ".local" / "share" / "rerun" / "analytics").exists()


def test_watch_view_starts_a_viewer_it_names_and_leaves_open(tmp_path: Path) -> None:
    pytest.importorskip("lcm", reason="the lcm extra is not installed")
    area = tmp_path / "area.toml"
    area.write_text(area_toml(np.array(SQUARE), [1, 2], 3.0))
    log = tmp_path / "empty.lcmlog"
    from swarmguard.bridge import Broadcast
    from swarmguard.bridge.bus import LogRecorder

    with LogRecorder(log) as recorder:
        for step in range(3):
            for robot, x in ((1, 1.0), (2, 3.0)):
                recorder.write("/robot/euler", Broadcast(robot, step, x, 1.0).encode(), step)
    args = ["watch", "--log", str(log), "--area", str(area), "--detector", "default", "--view"]
    result = runner.invoke(app, [*args, "--out", str(tmp_path / "watched")], env={"DISPLAY": ""})
    assert result.exit_code == 0, result.output
    found = re.search(r"viewer: (http://127\.0\.0\.1:\d+/\S*)\s+\(Rerun, pid (\d+)", result.output)
    assert found, result.output
    os.kill(int(found.group(2)), 15)


def test_an_interrupted_recording_leaves_no_file(tmp_path: Path) -> None:
    out = tmp_path / "run.rrd"
    with pytest.raises(KeyboardInterrupt), SwarmRecording(SQUARE, path=out) as recording:
        recording.log_boundary(0, [1, 2], [[1.0, 1.0], [3.0, 1.0]])
        raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_a_clockwise_polygon_is_turned_and_bad_input_is_refused(tmp_path: Path) -> None:
    with SwarmRecording(CLOCKWISE_SQUARE, path=tmp_path / "ok.rrd") as recording:
        recording.log_boundary(0, [1, 2], [[1.0, 1.0], [3.0, 1.0]], time_s=0.0)
    cells = _read(tmp_path / "ok.rrd")["/map/cells"][0]["LineStrips2D:strips"]
    assert len(cells) == 2
    with pytest.raises(InputError, match=r"an \.rrd path"):
        SwarmRecording(SQUARE)
    with pytest.raises(InputError, match=r"expected an \.rrd file"):
        SwarmRecording(SQUARE, path=tmp_path / "run.gif")
    with pytest.raises(GeometryError):
        SwarmRecording([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]], path=tmp_path / "line.rrd")
    recording = SwarmRecording(SQUARE, path=tmp_path / "bad.rrd")
    with pytest.raises(InputError, match="broadcast: NaN"):
        recording.log_boundary(0, [1, 2], [[1.0, np.nan], [3.0, 1.0]])
    with pytest.raises(InputError, match="p_values: expected shape"):
        recording.log_boundary(0, [1, 2], [[1.0, 1.0], [3.0, 1.0]], p_values=[0.5])
    recording.discard()
    assert not (tmp_path / "bad.rrd").exists()


def test_animate_needs_an_output_and_says_which_extra_the_view_needs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    result = runner.invoke(app, ["animate", str(tmp_path), "--run", "0"])
    assert result.exit_code == 2 and "--rerun FILE.rrd" in result.output
    monkeypatch.setitem(sys.modules, "rerun", None)
    with pytest.raises(ConfigurationError, match=r"pip install -e \"\.\[view\]\".*rerun-sdk"):
        require_rerun()


@pytest.mark.skipif(shutil.which("rerun") is None, reason="no rerun program on the PATH")
def test_the_native_viewer_starts_headless_on_loopback_and_takes_a_recording() -> None:
    viewer = launch_viewer(web=False, headless=True)
    try:
        assert viewer.web_url is None and viewer.grpc_url.startswith("rerun+http://127.0.0.1:")
        with SwarmRecording(SQUARE, viewer=viewer) as recording:
            recording.log_boundary(0, [1, 2], [[1.0, 1.0], [3.0, 1.0]])
        assert viewer.process.poll() is None
    finally:
        viewer.close()


def test_view_serves_a_recording_on_loopback_and_refuses_what_is_not_one(tmp_path: Path) -> None:
    out = tmp_path / "run.rrd"
    with SwarmRecording(SQUARE, path=out) as recording:
        recording.log_boundary(0, [1, 2], [[1.0, 1.0], [3.0, 1.0]])
    result = runner.invoke(app, ["view", str(out), "--web"])
    assert result.exit_code == 0, result.output
    found = re.search(r"viewer: (http://127\.0\.0\.1:\d+)/\S*\s+\(Rerun, pid (\d+)", result.output)
    assert found, result.output
    try:
        page = urllib.request.urlopen(found.group(1), timeout=10).read().decode()
        assert '<meta name="rerun-analytics" content="off" />' in page
    finally:
        os.kill(int(found.group(2)), 15)
    missing = runner.invoke(app, ["view", str(tmp_path / "none.rrd"), "--web"])
    assert missing.exit_code == 2 and "expected an existing .rrd file" in missing.output


def test_a_live_bus_with_the_countermeasure_records_the_excluded_robot(tmp_path: Path) -> None:
    """The watcher on an in-process bus beside the simulated lab, as `watch --lcm --rerun`."""
    pytest.importorskip("lcm", reason="the lcm extra is not installed")
    from rich.console import Console

    from swarmguard.bridge import LabSetup, Watcher
    from swarmguard.bridge.bus import open_bus
    from swarmguard.bridge.labsim import LabSimulation
    from swarmguard.cli.bridge import WatchOptions, _WatchView
    from swarmguard.pretrained import default_detector
    from swarmguard.simulation import PRESETS

    sim = PRESETS["sim"]
    scenario = sim.sample(3, antagonists=("spoofing",))
    setup = LabSetup(scenario.polygon, tuple(range(1, scenario.n_robots + 1)))
    options = WatchOptions(area=tmp_path, out=tmp_path / "data", rerun=tmp_path / "live.rrd")
    bus = open_bus("memq://")
    watcher = Watcher(default_detector(), setup, countermeasure=True, publish=bus.publish)
    view = _WatchView.open(options, watcher, Console(quiet=True))
    watcher.observe = view
    bus.subscribe("/robot/euler", lambda channel, data: watcher.receive(channel, data))
    run = LabSimulation(scenario, sim.simulation_config(), countermeasure=True, speed=0).run(bus)
    assert view is not None and view.recording.close() == tmp_path / "live.rrd"
    _verified(tmp_path / "live.rrd")
    antagonist = int(np.flatnonzero(run.is_antagonist)[0]) + 1
    flagged_after = int(run.flagged_step[antagonist - 1])
    labels = {
        row["step"]: row["Points2D:labels"] for row in _read(tmp_path / "live.rrd")["/map/robots"]
    }
    assert f"{antagonist} flagged" in labels[flagged_after + 1]
    assert f"{antagonist} excluded" in labels[flagged_after + 2]


@pytest.mark.filterwarnings("ignore::swarmguard.detection.OutsideEnvelopeWarning")
def test_a_trust_weighted_bus_records_each_robots_trust_and_its_power_cells(
    tmp_path: Path,
) -> None:
    """`watch --lcm --trust-weight 0.5 --rerun` beside lab-sim --trust-weight 0.5: the trust
    series is what went over the bus, and the cells drawn are the weighted ones."""
    pytest.importorskip("lcm", reason="the lcm extra is not installed")
    from rich.console import Console

    from swarmguard.bridge import LabSetup, Watcher
    from swarmguard.bridge.bus import open_bus
    from swarmguard.bridge.labsim import LabSimulation
    from swarmguard.cli.bridge import WatchOptions, _WatchView
    from swarmguard.experiments import LAB_TRUST_DEFENCE
    from swarmguard.geometry import voronoi_cells
    from swarmguard.simulation import PRESETS
    from swarmguard.simulation.presets import override_preset

    preset = override_preset(PRESETS["hera-lab"], ["robots=[5, 5]"])
    scenario = preset.sample(4, antagonists=("sneaky",))
    setup = LabSetup(scenario.polygon, (1, 2, 3, 4, 5))
    detector = load_named_detector("hera-lab-residual")
    options = WatchOptions(area=tmp_path, out=tmp_path / "data", rerun=tmp_path / "trust.rrd")
    bus = open_bus("memq://")
    watcher = Watcher(
        detector, setup, countermeasure=True, trust=LAB_TRUST_DEFENCE, publish=bus.publish
    )
    view = _WatchView.open(options, watcher, Console(quiet=True))
    watcher.observe = view
    bus.subscribe("/robot/euler", lambda channel, data: watcher.receive(channel, data))
    lab = LabSimulation(
        scenario, preset.simulation_config(), countermeasure=True, trust_weight=0.5, speed=0
    )
    lab.run(bus)
    assert view is not None and view.recording.close() == tmp_path / "trust.rrd"
    _verified(tmp_path / "trust.rrd")
    rows = _read(tmp_path / "trust.rrd")
    published = {m.step: m for m in lab.trust_heard.values()}
    sneaky = 1  # robot 1 is the antagonist of this scene
    recorded = _series(rows, f"/series/trust/robot_{sneaky}")
    assert recorded == {step: m.trust[sneaky - 1] for step, m in published.items()}
    assert min(recorded.values()) < 1.0
    ceded = min(published, key=lambda step: min(published[step].power_weights))  # most ground
    positions = {row["step"]: row["Points2D:positions"] for row in rows["/map/robots"]}
    weights = np.array(published[ceded].power_weights)
    cells = {row["step"]: row["LineStrips2D:strips"] for row in rows["/map/cells"]}
    voronoi = voronoi_cells(np.array(positions[ceded])[None], setup.polygon.vertices)
    power = voronoi_cells(
        np.array(positions[ceded])[None], setup.polygon.vertices, weights=weights[None]
    )
    drawn = np.concatenate([np.asarray(strip) for strip in cells[ceded]])

    def on(cells: object) -> np.ndarray:
        """Whether each drawn vertex is a vertex of these cells."""
        corners = np.concatenate([cells.polygon(0, k) for k in range(5)])
        return np.linalg.norm(drawn[:, None] - corners[None], axis=-1).min(axis=1) < 1e-4

    assert on(power).all() and not on(voronoi).all()
