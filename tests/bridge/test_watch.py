"""The watcher on a stream of broadcasts, the simulated lab on an in-process bus, logs, the CLI."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from swarmguard.bridge import (
    Broadcast,
    LabSetup,
    ObeyedFlagsWarning,
    UnmeasuredDefenceWarning,
    Watcher,
)
from swarmguard.bridge.bus import LogRecorder, open_bus, require_lcm
from swarmguard.bridge.labsim import LabSimulation
from swarmguard.bridge.lcmtypes import flags_t, trust_t
from swarmguard.cli import app
from swarmguard.cli.bridge import area_toml
from swarmguard.data import read_dataset
from swarmguard.detection import OnlineDetector, OutsideEnvelopeWarning, Trust, score_run
from swarmguard.errors import ConfigurationError, InputError
from swarmguard.models import ResidualModel
from swarmguard.pretrained import default_detector, load_named_detector
from swarmguard.simulation import PRESETS, RunRecord, Scenario, SimulationConfig, simulate
from swarmguard.simulation.presets import override_preset

SIM = PRESETS["sim"]
CHANNEL = "/robot/euler"
runner = CliRunner()


@pytest.fixture(scope="module")
def run() -> object:
    scenario = SIM.sample(5, antagonists=("weibull",))
    return simulate([scenario], SIM.simulation_config()).run(0)


def _feed(watcher: Watcher, run: object, lost: set = frozenset(), faults: bool = False) -> None:
    """Every broadcast of ``run``, robots in a shuffled order each boundary (ids 1..N)."""
    rng = np.random.default_rng(0)
    for step, positions in enumerate(run.broadcast_positions):
        for robot in rng.permutation(len(positions)).tolist():
            if (step, robot) in lost:
                continue
            data = Broadcast(robot + 1, step, *positions[robot]).encode()
            time_s = 3.0 * step + 0.01 * robot
            watcher.receive(CHANNEL, data, time_s)
            if faults:
                watcher.receive(CHANNEL, data, time_s)  # a duplicate
                watcher.receive(CHANNEL, b"\x00" * 5, time_s)  # malformed
                watcher.receive(CHANNEL, Broadcast(99, step, 0.0, 0.0).encode(), time_s)
                watcher.receive("/robot7/euler", data, time_s)  # another channel: ignored
    watcher.finish()


def _record(run: object, log: Path, interval_s: float = 3.0) -> Path:
    """``run``'s broadcasts as an LCM log, one boundary every ``interval_s``."""
    with LogRecorder(log) as recorder:
        for step, positions in enumerate(run.broadcast_positions):
            for robot, (x, y) in enumerate(positions.tolist()):
                data = Broadcast(robot + 1, step, x, y).encode()
                recorder.write(CHANNEL, data, 1e9 + interval_s * step)
    return log


def _watcher(run: object, **settings: object) -> Watcher:
    ids = tuple(range(1, len(run.behaviours) + 1))
    return Watcher(default_detector(), LabSetup(run.scenario.polygon, ids), **settings)


def test_the_watcher_decides_as_offline_and_its_dataset_scores_the_same(
    run: object, tmp_path: Path
) -> None:
    watcher = _watcher(run)
    _feed(watcher, run, faults=True)
    detector = default_detector()
    offline = detector.decide(score_run(detector.model, run.scenario.polygon.vertices,
                                        run.broadcast_positions))  # fmt: skip
    last = watcher.decisions[-1]
    assert [u.step for u in watcher.decisions] == list(range(run.n_steps + 1))
    np.testing.assert_array_equal(last.statistic, offline.final_statistic)
    np.testing.assert_array_equal(last.first_flag_step, offline.first_flag_step)
    assert (
        watcher.faults["duplicates"]
        == watcher.faults["malformed"]
        == len(run.behaviours) * (run.n_steps + 1)
    )
    assert watcher.faults["unknown_senders"] > 0 and watcher.faults["missing"] == 0
    dataset = read_dataset(watcher.write_dataset(tmp_path / "run"))
    assert dataset.robots["hardware_id"].tolist() == list(range(1, len(run.behaviours) + 1))
    again = detector.decide(detector.score(dataset))
    np.testing.assert_array_equal(again.statistic, offline.statistic)
    assert watcher.write_dataset(tmp_path / "run") == tmp_path / "run"  # the same run: kept


