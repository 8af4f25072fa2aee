"""``swarmguard detectors``: the shipped detectors, what each is for and how it was made."""

from __future__ import annotations

from rich.table import Table

from swarmguard.pretrained import SHIPPED_DETECTORS, detector_path, load_named_detector

__all__ = ["shipped_detector_table"]


def shipped_detector_table() -> Table:
    """One row per shipped detector: its name, model, calibration, tuning data and making."""
    table = Table(
        title="shipped detectors (--detector NAME); how they were made: docs/pretrained.md"
    )
    for column in ("name", "for", "model", "criterion", "tuned on", "made by"):
        table.add_column(column)
    for name, shipped in SHIPPED_DETECTORS.items():
        detector = load_named_detector(name)
        calibration = detector.calibration
        sure = "" if calibration.confidence is None else f", {calibration.confidence:.0%} sure"
        size_kb = detector_path(name).stat().st_size / 1000
        table.add_row(
            name,
            shipped.summary,
            f"{detector.model.name} ({size_kb:.0f} kB)",
            f"{calibration.criterion.name}, {calibration.mode}, FPR {calibration.fpr:g}{sure}",
            f"{detector.tuning['robots']} normal robots of {detector.tuning['runs']} runs",
            shipped.made,
        )
    return table
