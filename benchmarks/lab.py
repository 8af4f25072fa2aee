"""Lab bridge figures: ``python -m benchmarks.lab [--detector NAME] [--runs N]``.

The decision latency of ``swarmguard watch`` for a swarm of 20 robots: simulated runs (the
``sim`` preset's scenes with 20 robots, one antagonist each, seed 0) are broadcast message by
message on an in-process LCM bus (``memq://``) to a :class:`~swarmguard.bridge.Watcher`; the
latency of a boundary is the time from publishing its last robot's broadcast to receiving the
watcher's ``flags_t`` for it on the bus (decoding, step assembly, the online detector with its
Lloyd targets, encoding and the bus included). It prints the median, p99 and maximum. (A
watcher decides one made-up step when it starts, so its first real decision does not wait for
compilation.)
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from swarmguard.bridge import FLAGS_CHANNEL, Broadcast, LabSetup, Watcher
from swarmguard.bridge.bus import open_bus
from swarmguard.detection import Detector
from swarmguard.pretrained import load_named_detector
from swarmguard.simulation import PRESETS, RunRecord, simulate
from swarmguard.simulation.presets import override_preset

ROBOTS = 20
ANTAGONISTS = ("brute_force", "sneaky", "weibull", "aggressive_weibull", "spoofing")


def decision_latencies_ms(detector_name: str, runs: int) -> list[float]:
    """Milliseconds from each boundary's last broadcast to its flags, over ``runs`` runs."""
    preset = override_preset(PRESETS["sim"], [f"robots=[{ROBOTS}, {ROBOTS}]"])
    scenarios = [preset.sample(seed, antagonists=ANTAGONISTS) for seed in range(runs)]
    detector = load_named_detector(detector_name)
    latencies = []
    for record in simulate(scenarios, preset.simulation_config()).runs():
        latencies += _run_latencies_ms(detector, record)
    return latencies


def _run_latencies_ms(detector: Detector, record: RunRecord) -> list[float]:
    bus = open_bus("memq://")
    ids = tuple(range(1, ROBOTS + 1))
    watcher = Watcher(detector, LabSetup(record.scenario.polygon, ids), publish=bus.publish)
    bus.subscribe("/robot/euler", lambda channel, data: watcher.receive(channel, data))
    heard: list[float] = []
    bus.subscribe(FLAGS_CHANNEL, lambda channel, data: heard.append(time.perf_counter()))
    latencies = []
    for step, positions in enumerate(record.broadcast_positions):
        for robot, (x, y) in enumerate(positions.tolist()):
            sent = time.perf_counter()
            bus.publish("/robot/euler", Broadcast(robot + 1, step, x, y).encode())
        before = len(heard)
        while bus.handle_timeout(0) > 0 or len(heard) == before:
            if len(heard) == before and time.perf_counter() - sent > 5.0:
                raise RuntimeError(f"no flags for step {step} within 5 s")
        latencies.append(1000.0 * (heard[-1] - sent))
    return latencies


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--detector", default="hera-lab")
    parser.add_argument("--runs", type=int, default=10)
    args = parser.parse_args()
    latencies = np.array(decision_latencies_ms(args.detector, args.runs))
    print(f"decision_boundaries_20_robots: {len(latencies)} boundaries")
    print(f"decision_latency_ms_median_20_robots: {np.median(latencies):.1f} ms")
    print(f"decision_latency_ms_p99_20_robots: {np.quantile(latencies, 0.99):.1f} ms")
    print(f"decision_latency_ms_max_20_robots: {latencies.max():.1f} ms")


if __name__ == "__main__":
    main()