def test_lost_broadcasts_are_counted_and_offline_decides_the_same_on_the_dataset(
    run: object, tmp_path: Path
) -> None:
    watcher = _watcher(run)
    _feed(watcher, run, lost={(3, 2), (4, 2), (6, 5), (7, 0)})
    # robot 3 (index 2) is missed at step 3 and no longer waited for at step 4; back at step 5,
    # it is late if the others closed the boundary first, and then waited for again
    assert watcher.faults["missing"] == 3
    dataset = read_dataset(watcher.write_dataset(tmp_path / "lossy"))
    assert np.isnan(dataset.steps["broadcast_x"]).sum() == 4 + watcher.faults["late"]
    detector = default_detector()
    offline = detector.decide(detector.score(dataset))
    np.testing.assert_array_equal(watcher.decisions[-1].statistic, offline.final_statistic)
    flagged_online = {r - 1 for u in watcher.decisions for r in u.robot_ids[u.flagged].tolist()}
    assert flagged_online == set(np.flatnonzero(offline.verdict).tolist())


def test_the_loop_closes_over_an_in_process_bus_as_with_the_hook(tmp_path: Path) -> None:
    scenario = SIM.sample(3, antagonists=("spoofing",))
    config = SIM.simulation_config()
    bus = open_bus("memq://")
    ids = tuple(range(1, scenario.n_robots + 1))
    watcher = Watcher(
        default_detector(),
        LabSetup(scenario.polygon, ids),
        countermeasure=True,
        publish=bus.publish,
    )
    bus.subscribe(CHANNEL, lambda channel, data: watcher.receive(channel, data))
    lab = LabSimulation(scenario, config, countermeasure=True, speed=0)
    over_the_bus = lab.run(bus)
    hooked = simulate(
        [scenario], dataclasses.replace(config, countermeasure=True), step_hook=OnlineDetector(
            default_detector())
    ).run(0)  # fmt: skip
    antagonist = int(np.flatnonzero(over_the_bus.is_antagonist)[0])
    assert over_the_bus.flagged_step[antagonist] >= 0 and not over_the_bus.success.any()
    np.testing.assert_array_equal(over_the_bus.flagged_step, hooked.flagged_step)
    np.testing.assert_array_equal(over_the_bus.true_positions, hooked.true_positions)
    heard = lab.flags_heard[over_the_bus.n_steps]
    assert isinstance(heard, flags_t) and heard.flagged[antagonist]
    assert heard.flagged_since[antagonist] == over_the_bus.flagged_step[antagonist] + 1
    # the dataset records the flags and the countermeasure: offline leaves the excluded robot
    # out of the others' contexts and lets the robots it displaced settle, as online did
    dataset = read_dataset(watcher.write_dataset(tmp_path / "guarded"))
    assert dataset.robots["flagged_step"].tolist() == over_the_bus.flagged_step.tolist()
    offline = default_detector().decide(default_detector().score(dataset))
    np.testing.assert_array_equal(watcher.decisions[-1].statistic, offline.final_statistic)


@dataclasses.dataclass(frozen=True)
class TrustLab:
    """A simulated lab that took part in the trust defence over an in-process bus."""

    scenario: Scenario
    config: SimulationConfig
    trust: Trust
    lab: LabSimulation
    watcher: Watcher
    run: RunRecord


@pytest.fixture(scope="module")
def trust_lab() -> TrustLab:
    """The lab's detector and defence (trust 0.5, flagged below 0.75 of the level) on a sneaky
    antagonist of the hera-lab preset, the watcher and the robots on one bus."""
    preset = override_preset(PRESETS["hera-lab"], ["robots=[5, 5]"])
    scenario = preset.sample(4, antagonists=("sneaky",))
    config = preset.simulation_config()
    trust = Trust(0.5, 8.0, 0.1, flag_below=0.75)
    bus = open_bus("memq://")
    watcher = Watcher(
        load_named_detector("hera-lab-residual"), LabSetup(scenario.polygon, tuple(range(1, 6))),
        countermeasure=True, trust=trust, publish=bus.publish,
    )  # fmt: skip
    bus.subscribe(CHANNEL, lambda channel, data: watcher.receive(channel, data))
    lab = LabSimulation(scenario, config, countermeasure=True, trust_weight=0.5, speed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OutsideEnvelopeWarning)
        run = lab.run(bus)
    return TrustLab(scenario, config, trust, lab, watcher, run)


