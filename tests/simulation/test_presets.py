"""Scenario presets: bounds over many seeds, settings files, clear errors."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from swarmguard.errors import ConfigurationError
from swarmguard.simulation import PRESETS, Realism, ScenarioPreset, load_preset
from swarmguard.simulation.presets import (
    HERA_LAB_CAUTIOUS_IDENTIFICATION,
    HERA_LAB_IDENTIFICATION,
    preset_toml,
)


@pytest.mark.parametrize("name", ["sim", "hardware", "hera-lab", "hera-lab-cautious", "realistic"])
def test_presets_stay_inside_their_bounds(name: str) -> None:
    preset = PRESETS[name]
    for seed in range(150):
        scenario = preset.sample(seed, antagonists=["sneaky", "weibull"], per_run=2)
        polygon = scenario.polygon
        extent = np.ptp(polygon.vertices, axis=0)
        assert preset.robots[0] <= scenario.n_robots <= preset.robots[1]
        assert preset.vertices[0] <= polygon.n_vertices <= preset.vertices[1]
        low, high = preset.area_per_robot
        assert low - 1e-9 <= polygon.area / scenario.n_robots <= high + 1e-9
        assert preset.aspect_ratio[0] <= extent[0] / extent[1] <= preset.aspect_ratio[1]
        if preset.arena is not None:
            assert np.all(extent <= np.array(preset.arena) + 1e-12)
        assert polygon.contains(scenario.start_positions).all()
        names = [b.name for b in scenario.behaviours]
        assert names.count("normal") == scenario.n_robots - 2
        antagonists = [b for b in scenario.behaviours if b.is_antagonist]
        assert all(
            polygon.contains(scenario.rois[i])
            for i, b in enumerate(scenario.behaviours)
            if b.is_antagonist
        )
        assert len(antagonists) == 2


def test_presets_cover_their_ranges() -> None:
    sizes = {PRESETS["sim"].sample(seed).n_robots for seed in range(300)}
    assert min(sizes) == 3 and max(sizes) == 20
    vertices = {PRESETS["hardware"].sample(seed).polygon.n_vertices for seed in range(300)}
    assert vertices == {3, 4, 5, 6}


def test_hardware_preset_uses_the_lab_parameters() -> None:
    preset = PRESETS["hardware"]
    config = preset.simulation_config()
    assert (config.max_steps, config.convergence_threshold) == (15, 0.05)
    assert preset.behaviour("sneaky").step_size == 0.1
    assert preset.behaviour("aggressive_weibull").reach == 1.2


def test_sim_has_no_perturbations_and_realistic_has_them() -> None:
    assert not PRESETS["sim"].realism.enabled
    realism = PRESETS["realistic"].realism
    assert realism.perturbs_broadcasts and realism.varies_robots
    scenario = PRESETS["realistic"].sample(seed=1)
    assert np.any(scenario.variation.gain_scales != 1.0)


def test_same_seed_same_scenario() -> None:
    first = PRESETS["sim"].sample(9, antagonists=["spoofing"])
    second = PRESETS["sim"].sample(9, antagonists=["spoofing"])
    np.testing.assert_array_equal(first.start_positions, second.start_positions)
    np.testing.assert_array_equal(first.polygon.vertices, second.polygon.vertices)
    np.testing.assert_array_equal(first.rois, second.rois)


def test_settings_files_override_a_base_preset(tmp_path: Path) -> None:
    toml = tmp_path / "lab.toml"
    toml.write_text(
        'preset = "hardware"\nmax_steps = 20\nrobots = [4, 4]\n'
        "[realism]\nbroadcast_noise_std = 0.003\n"
    )
    preset = load_preset(toml)
    assert (preset.max_steps, preset.robots, preset.arena) == (20, (4, 4), (4.5, 3.5))
    assert preset.realism.broadcast_noise_std == 0.003
    assert preset.name == "hardware+custom"
    yaml_file = tmp_path / "big.yaml"
    yaml_file.write_text("robots: [30, 40]\nname: big\n")
    assert load_preset(yaml_file).robots == (30, 40)
    assert load_preset(yaml_file).name == "big"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("robts = [3, 4]\n", "unknown preset setting.*robts.*known: "),
        ("robots = [9, 4]\n", "robots: expected low <= high"),
        ('preset = "moon"\n', "preset: unknown 'moon'"),
        ("[realism]\nnoise = 1\n", "unknown realism setting.*noise"),
        ("[realism]\nbroadcast_loss_probability = 2\n", "broadcast_loss_probability"),
        ("max_steps = 0\n", "max_steps"),
        ("robots = 5\n", "robots: expected two numbers"),
        ("this is not toml", "not valid"),
    ],
)
def test_bad_settings_files_are_rejected(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "preset.toml"
    path.write_text(text)
    with pytest.raises(ConfigurationError, match=message):
        load_preset(path)


def test_unknown_names_and_missing_files_are_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigurationError, match="preset: unknown 'lab'"):
        load_preset("lab")
    with pytest.raises(ConfigurationError, match="cannot read"):
        load_preset(tmp_path / "missing.yaml")
    with pytest.raises(ConfigurationError, match="per_run"):
        PRESETS["hardware"].sample(0, antagonists=["sneaky"], per_run=3)
    with pytest.raises(ConfigurationError, match="behaviour: unknown"):
        PRESETS["sim"].sample(0, antagonists=["teleport"])
    with pytest.raises(ConfigurationError, match="area_per_robot"):
        ScenarioPreset(area_per_robot=(-1.0, 2.0))


@pytest.mark.parametrize(
    ("name", "identification"),
    [
        ("hera-lab", HERA_LAB_IDENTIFICATION),
        ("hera-lab-cautious", HERA_LAB_CAUTIOUS_IDENTIFICATION),
    ],
)
def test_hera_lab_has_the_lab_scenes_and_identified_motion(name: str, identification: str) -> None:
    lab, hardware = PRESETS[name], PRESETS["hardware"]
    assert dataclasses.replace(lab, name="hardware", realism=Realism()) == hardware
    assert lab.realism.perturbs_motion and not lab.realism.perturbs_broadcasts
    assert (
        identification.startswith("swarmguard identify") and "--lighter-penalty" in identification
    )
    assert load_preset(name) is lab


@pytest.mark.parametrize("name", ["hardware", "hera-lab", "hera-lab-cautious", "realistic"])
def test_a_preset_written_as_toml_reads_back_the_same(name: str, tmp_path: Path) -> None:
    changed = dataclasses.replace(PRESETS[name], name="mine", max_steps=9)
    path = tmp_path / "mine.toml"
    path.write_text(preset_toml(changed, "sim", "made by a test\nsecond line"))
    assert load_preset(path) == changed
    assert path.read_text().startswith('# made by a test\n# second line\npreset = "sim"')


def test_a_preset_that_toml_cannot_write_is_refused() -> None:
    unbounded = dataclasses.replace(PRESETS["sim"], name="open")
    with pytest.raises(ConfigurationError, match="arena"):
        preset_toml(unbounded, "hardware")


@pytest.mark.parametrize("robots", [8, 12])
def test_the_wide_lab_presets_give_a_robot_the_lab_presets_ground(robots: int) -> None:
    """benchmarks/presets/hera-lab-N-wide.toml (the red team's larger swarms, docs/redteam.md):
    N robots, the lab's motion, and about the ground a robot has in hera-lab's swarms."""
    presets = Path(__file__).parents[2] / "benchmarks" / "presets"
    wide = load_preset(presets / f"hera-lab-{robots}-wide.toml")
    lab = PRESETS["hera-lab"]
    assert wide.robots == (robots, robots) and wide.realism == lab.realism
    ground = [wide.sample(seed).polygon.area / robots for seed in range(100)]
    lab_ground = [lab.sample(seed).polygon.area / lab.sample(seed).n_robots for seed in range(100)]
    assert abs(np.median(ground) / np.median(lab_ground) - 1) < 0.1
