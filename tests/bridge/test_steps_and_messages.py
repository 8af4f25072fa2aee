"""Broadcast messages, the lab's area files and step assembly, with every fault counted."""

from __future__ import annotations

import math
import shutil
import subprocess
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmguard.bridge import (
    Broadcast,
    BroadcastLayout,
    MalformedMessageError,
    StepAssembler,
    load_lab_setup,
)
from swarmguard.bridge.lcmtypes import vector_t
from swarmguard.errors import InputError

LCMTYPES = Path(__file__).resolve().parents[2] / "src" / "swarmguard" / "bridge" / "lcmtypes"


@settings(max_examples=50, deadline=None)
@given(
    sender=st.integers(-(2**31), 2**31 - 1),
    sequence=st.integers(-(2**63), 2**63 - 1),
    x=st.floats(allow_nan=False, allow_infinity=False),
    y=st.floats(allow_nan=False, allow_infinity=False),
)
def test_a_broadcast_survives_encoding(sender: int, sequence: int, x: float, y: float) -> None:
    message = Broadcast(sender, sequence, x, y)
    assert Broadcast.decode(message.encode()) == message
    layout = BroadcastLayout(channel="/b", length=3, x_index=2, y_index=0)
    assert Broadcast.decode(message.encode(layout), layout) == message


def test_the_published_vector_t_is_read() -> None:
    message = vector_t()
    message.seq_number, message.length, message.id_sender = 41, 6, 7
    message.value = [1.25, -0.5, 0.0, 1.57, 0.0, 0.0]  # x, y, -, yaw, -, -
    assert Broadcast.decode(message.encode()) == Broadcast(7, 41, 1.25, -0.5)


def test_malformed_broadcasts_are_named() -> None:
    with pytest.raises(MalformedMessageError, match=r"not an itmessage\.vector_t"):
        Broadcast.decode(b"\x00\x01garbage")
    with pytest.raises(MalformedMessageError, match="3 values, expected 6"):
        Broadcast.decode(Broadcast(1, 1, 0.0, 0.0).encode(BroadcastLayout(length=3)))
    with pytest.raises(MalformedMessageError, match="not finite"):
        Broadcast.decode(Broadcast(1, 1, math.nan, 0.0).encode())
    with pytest.raises(InputError, match="x_index"):
        BroadcastLayout(length=2, x_index=2)


@pytest.mark.skipif(shutil.which("lcm-gen") is None, reason="lcm-gen comes with the lcm extra")
def test_the_generated_types_are_what_lcm_gen_makes_of_the_lcm_files(tmp_path: Path) -> None:
    sources = sorted(LCMTYPES.glob("*.lcm"))
    subprocess.run(["lcm-gen", "-p", "--ppath", str(tmp_path), *map(str, sources)], check=True)
    for generated in tmp_path.rglob("*.py"):
        shipped = LCMTYPES / generated.relative_to(tmp_path)
        assert shipped.read_text() == generated.read_text(), shipped


def test_area_files_in_yaml_toml_and_json(tmp_path: Path) -> None:
    (tmp_path / "a.yaml").write_text(
        "communication_ids: [1, 4]\nts_communicate: 3\nvertices: [[0, 0], [4, 0], [4, 3]]\n"
    )
    (tmp_path / "a.toml").write_text("vertices = [[0, 0], [4, 0], [4, 3]]\n")
    (tmp_path / "a.json").write_text("[[0, 0], [4, 0], [4, 3]]")
    yaml_setup = load_lab_setup(tmp_path / "a.yaml")
    assert yaml_setup.robots == (1, 4) and yaml_setup.interval_s == 3.0
    for name in ("a.toml", "a.json"):
        setup = load_lab_setup(tmp_path / name)
        assert setup.polygon.area == pytest.approx(6.0) and setup.robots is None
    (tmp_path / "bad.json").write_text('{"vertices": [[0, 0], [4, 0], [2, 0.1], [4, 3]]}')
    with pytest.raises(InputError, match="vertices"):
        load_lab_setup(tmp_path / "bad.json")
    with pytest.raises(InputError, match=r"expected a \.yaml, \.toml or \.json"):
        load_lab_setup(tmp_path / "area.txt")


def test_the_labs_hw_config_needs_the_polygon_added(reference_sample: Path) -> None:
    with pytest.raises(InputError, match="no 'vertices'; add the deployment polygon"):
        load_lab_setup(reference_sample / "hardware_experiments" / "hw_config.yaml")


def _steps(boundaries: list) -> list[tuple[int, list[int]]]:
    return [(b.step, sorted(b.broadcasts)) for b in boundaries]


def test_a_boundary_closes_as_soon_as_every_expected_robot_reported() -> None:
    assembler = StepAssembler(robots=[1, 2, 3])
    closed = []
    for step in range(3):
        for robot in (3, 1, 2):
            closed += assembler.offer(Broadcast(robot, step, 0.0, 0.0), 3.0 * step + 0.1 * robot)
    assert _steps(closed) == [(0, [1, 2, 3]), (1, [1, 2, 3]), (2, [1, 2, 3])]
    assert sum(assembler.faults.values()) == 0


def test_duplicates_reordering_and_unknown_senders_are_counted_and_dropped() -> None:
    assembler = StepAssembler(robots=[1, 2])
    offered = [(1, 5, 0.0), (1, 5, 0.1), (9, 1, 0.2), (2, 7, 0.3), (2, 6, 3.1), (1, 6, 3.2)]
    closed = []
    for robot, sequence, time_s in offered:
        closed += assembler.offer(Broadcast(robot, sequence, 0.0, 0.0), time_s)
    closed += assembler.finish()
    assert _steps(closed) == [(0, [1, 2]), (1, [1])]
    assert assembler.faults["duplicates"] == 1 and assembler.faults["reordered"] == 1
    assert assembler.faults["unknown_senders"] == 1 and assembler.faults["missing"] == 1


def test_a_silent_robot_is_waited_for_once_and_a_late_one_joins_the_next_boundary() -> None:
    assembler = StepAssembler()  # no robots configured: whoever broadcasts
    closed = []

    def offer(robot: int, step: int, time_s: float) -> None:
        closed.extend(assembler.offer(Broadcast(robot, step, 0.0, 0.0), time_s))

    offer(1, 0, 0.0), offer(2, 0, 0.1)
    offer(1, 1, 3.0), offer(2, 1, 3.1)  # boundary 0 closed by robot 1's next broadcast
    offer(1, 2, 6.0)  # robot 2 falls silent: boundary 2 waits half an interval
    closed.extend(assembler.tick(7.6))
    offer(1, 3, 9.0)  # no longer waited for: closes at once
    offer(3, 0, 9.2)  # a robot joins late: dropped, and waited for from now on
    offer(1, 4, 12.0)
    assert closed[-1].step == 3
    offer(3, 1, 12.1)
    assert _steps(closed) == [(0, [1, 2]), (1, [1, 2]), (2, [1]), (3, [1]), (4, [1, 3])]
    assert assembler.faults["late"] == 1 and assembler.faults["missing"] == 1


def test_a_boundary_lost_whole_leaves_a_gap_in_the_steps() -> None:
    assembler = StepAssembler(robots=[1])
    closed = []
    for step, time_s in ((0, 0.0), (1, 3.0), (3, 9.1), (4, 12.0)):
        closed += assembler.offer(Broadcast(1, step, 0.0, 0.0), time_s)
    assert [b.step for b in closed] == [0, 1, 3, 4]