@pytest.mark.filterwarnings("ignore::swarmguard.detection.OutsideEnvelopeWarning")
def test_the_trust_defence_closes_over_the_bus_as_with_the_hook(trust_lab: TrustLab) -> None:
    """The watcher publishes each robot's trust and power weight, the simulated robots weigh
    their cells by it, and the run is the hook's to the bit."""
    scenario, config, trust, lab = (
        trust_lab.scenario, trust_lab.config, trust_lab.trust, trust_lab.lab
    )  # fmt: skip
    over_the_bus, detector = trust_lab.run, load_named_detector("hera-lab-residual")
    hooked = simulate(
        [scenario],
        dataclasses.replace(config, countermeasure=True, trust_weight=trust.weight),
        step_hook=OnlineDetector(detector, **Trust.detector_options(trust)),
    ).run(0)
    np.testing.assert_array_equal(over_the_bus.true_positions, hooked.true_positions)
    np.testing.assert_array_equal(over_the_bus.flagged_step, hooked.flagged_step)
    flags_only = simulate(
        [scenario], dataclasses.replace(config, countermeasure=True),
        step_hook=OnlineDetector(detector),
    ).run(0)  # fmt: skip
    moved = over_the_bus.true_positions - flags_only.true_positions  # the weights moved robots
    assert over_the_bus.n_steps == flags_only.n_steps and np.abs(moved).max() > 0.1
    antagonist = int(np.flatnonzero(over_the_bus.is_antagonist)[0])
    heard = [lab.trust_heard[sequence] for sequence in sorted(lab.trust_heard)]
    assert all(isinstance(message, trust_t) for message in heard)
    assert min(message.trust[antagonist] for message in heard) < 1.0  # the weights were tried
    for message in heard:  # −weight (1 − trust) A / N for the robots taking part, 0 if flagged
        flags = lab.flags_heard[message.sequences[0]]
        taking_part = ~np.array(flags.flagged)
        per_robot = scenario.polygon.area / taking_part.sum()
        expected = np.where(taking_part, -0.5 * (1 - np.array(message.trust)) * per_robot, 0.0)
        np.testing.assert_allclose(message.power_weights, expected, rtol=1e-12)
    last = heard[-1]
    assert trust_lab.watcher.power_weights == dict(
        zip(last.robot_ids, last.power_weights, strict=True)
    )


def test_watch_replays_a_trust_weighted_run_and_offline_scoring_refuses_it(
    trust_lab: TrustLab, tmp_path: Path
) -> None:
    """``watch --log --countermeasure --trust-weight 0.5`` (the lab's defence by default)
    decides a recorded trust-weighted run as the watcher beside it did, records the defence,
    and scoring the dataset offline (in cells without the weights) is refused."""
    run, interval_s = trust_lab.run, trust_lab.config.communication_interval
    log = _record(run, tmp_path / "run.lcmlog", interval_s)
    area = tmp_path / "area.toml"
    area.write_text(area_toml(run.scenario.polygon.vertices, [1, 2, 3, 4, 5], interval_s))
    replay = ["watch", "--log", str(log), "--area", str(area), "--countermeasure"]
    result = runner.invoke(app, [*replay, "--trust-weight", "0.5", "--out", str(tmp_path / "w")])
    assert result.exit_code == 0, result.output
    assert "trust" in result.output and "weight m²" in result.output  # the live table's columns
    assert "lower bar" not in result.output  # measured with hera-lab-residual, the default
    beside_the_flow = [*replay, "--trust-weight", "0.5", "--detector", "hera-lab", "--steps", "1"]
    warned = runner.invoke(app, [*beside_the_flow, "--out", str(tmp_path / "flow")])
    assert warned.exit_code == 0, warned.output
    assert "warning: the trust defence's lower bar" in warned.output
    second = ["--trust-confirm", "hera-lab-residual", "--out", str(tmp_path / "second")]
    confirmed = runner.invoke(app, [*beside_the_flow, *second])
    assert confirmed.exit_code == 0, confirmed.output
    assert "lower bar" not in confirmed.output  # the second judge is the measured fix
    assert confirmed.output.count("not promised") == warned.output.count("not promised")
    job = read_dataset(tmp_path / "second").manifest["job"]
    assert job["trust"]["confirm"] == "hera-lab-residual"
    unknown = runner.invoke(app, [*beside_the_flow, "--trust-confirm", "no-such-detector"])
    assert unknown.exit_code != 0 and "--trust-confirm" in unknown.output
    untrusting = runner.invoke(app, [*replay, "--trust-confirm", "hera-lab-residual"])
    assert untrusting.exit_code != 0 and "--trust-weight" in untrusting.output
    dataset = read_dataset(tmp_path / "w")
    assert dataset.robots["flagged_step"].tolist() == run.flagged_step.tolist()
    assert dataset.manifest["job"]["trust"] == dataclasses.asdict(trust_lab.trust)
    flags_only = runner.invoke(app, [*replay, "--out", str(tmp_path / "f")])  # judged unweighted
    assert flags_only.exit_code == 0 and "weight m²" not in flags_only.output
    assert read_dataset(tmp_path / "f").robots["flagged_step"].tolist() != run.flagged_step.tolist()
    detector = load_named_detector("hera-lab-residual")
    with pytest.raises(InputError, match="trust defence"):
        detector.score(dataset)
    refused = runner.invoke(app, [*replay, "--trust-weight", "0.5", "--trust-below", "1"])
    assert refused.exit_code == 2 and "--trust-below: expected" in refused.output
    alone = runner.invoke(app, ["lab-sim", "--lcm", "memq://", "--trust-weight", "0.5"])
    assert alone.exit_code == 2 and "--countermeasure" in alone.output


