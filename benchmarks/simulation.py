"""Simulation speed on one core: ``python -m benchmarks.simulation [--runs R] [--steps T]``.

Prints robot-steps per second (one robot-step = one full 3 s deployment step of one robot,
15 control intervals) for the HERA and the kinematic model, on swarms of 20 normal robots in
random polygons, and Voronoi tessellations (cells + centroids) per second of 20-robot swarms,
ours and, for comparison, shapely's (one GEOS call per swarm).
JIT compilation is excluded by a warm-up run.
"""

from __future__ import annotations

import os

for _variable in (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "NUMBA_NUM_THREADS",
):
    os.environ[_variable] = "1"

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from swarmguard.geometry import cell_centroids, pad_polygons, voronoi_cells  # noqa: E402
from swarmguard.simulation import (  # noqa: E402
    Scenario,
    SimulationConfig,
    random_polygon,
    simulate,
)

N_ROBOTS = 20


def _scenarios(n_runs: int, seed: int) -> list[Scenario]:
    rng = np.random.default_rng(seed)
    return [
        Scenario.sample(random_polygon(rng, N_ROBOTS), N_ROBOTS, seed=seed + index)
        for index in range(n_runs)
    ]


def robot_steps_per_second(dynamics: str, n_runs: int, n_steps: int) -> float:
    """Robot-steps per second of the whole deployment loop (geometry, behaviours, dynamics)."""
    config = SimulationConfig(dynamics=dynamics, max_steps=n_steps, convergence_threshold=1e-9)
    simulate(_scenarios(2, seed=999), SimulationConfig(dynamics=dynamics, max_steps=2))
    scenarios = _scenarios(n_runs, seed=0)
    start = time.perf_counter()
    result = simulate(scenarios, config)
    elapsed = time.perf_counter() - start
    return float(np.sum(result.n_steps * result.n_robots)) / elapsed


def voronoi_steps_per_second(n_runs: int, repeats: int = 5) -> float:
    """Tessellations (cells and centroids of all 20 robots) per second."""
    rng = np.random.default_rng(1)
    polygons = [random_polygon(rng, N_ROBOTS) for _ in range(n_runs)]
    vertices, _ = pad_polygons(polygons)
    sites = np.stack(
        [
            Scenario.sample(p, N_ROBOTS, seed=index).start_positions
            for index, p in enumerate(polygons)
        ]
    )
    cell_centroids(voronoi_cells(sites[:2], vertices[:2]), sites[:2])
    start = time.perf_counter()
    for _ in range(repeats):
        cell_centroids(voronoi_cells(sites, vertices), sites)
    return n_runs * repeats / (time.perf_counter() - start)


def shapely_voronoi_steps_per_second(n_runs: int) -> float:
    """The same tessellations with shapely (GEOS), one call per swarm, for comparison."""
    import shapely

    rng = np.random.default_rng(1)
    polygons = [random_polygon(rng, N_ROBOTS) for _ in range(n_runs)]
    sites = [Scenario.sample(p, N_ROBOTS, seed=i).start_positions for i, p in enumerate(polygons)]
    start = time.perf_counter()
    for polygon, points in zip(polygons, sites, strict=True):
        area = polygon.to_shapely()
        regions = shapely.voronoi_polygons(shapely.MultiPoint(points), extend_to=area, ordered=True)
        shapely.centroid(shapely.intersection(np.array(regions.geoms), area))
    return n_runs / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=100, help="runs of 20 robots per batch")
    parser.add_argument("--steps", type=int, default=10, help="deployment steps per run")
    args = parser.parse_args()
    hera = robot_steps_per_second("hera", args.runs, args.steps)
    print(f"robot_steps_per_s_hera: {hera:.0f} robot-steps/s")
    kinematic = robot_steps_per_second("kinematic", args.runs, args.steps)
    print(f"robot_steps_per_s_kinematic: {kinematic:.0f} robot-steps/s")
    print(f"voronoi_steps_per_s_20_robots: {voronoi_steps_per_second(args.runs):.0f} swarm-steps/s")
    shapely_rate = shapely_voronoi_steps_per_second(args.runs)
    print(f"voronoi_steps_per_s_20_robots_shapely: {shapely_rate:.0f} swarm-steps/s")


if __name__ == "__main__":
    main()
