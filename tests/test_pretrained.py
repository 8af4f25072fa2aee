"""The shipped detectors: present, small, named, what the documentation says, and they detect."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from swarmguard.data import read_dataset
from swarmguard.data.importers.reference import import_reference
from swarmguard.detection import calibrate_detector, score_dataset, score_run
from swarmguard.errors import ModelFileError
from swarmguard.evaluation import RobotOutcomes, judge
from swarmguard.models import ResidualModel
from swarmguard.pretrained import (
    SHIPPED_DETECTORS,
    default_detector,
    default_detector_path,
    detector_path,
    load_named_detector,
)
from swarmguard.simulation.presets import HERA_LAB_HELD_OUT_RUNS


def test_the_paper_scenes_detector_is_as_documented() -> None:
    """docs/pretrained.md, "paper-scenes": the mean criterion on the paper's scenes."""
    detector = load_named_detector("paper-scenes")
    calibration = detector.calibration
    assert detector.model.name == "lloyd" and not detector.model.training
    assert (calibration.criterion.name, calibration.mode, calibration.fpr) == (
        "mean",
        "anytime",
        0.05,
    )
    assert detector.tuning["runs"] == 500 and detector.tuning["robots"] == 5320
    assert calibration.confidence == 0.9  # the realised rate is 90 % sure to stay <= 5 %
    assert detector.model_metadata["validation_loglik_2d"] > 11.8  # docs/pretrained.md: 11.823


def test_the_default_detector_holds_its_rate_in_strata_as_documented() -> None:
    """docs/pretrained.md, "default": joint criterion, 5 % anytime, 90 % sure in each of nine
    strata, every robot decided at its swarm size's band."""
    assert default_detector_path() == detector_path("default")
    detector = default_detector()
    calibration = detector.calibration
    assert detector.model.name == "lloyd" and detector.model.encoder.neighbours == 19
    assert (calibration.criterion.name, calibration.mode, calibration.fpr) == (
        "joint",
        "anytime",
        0.05,
    )
    assert calibration.confidence == 0.9 and calibration.by_swarm_size
    small_strata = ["brute_force", "sneaky", "weibull", "aggressive_weibull", "spoofing", "long"]
    assert [(s.name, s.swarm_sizes) for s in calibration.strata] == [
        *((f"{name}/1-20 robots", (1, 20)) for name in small_strata),
        ("mid/21-100 robots", (21, 100)),
        ("mid-antagonists/21-100 robots", (21, 100)),
        ("large/>100 robots", (101, None)),
    ]
    small, mid, large = calibration.thresholds(np.array([10, 50, 1000]), 3)
    assert small == min(s.threshold for s in calibration.strata[:6]) == calibration.threshold
    assert mid == min(s.threshold for s in calibration.strata[6:8])
    assert large == calibration.strata[8].threshold
    assert detector.tuning["robots"] == 58814
    assert detector.model_metadata["validation_loglik_2d"] > 13.3  # docs/pretrained.md: 13.305
    learned_from = set(detector.model_metadata["training"]["datasets"])
    assert load_named_detector("paper-scenes").model_metadata["training"]["data"] in learned_from


def test_shipped_detectors_load_by_name_and_files_by_path(tmp_path: Path) -> None:
    for name, shipped in SHIPPED_DETECTORS.items():
        assert detector_path(name).name == shipped.file
        assert detector_path(name).stat().st_size < 3_000_000  # a small part of a wheel
    copy = tmp_path / "mine.detector"
    copy.write_bytes(detector_path("hera-lab").read_bytes())
    assert load_named_detector(copy).calibration == load_named_detector("hera-lab").calibration
    with pytest.raises(ModelFileError, match="not a shipped detector"):
        load_named_detector("hera")
    with pytest.raises(ModelFileError, match="'wide' is now called 'default'"):
        load_named_detector("wide")


def test_the_hera_lab_detector_is_as_documented() -> None:
    """docs/pretrained.md, "hera-lab": the joint criterion's references from simulated runs of
    the cautious lab, its threshold from the 87 real normal robots of the 36 development runs
    that the identifications fitted, never from the 36 they held out."""
    detector = load_named_detector("hera-lab")
    calibration = detector.calibration
    assert detector.model.name == "lloyd"
    assert (calibration.criterion.name, calibration.mode, calibration.fpr) == (
        "joint",
        "anytime",
        0.05,
    )
    assert detector.tuning["runs"] == 36 and detector.tuning["robots"] == 87
    assert detector.envelopes["tuning"].presets == (
        "published-hardware-full",
        "published-hardware-legacy",
    )


def _held_out_outcomes(name: str, lab_runs: Path, folder: Path) -> RobotOutcomes:
    """The shipped lab detector ``name``'s outcomes on the 36 development runs its
    identifications held out, after checking that its threshold is the one the other 36 runs'
    real normal robots give."""
    lab = read_dataset(import_reference(lab_runs, folder).datasets["hardware"])
    detector = load_named_detector(name)
    fitted = sorted(set(lab.runs.run_id) - set(HERA_LAB_HELD_OUT_RUNS))
    again = calibrate_detector(
        detector.model,
        detector.model_metadata,
        lab,
        scores=score_dataset(detector.model, lab, runs=fitted),
        criterion="joint",
        references=detector.calibration.criterion,
    )
    assert again.calibration.threshold == detector.calibration.threshold  # set on those runs
    judged = judge({name: detector}, {"lab": lab}, runs=list(HERA_LAB_HELD_OUT_RUNS))
    return judged[name].outcomes