def test_the_trust_defence_needs_robots_that_obey() -> None:
    setup = LabSetup(SIM.sample(0).polygon, (1, 2, 3))
    with pytest.raises(InputError, match="countermeasure"):
        Watcher(default_detector(), setup, trust=Trust(0.5, 8.0))
    with pytest.raises(InputError, match="countermeasure"):
        LabSimulation(SIM.sample(0), SIM.simulation_config(), trust_weight=0.5)


def test_the_lower_bar_beside_a_flow_warns() -> None:
    """The lower bar was measured to hold with the residual detector; beside the flow
    ``hera-lab`` the red team's brute force got through it, so a watcher says so."""
    setup = LabSetup(SIM.sample(0).polygon, (1, 2, 3))
    lower_bar = Trust(0.5, 8.0, 0.1, flag_below=0.75)
    flow, residual = load_named_detector("hera-lab"), load_named_detector("hera-lab-residual")
    with pytest.warns(UnmeasuredDefenceWarning, match="--trust-flag-below"):
        Watcher(flow, setup, countermeasure=True, trust=lower_bar)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UnmeasuredDefenceWarning)
        Watcher(residual, setup, countermeasure=True, trust=lower_bar)
        at_the_level = dataclasses.replace(lower_bar, flag_below=1.0)
        Watcher(flow, setup, countermeasure=True, trust=at_the_level)
        confirmed = dataclasses.replace(lower_bar, confirm="hera-lab-residual")
        watcher = Watcher(flow, setup, countermeasure=True, trust=confirmed)
    assert watcher.online is not None and watcher.online.confirming is not None
    assert isinstance(watcher.online.confirming.detector.model, ResidualModel)
    with pytest.raises(ConfigurationError, match="trust_flag_below"):
        Trust(0.5, 8.0, 0.1, confirm="hera-lab-residual")  # no band for a second judge
    with pytest.raises(ConfigurationError, match="trust_confirm"):
        Trust(0.5, 8.0, 0.1, flag_below=0.75, confirm="")
    assert "once `hera-lab-residual` flags it too" in confirmed.words


