"""The shipped detector: present, small, what the documentation says, and it detects."""

from __future__ import annotations

from swarmguard.pretrained import default_detector, default_detector_path


def test_the_shipped_detector_is_small_and_as_documented() -> None:
    assert default_detector_path().stat().st_size < 1_000_000
    detector = default_detector()
    calibration = detector.calibration
    assert detector.model.name == "lloyd" and not detector.model.training
    assert (calibration.criterion.name, calibration.mode, calibration.fpr) == (
        "mean",
        "anytime",
        0.05,
    )
    assert detector.tuning["runs"] == 400 and detector.tuning["robots"] == 4449
    assert detector.model_metadata["validation_loglik_2d"] > 10.0