def test_the_hera_lab_detector_holds_on_the_runs_its_identification_left_out(
    lab_runs: Path, tmp_path: Path
) -> None:
    """docs/pretrained.md: FPR 3.3 % on the 36 held-out development runs; TPR 1.0 of brute
    force, Weibull and spoofing, 0.947 of sneaky, 0.857 of aggressive Weibull (6 of 7)."""
    outcomes = _held_out_outcomes("hera-lab", lab_runs, tmp_path)
    verdict, normal = outcomes.verdict, outcomes.behaviour == "normal"
    assert normal.sum() == 92
    assert verdict[normal].mean() <= 0.05
    found = {"sneaky": 0.94, "weibull": 1.0, "aggressive_weibull": 0.85, "spoofing": 1.0}
    for behaviour, least in {**found, "brute_force": 1.0}.items():
        assert verdict[outcomes.behaviour == behaviour].mean() >= least, behaviour


def test_the_hera_lab_residual_detector_is_as_documented() -> None:
    """docs/pretrained.md, "hera-lab-residual": a residual model of the lab's HERA timing,
    trained on two identified labs, references from three cautious ones in strata, its
    threshold from the 87 real normal robots of the 36 development runs the labs fitted."""
    detector = load_named_detector("hera-lab-residual")
    assert isinstance(detector.model, ResidualModel)
    prediction = detector.model.hyperparameters["prediction"]
    assert prediction["dynamics"] == "hera" and prediction["control_intervals_per_step"] == 15
    assert len(detector.model_metadata["training"]["datasets"]) == 2
    assert detector.envelopes["training"].presets == ("hera-lab", "hera-lab-penalty-1")
    calibration = detector.calibration
    assert (calibration.criterion.name, calibration.mode, calibration.fpr) == (
        "joint",
        "anytime",
        0.05,
    )
    assert detector.tuning["runs"] == 36 and detector.tuning["robots"] == 87
    assert len(calibration.criterion.mean_reference) == 5665  # of 5,994 simulated robots


def test_the_hera_lab_residual_detector_holds_on_the_runs_its_labs_left_out(
    lab_runs: Path, tmp_path: Path
) -> None:
    """docs/pretrained.md: on the 36 held-out development runs FPR 3.3 % (3 of 92), and every
    brute-force, sneaky, Weibull and spoofing robot, 6 of 7 aggressive Weibull ones."""
    outcomes = _held_out_outcomes("hera-lab-residual", lab_runs, tmp_path)
    verdict, normal = outcomes.verdict, outcomes.behaviour == "normal"
    assert normal.sum() == 92 and verdict[normal].sum() == 3
    found = {"sneaky": 1.0, "weibull": 1.0, "aggressive_weibull": 0.85, "spoofing": 1.0}
    for behaviour, least in {**found, "brute_force": 1.0}.items():
        assert verdict[outcomes.behaviour == behaviour].mean() >= least, behaviour


@pytest.mark.parametrize("name", sorted(set(SHIPPED_DETECTORS) - {"hera-lab-residual"}))
def test_shipped_detectors_read_19_neighbours_and_score_small_swarms_as_reading_all(
    name: str,
) -> None:
    detector = load_named_detector(name)
    assert detector.model.encoder.neighbours == 19
    everyone = detector.reading(None)
    assert everyone.model.encoder.neighbours is None
    rng = np.random.default_rng(0)
    square = [[0.0, 0.0], [20.0, 0.0], [20.0, 20.0], [0.0, 20.0]]
    broadcast = np.cumsum(rng.normal(0.0, 0.2, (4, 20, 2)), axis=0) + rng.uniform(2, 18, (20, 2))
    near, full = (score_run(d.model, square, broadcast) for d in (detector, everyone))
    np.testing.assert_array_equal(near.log_likelihood, full.log_likelihood)
    bigger = np.concatenate([broadcast, broadcast[:, :5] + 0.5], axis=1)  # 25 robots: it differs
    near, full = (score_run(d.model, square, bigger) for d in (detector, everyone))
    assert not np.array_equal(near.log_likelihood, full.log_likelihood)


def test_the_shipped_detectors_carry_their_envelopes_as_documented() -> None:
    """docs/detection.md, "The envelope": what each was trained and calibrated on."""
    expected = {
        "paper-scenes": {"training": ((3, 20), (3, 10)), "tuning": ((3, 20), (3, 50))},
        "hera-lab": {"training": ((3, 5), (2, 15)), "tuning": ((3, 5), (5, 15))},
        "default": {"training": ((3, 60), (3, 40)), "tuning": ((3, 968), (3, 1000))},
    }
    for name, envelopes in expected.items():
        found = load_named_detector(name).envelopes
        assert {k: (e.robots, e.steps) for k, e in found.items()} == envelopes, name
    assert load_named_detector("paper-scenes").envelopes["tuning"].presets == ("sim",)