@pytest.mark.filterwarnings("ignore::swarmguard.detection.OutsideEnvelopeWarning")
@pytest.mark.parametrize("obeyed", [True, False], ids=["robots-obey", "robots-ignore"])
def test_a_watcher_not_told_infers_that_the_robots_obey_its_flags(obeyed: bool) -> None:
    """The docs' simulated lab (seed 3): the sneaky robot is flagged after step 6. Judged in
    cells the robots no longer used, every honest robot was flagged after it; a watcher that
    infers the countermeasure flags none, and one beside robots that ignore the flags infers
    nothing."""
    preset = override_preset(PRESETS["hera-lab"], ["robots=[5, 5]"])
    scenario = preset.sample(3, antagonists=("sneaky",))
    bus = open_bus("memq://")
    watcher = Watcher(
        load_named_detector("hera-lab-residual"),
        LabSetup(scenario.polygon, tuple(range(1, 6))),
        publish=bus.publish,
    )
    bus.subscribe(CHANNEL, lambda channel, data: watcher.receive(channel, data))
    lab = LabSimulation(scenario, preset.simulation_config(), countermeasure=obeyed, speed=0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ObeyedFlagsWarning)
        result = lab.run(bus)
    antagonist = int(np.flatnonzero(result.is_antagonist)[0])
    assert result.flagged_step[antagonist] >= 0
    assert (result.flagged_step[~result.is_antagonist] == -1).all()
    inferred = [w for w in caught if issubclass(w.category, ObeyedFlagsWarning)]
    if obeyed:
        assert watcher.countermeasure and watcher.countermeasure_inferred_at is not None
        assert len(inferred) == 1 and "--countermeasure" in str(inferred[0].message)
    else:
        assert not watcher.countermeasure and not inferred


def test_a_recorded_log_replays_and_imports_to_the_same_decisions(
    run: object, tmp_path: Path
) -> None:
    log = _record(run, tmp_path / "run.lcmlog")
    area = tmp_path / "area.toml"
    ids = list(range(1, len(run.behaviours) + 1))
    area.write_text(area_toml(run.scenario.polygon.vertices, ids, 3.0))
    replay = ["watch", "--log", str(log), "--area", str(area), "--detector", "default"]
    result = runner.invoke(app, [*replay, "--out", str(tmp_path / "replayed")])
    assert result.exit_code == 0, result.output
    assert "flagged since" in result.output and f"{run.n_steps + 1} steps" in result.output
    imported = runner.invoke(
        app, ["import-lcm", str(log), "--area", str(area), "--out", str(tmp_path / "imported")]
    )
    assert imported.exit_code == 0, imported.output
    detector = default_detector()
    offline = detector.decide(score_run(detector.model, run.scenario.polygon.vertices,
                                        run.broadcast_positions))  # fmt: skip
    for name in ("replayed", "imported"):
        decided = detector.decide(detector.score(read_dataset(tmp_path / name)))
        np.testing.assert_array_equal(decided.first_flag_step, offline.first_flag_step)
    again = runner.invoke(app, [*replay, "--out", str(tmp_path / "replayed")])
    assert again.exit_code == 2 and "--overwrite" in again.output


def test_a_log_written_here_replays_in_another_process(run: object, tmp_path: Path) -> None:
    log = _record(run, tmp_path / "run.lcmlog")
    area = tmp_path / "area.json"
    area.write_text(json.dumps({"vertices": run.scenario.polygon.vertices.tolist()}))
    command = [sys.executable, "-m", "swarmguard", "import-lcm", str(log), "--area", str(area)]
    done = subprocess.run([*command, "--out", str(tmp_path / "data")], capture_output=True)
    assert done.returncode == 0, done.stderr.decode()
    dataset = read_dataset(tmp_path / "data")
    broadcast = dataset.steps[["broadcast_x", "broadcast_y"]].to_numpy()
    np.testing.assert_array_equal(broadcast, run.broadcast_positions.reshape(-1, 2))


def test_lab_sim_runs_alone_on_a_bus_and_writes_its_area_file(tmp_path: Path) -> None:
    area = tmp_path / "area.toml"
    args = ["lab-sim", "--lcm", "memq://", "--speed", "0", "--flags-timeout", "0", "--seed", "3"]
    result = runner.invoke(app, [*args, "--robots", "4", "--area-out", str(area)])
    assert result.exit_code == 0, result.output
    assert "robot 1:" in result.output and "sneaky" in result.output
    assert "communication_ids = [1, 2, 3, 4]" in area.read_text()


def test_without_lcm_the_commands_say_which_extra_to_install(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setitem(sys.modules, "lcm", None)
    with pytest.raises(ConfigurationError, match=r"pip install -e \"\.\[lcm\]\""):
        require_lcm()
    result = runner.invoke(app, ["lab-sim", "--lcm", "memq://", "--speed", "0"])
    assert result.exit_code == 2 and "optional extra" in result.output
