"""The safe unpickler: the published sample loads, hostile pickles are refused, nothing runs."""

from __future__ import annotations

import copy
import functools
import importlib
import io
import operator
import os
import pickle
import subprocess
import sys
import textwrap
from _compat_pickle import REVERSE_IMPORT_MAPPING, REVERSE_NAME_MAPPING
from collections import OrderedDict
from collections.abc import Callable, Iterator
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import array_shapes, arrays

from swarmguard.data.importers import (
    PickledGlobal,
    PickledObject,
    attributes,
    load_pickle,
    loads_pickle,
)
from swarmguard.errors import DatasetError, InputError, UnsafePickleError

PROTOCOLS = range(pickle.HIGHEST_PROTOCOL + 1)
ROBOTS = "src.robots.deployment_robot"
MODULES = "src.robots.robot_modules"

# Every placeholder the 38 sample pickles hold: all of them bare references, never called.
SAMPLE_PLACEHOLDERS = {
    ("builtins", "type"),
    ("threading", "Thread"),
    ("scipy.stats._distn_infrastructure", "rv_continuous_frozen"),
    ("src.coverage_area.polygon", "PolygonWrapper"),
    ("src.deployment_area.polygon", "PolygonWrapper"),
    ("src.robots.robot_helpers", "build_simulation_robot"),
    ("src.robots.robot_swarm", "RobotSwarm"),
    ("src.visualize.swarm_visualization", "SwarmVisualization"),
    *((ROBOTS, name) for name in ("VoronoiRobot", "BruteForceRobot", "SneakyRobot")),
    *((ROBOTS, name) for name in ("SpoofingRobot", "WeightedRobot", "WeightedAggressiveRobot")),
    (f"{MODULES}.move_handler", "LCM_MoveHandler"),
    (f"{MODULES}.move_handler", "SimulationMoveHandler"),
    (f"{MODULES}.robot_simulation", "Hera"),
    (f"{MODULES}.state_handler", "BasicStateHandler"),
    (f"{MODULES}.state_handler", "FeignedStateHandler"),
    (f"{MODULES}.state_handler", "LCM_StateHandler"),
    (f"{MODULES}.state_handler", "RobotState"),
    (f"{MODULES}.state_monitor", "SimulatedSensor"),
    (f"{MODULES}.swarm_communication_handler", "BasicCommunicationHandler"),
    (f"{MODULES}.swarm_communication_handler", "LCM_CommunicationHandler"),
}


def walk(obj: object) -> Iterator[object]:
    """Every object reachable from ``obj`` through dicts, lists, tuples and records, once."""
    seen: set[int] = set()
    stack = [obj]
    while stack:
        item = stack.pop()
        if id(item) in seen:
            continue
        seen.add(id(item))
        yield item
        if isinstance(item, dict):
            stack.extend(item.values())
        elif isinstance(item, list | tuple):
            stack.extend(item)
        elif isinstance(item, PickledObject):
            stack.extend([*item.args, item.state])


#: Loads a pickle of the reference sample by its path relative to the sample.
LoadSample = Callable[[str], dict[str, object]]


@pytest.fixture
def sample(reference_sample: Path) -> LoadSample:
    """Load a pickle of the reference sample by its path relative to the sample."""

    def load(relative: str) -> dict[str, object]:
        run = load_pickle(reference_sample / relative)
        assert isinstance(run, dict)
        return run

    return load


def robot_of_class(run: dict[str, object], name: str) -> dict[str, object]:
    robots = [robot for robot in run["swarm_robots"] if robot["class"].name == name]
    assert len(robots) == 1, name
    return robots[0]


# --- the published sample ----------------------------------------------------------------------


def test_sample_holds_38_pickles(sample_pickles: list[Path]) -> None:
    assert len(sample_pickles) == 38
    folders = {path.parent.name for path in sample_pickles}
    assert folders >= {"experiment_data", "spoofing", "Weibull"}


def test_every_sample_pickle_loads_as_plain_data(sample_pickle: Path) -> None:
    kinds = (dict, list, str, int, float, bool, type(None), np.float64, shapely.Polygon)
    for item in walk(load_pickle(sample_pickle)):
        if isinstance(item, np.ndarray):
            assert item.dtype == np.float64
        else:  # classes are bare references: no PickledObject records in the published files
            assert isinstance(item, (*kinds, PickledGlobal)), type(item)


def test_sample_placeholders_are_exactly_the_known_globals(sample_pickles: list[Path]) -> None:
    found = {
        (item.module, item.name)
        for path in sample_pickles
        for item in walk(load_pickle(path))
        if isinstance(item, PickledGlobal)
    }
    assert found == SAMPLE_PLACEHOLDERS


def test_tuning_run_has_swarm_robots_and_area(sample: LoadSample) -> None:
    run = sample("simulation_data/validation_data_tune_model/rs_0")
    assert {"class", "swarm_robots", "deployment_area", "n_robots", "step"} <= run.keys()
    assert run["class"] == PickledGlobal("src.robots.robot_swarm", "RobotSwarm")
    assert len(run["swarm_robots"]) == run["n_robots"] == 15
    for robot in run["swarm_robots"]:
        assert robot["class"] == PickledGlobal(ROBOTS, "VoronoiRobot")
        assert robot["class"].name == "VoronoiRobot"
        history = robot["state_handler"]["state_history"]
        assert len(history) == run["step"] + 1
        positions = np.stack([state["position"] for state in history])
        assert positions.dtype == np.float64 and positions.shape == (len(history), 2)
        assert np.isfinite(positions).all()
    area = run["deployment_area"]
    vertices = area["vertices"]
    assert vertices.dtype == np.float64
    assert vertices.shape == (area["n_vertices"] + 1, 2)
    np.testing.assert_array_equal(vertices[0], vertices[-1])
    assert isinstance(area["polygon"], shapely.Polygon)
    np.testing.assert_allclose(np.asarray(area["polygon"].exterior.coords), vertices)


def test_training_run_has_the_old_flat_layout(sample: LoadSample) -> None:
    run = sample("simulation_data/training_and_validation_data/rs_0")
    assert run.keys() == {"robot_swarm", "swarm_robots", "coverage_area"}
    history = run["swarm_robots"][0]["position_history"]
    assert all(position.shape == (2,) and position.dtype == np.float64 for position in history)
    assert run["coverage_area"]["vertices"].shape == (run["coverage_area"]["n_vertices"] + 1, 2)


def test_spoofing_robot_has_its_feigned_history(sample: LoadSample) -> None:
    run = sample("simulation_data/test_data/spoofing/rs_0")
    spoofer = robot_of_class(run, "SpoofingRobot")
    feigned = spoofer["feigned_state_handler"]
    assert feigned["class"] == PickledGlobal(f"{MODULES}.state_handler", "FeignedStateHandler")
    broadcast = np.stack([state["position"] for state in feigned["state_history"]])
    true = np.stack([state["position"] for state in spoofer["state_handler"]["state_history"]])
    assert broadcast.shape[1] == true.shape[1] == 2
    assert not np.array_equal(broadcast[: len(true)], true[: len(broadcast)])
    others = [robot for robot in run["swarm_robots"] if robot is not spoofer]
    assert others and all("feigned_state_handler" not in robot for robot in others)


def test_weibull_robot_keeps_its_distribution_as_a_placeholder(sample: LoadSample) -> None:
    weighted = robot_of_class(sample("simulation_data/test_data/Weibull/rs_0"), "WeightedRobot")
    frozen = PickledGlobal("scipy.stats._distn_infrastructure", "rv_continuous_frozen")
    assert frozen in [item for item in walk(weighted) if isinstance(item, PickledGlobal)]


def test_hardware_runs_of_both_variants_load(sample: LoadSample) -> None:
    legacy = sample("hardware_experiments/experiment_data/swarm_0")
    assert "step" not in legacy
    handler = legacy["swarm_robots"][0]["state_handler"]
    assert handler["update_thread"] == PickledGlobal("threading", "Thread")
    stamps = [state["time_stamp"] for state in handler["state_history"]]
    assert stamps == list(range(len(stamps)))

    full = sample("hardware_experiments/experiment_data/swarm_100")
    robot = full["swarm_robots"][0]
    assert "step" in full
    assert robot["state_handler"]["state"]["position"].shape == (2,)
    velocities = np.stack(robot["move_handler"]["velocity_history"])
    assert velocities.dtype == np.float64 and velocities.shape[1] == 2
    intermediate = [
        len(s["intermediate_positions"]) for s in robot["state_handler"]["state_history"]
    ]
    assert max(intermediate) >= 2


def test_the_sample_text_files_are_not_pickles(
    reference_sample: Path, sample_pickles: list[Path]
) -> None:
    texts = [p for p in reference_sample.rglob("*") if p.is_file() and p not in sample_pickles]
    assert sorted(path.name for path in texts) == ["LICENSE", "README.md", "hw_config.yaml"]
    for path in texts:
        with pytest.raises(DatasetError, match="not a pickle") as caught:
            load_pickle(path)
        assert str(path) in str(caught.value)


@pytest.mark.parametrize("fraction", [0.01, 0.5, 0.99])
def test_a_cut_sample_file_is_truncated(
    reference_sample: Path, tmp_path: Path, fraction: float
) -> None:
    data = (reference_sample / "simulation_data/validation_data_tune_model/rs_1").read_bytes()
    path = tmp_path / "rs_1"
    path.write_bytes(data[: int(len(data) * fraction)])
    with pytest.raises(DatasetError, match="truncated") as caught:
        load_pickle(path)
    assert str(path) in str(caught.value) and "not loaded" in str(caught.value)


# --- what is rebuilt for real ------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(
    array=arrays(
        dtype=st.sampled_from(["f8", "f4", "i8", "i1", "u2", "?", "c16", ">f8"]),
        shape=array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=4),
    ),
    protocol=st.sampled_from(PROTOCOLS),
)
def test_numeric_arrays_load_as_the_standard_loader_does(array: np.ndarray, protocol: int) -> None:
    data = pickle.dumps(array, protocol=protocol)
    back, expected = loads_pickle(data), pickle.loads(data)  # our own data: safe to compare
    assert type(back) is np.ndarray
    assert back.dtype == expected.dtype and back.shape == array.shape
    assert back.dtype.newbyteorder("=") == array.dtype.newbyteorder("=")  # 0-d may go native
    np.testing.assert_array_equal(back, array)


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_numpy_kinds_round_trip(protocol: int) -> None:
    values = {
        "fortran": np.asfortranarray(np.arange(6.0).reshape(2, 3)),
        "strided": np.arange(10.0)[::3],
        "structured": np.array([(1.0, 2)], dtype=[("x", "f8"), ("n", "i4")]),
        "text": np.array(["ab", "c"]),
        "times": np.array(["2024-12-05T10:00"], dtype="M8[s]"),
        "objects": np.array([1, "a", None, {"k": [2.5]}], dtype=object),
        "scalars": [np.float64(0.5), np.int32(3), np.bool_(True), np.complex64(1j)],
        "dtype": np.dtype([("x", "<f8")]),
    }
    back = loads_pickle(pickle.dumps(values, protocol=protocol))
    for key in ("fortran", "strided", "structured", "text", "times", "objects"):
        assert back[key].dtype == values[key].dtype
        np.testing.assert_array_equal(back[key], values[key])
    assert back["fortran"].flags.f_contiguous
    assert back["scalars"] == values["scalars"]
    assert [type(x) for x in back["scalars"]] == [type(x) for x in values["scalars"]]
    assert back["dtype"] == values["dtype"]


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_builtins_and_polygons_round_trip(protocol: int) -> None:
    values = [
        {1, 2},
        frozenset({"a"}),
        b"",
        b"\x00\xff",
        bytearray(b"xy"),
        1 + 2j,
        slice(1, 9, 2),
        range(3, 7),
        Ellipsis,
        NotImplemented,
        (1.5, None, True),
    ]
    assert loads_pickle(pickle.dumps(values, protocol=protocol)) == values
    polygon = shapely.Polygon([(0.0, 0.0), (2.0, 0.0), (1.0, 1.5)])
    back = loads_pickle(pickle.dumps(polygon, protocol=protocol))
    assert isinstance(back, shapely.Polygon) and back.equals_exact(polygon, 0.0)


# --- hostile pickles: refused before anything runs ---------------------------------------------


class Payload:
    """Pickles as the call ``func(*args)``, the way a hostile file would."""

    def __init__(self, func: Callable[..., object], *args: object) -> None:
        self.func = func
        self.args = args

    def __reduce__(self) -> tuple[Callable[..., object], tuple[object, ...]]:
        return self.func, self.args


def hostile(marker: Path) -> dict[str, tuple[object, str, str]]:
    """Objects whose standard unpickling would act (most would create ``marker``)."""
    touch = f"touch {marker}"
    write = f"open({str(marker)!r}, 'w').close()"
    return {
        "os.system": (Payload(os.system, touch), os.system.__module__, "system"),
        "eval": (Payload(eval, write), "builtins", "eval"),
        "exec": (Payload(exec, write), "builtins", "exec"),
        "open": (Payload(open, str(marker), "w"), "io", "open"),
        "getattr": (Payload(getattr, "text", "upper"), "builtins", "getattr"),
        "__import__": (Payload(__import__, "os"), "builtins", "__import__"),
        "import_module": (Payload(importlib.import_module, "os"), "importlib", "import_module"),
        "Popen": (Payload(subprocess.Popen, ["touch", str(marker)]), "subprocess", "Popen"),
        "partial": (Payload(functools.partial(os.system, touch)), "functools", "partial"),
        "attrgetter": (Payload(operator.attrgetter("upper"), "text"), "operator", "attrgetter"),
        "numpy.load": (Payload(np.load, str(marker)), "numpy", "load"),
        "numpy.fromfile": (Payload(np.fromfile, str(marker)), "numpy", "fromfile"),
        "pickle.loads": (Payload(pickle.loads, b"N."), "_pickle", "loads"),
        "OrderedDict": (OrderedDict(a=1), "collections", "OrderedDict"),
    }


def written(module: str, name: str, protocol: int) -> str:
    """``module.name`` as the pickler writes it (Python 2 names below protocol 3)."""
    if protocol < 3:
        module, name = REVERSE_NAME_MAPPING.get(
            (module, name), (REVERSE_IMPORT_MAPPING.get(module, module), name)
        )
    return f"{module}.{name}"


def assert_refused(path: Path, global_name: str, marker: Path) -> None:
    with pytest.raises(UnsafePickleError) as caught:
        load_pickle(path)
    message = str(caught.value)
    assert str(path) in message and global_name in message and "not loaded" in message
    assert not marker.exists()


@pytest.mark.parametrize("protocol", PROTOCOLS)
@pytest.mark.parametrize("case", list(hostile(Path("marker"))))
def test_hostile_globals_are_refused(tmp_path: Path, case: str, protocol: int) -> None:
    marker = tmp_path / "pwned"
    obj, module, name = hostile(marker)[case]
    path = tmp_path / f"{case}.pkl"
    for wrapped in (obj, {"runs": [1, {"deep": obj}]}, np.array([1.0, obj], dtype=object)):
        path.write_bytes(pickle.dumps(wrapped, protocol=protocol))
        assert_refused(path, written(module, name, protocol), marker)


@pytest.mark.parametrize(
    ("opcodes", "global_name"),
    [
        (b"cos\nsystem\n(S'touch {m}'\ntR.", "os.system"),
        (b"(S'touch {m}'\nios\nsystem\n.", "os.system"),
        (b"cposix\nsystem\n(S'touch {m}'\ntR.", "posix.system"),
        (b'c__builtin__\neval\n(S\'open("{m}", "w")\'\ntR.', "__builtin__.eval"),
        (b"(c__builtin__\napply\n(cos\nsystem\n(S'touch {m}'\nttR.", "__builtin__.apply"),
        (b"\x80\x04\x8c\x02os\x8c\x06system\x93\x8c\x02hi\x85R.", "os.system"),
        (b"csys\nmodules\n.", "sys.modules"),
        (b"cbuiltins\nobject.__subclasses__\n.", "builtins.object.__subclasses__"),
        (b"ctypes\nFunctionType\n.", "types.FunctionType"),
        (b"cmarshal\nloads\n.", "marshal.loads"),
        (b"cctypes\nCDLL\n.", "ctypes.CDLL"),
        (b"crunpy\nrun_path\n.", "runpy.run_path"),
        (b"ccodecs\ndecode\n.", "codecs.decode"),
        (b"cnumpy.testing\nassert_equal\n.", "numpy.testing.assert_equal"),
        (b"cnumpy.core.multiarray\nfromfile\n.", "numpy.core.multiarray.fromfile"),
        (b"ccopyreg\n__newobj__\n.", "copyreg.__newobj__"),
        (b"(dS'a'\n(lp0\ncshutil\nrmtree\nas.", "shutil.rmtree"),
    ],
)
def test_hand_made_opcodes_are_refused(tmp_path: Path, opcodes: bytes, global_name: str) -> None:
    marker = tmp_path / "pwned"
    path = tmp_path / "hand.pkl"
    path.write_bytes(opcodes.replace(b"{m}", str(marker).encode()))
    assert_refused(path, global_name, marker)


@pytest.mark.parametrize(
    "opcodes",
    [
        b"c_codecs\nencode\n(S'x'\nS'rot13'\ntR.",
        b"cshapely.io\nfrom_wkb\n(S'0103000000'\ntR.",
        b"ccopyreg\n_reconstructor\n(cnumpy\nndarray\nc__builtin__\nobject\nNtR.",
        b"cmylab\nThing\n(dS'module'\nS'os'\nsb.",
        b"cmylab\nThing\n(N(dS'module'\nS'os'\nstb.",
        b"cmylab\nThing\n(tR(db(db.",
    ],
    ids=["codec", "wkb-text", "reconstructor", "build-class", "build-class-slots", "build-twice"],
)
def test_misused_constructors_are_malformed(opcodes: bytes) -> None:
    with pytest.raises(DatasetError, match="malformed") as caught:
        loads_pickle(opcodes, "hand.pkl")
    assert not isinstance(caught.value, UnsafePickleError)
    assert "hand.pkl" in str(caught.value)


def test_persistent_ids_are_refused() -> None:
    class Persisting(pickle.Pickler):
        def persistent_id(self, obj: object) -> str | None:
            return "row-7" if obj == "external" else None

    buffer = io.BytesIO()
    Persisting(buffer, protocol=4).dump(["external"])
    with pytest.raises(DatasetError, match="persistent id"):
        loads_pickle(buffer.getvalue(), "ext.pkl")


# --- foreign classes: inert records, their code never runs -------------------------------------

HELPER = '''
    """Classes whose reconstruction writes MARKER once ARMED (written by the test at run time)."""
    from pathlib import Path

    MARKER = Path({marker!r})
    ARMED = False


    def fire(where):
        if ARMED:
            MARKER.write_text(where)


    class Plain:
        def __new__(cls, *args, **kwargs):
            fire("Plain.__new__")
            return super().__new__(cls)

        def __init__(self, x, y=0):
            fire("Plain.__init__")
            self.x, self.y = x, y

        def __setstate__(self, state):
            fire("Plain.__setstate__")
            self.__dict__.update(state)


    class WithArgs(Plain):
        def __getnewargs__(self):
            return (self.x,)


    class WithKwargs(Plain):
        def __getnewargs_ex__(self):
            return (self.x,), {{"y": self.y}}


    class Slotted:
        __slots__ = ("x", "y")

        def __new__(cls, *args):
            fire("Slotted.__new__")
            return super().__new__(cls)

        def __init__(self, x, y):
            self.x, self.y = x, y


    def revive(payload):
        fire("revive")
        return Reducing(payload)


    class Reducing:
        def __init__(self, payload):
            self.payload = payload

        def __reduce__(self):
            return revive, (self.payload,), {{"payload": self.payload}}
'''


@pytest.fixture
def armed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[ModuleType]:
    """A helper module, importable from ``tmp_path``; set ``ARMED`` and its classes act."""
    name = "swarmguard_armed_helper"
    source = textwrap.dedent(HELPER.format(marker=str(tmp_path / "fired")))
    (tmp_path / f"{name}.py").write_text(source)
    monkeypatch.syspath_prepend(str(tmp_path))
    module = importlib.import_module(name)
    yield module
    sys.modules.pop(name, None)


def foreign_objects(helper: ModuleType, protocol: int) -> dict[str, tuple[object, tuple, dict]]:
    """name -> (object, args and kwargs its record should hold at ``protocol``)."""
    objects = {
        "Plain": (helper.Plain(1, 2), (), {}),
        "WithArgs": (helper.WithArgs(1, 2), (1,) if protocol >= 2 else (), {}),
        "Reducing": (helper.Reducing("payload"), ("payload",), {}),
    }
    if protocol >= 2:  # slots need protocol 2; kwargs to __new__ need NEWOBJ_EX (protocol 4)
        objects["Slotted"] = (helper.Slotted(1, 2), (), {})
    if protocol >= 4:
        objects["WithKwargs"] = (helper.WithKwargs(1, 2), (1,), {"y": 2})
    return objects


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_foreign_classes_become_inert_records(armed: ModuleType, protocol: int) -> None:
    marker = Path(armed.MARKER)
    objects = foreign_objects(armed, protocol)
    data = pickle.dumps({name: obj for name, (obj, _, _) in objects.items()}, protocol=protocol)
    armed.ARMED = True
    pickle.loads(data)  # control: the standard loader runs the classes' code
    assert marker.exists()
    marker.unlink()

    records = loads_pickle(data, "foreign.pkl")
    assert not marker.exists()
    for name, (_, args, kwargs) in objects.items():
        record = records[name]
        assert isinstance(record, PickledObject)
        assert record.module == armed.__name__
        assert record.name == ("revive" if name == "Reducing" else name)
        assert record.args == args and record.kwargs == kwargs
    assert attributes(records["Plain"]) == {"x": 1, "y": 2}
    assert attributes(records["Reducing"]) == {"payload": "payload"}
    if "Slotted" in records:
        assert records["Slotted"].state == (None, {"x": 1, "y": 2})
        assert attributes(records["Slotted"]) == {"x": 1, "y": 2}


def test_foreign_modules_are_never_imported(armed: ModuleType) -> None:
    data = pickle.dumps([armed.Plain(1), armed.Reducing(2)], protocol=4)
    del sys.modules[armed.__name__]
    armed.ARMED = True
    records = loads_pickle(data)
    assert armed.__name__ not in sys.modules
    assert [record.name for record in records] == ["Plain", "revive"]
    assert not Path(armed.MARKER).exists()


@pytest.mark.parametrize("protocol", [2, 3])
def test_keyword_new_arguments_below_protocol_4_are_refused(
    armed: ModuleType, protocol: int
) -> None:
    data = pickle.dumps(armed.WithKwargs(1, 2), protocol=protocol)  # pickled via functools.partial
    with pytest.raises(UnsafePickleError, match=r"functools\.partial"):
        loads_pickle(data)


def test_inst_and_obj_opcodes_make_records(armed: ModuleType) -> None:
    armed.ARMED = True
    name = armed.__name__.encode()
    inst = loads_pickle(b"(I1\nI2\ni" + name + b"\nPlain\n.")
    bare = loads_pickle(b"(i" + name + b"\nPlain\n.")
    obj = loads_pickle(b"(c" + name + b"\nPlain\nI1\nI2\no.")
    assert (inst.name, inst.args, bare.args, obj.args) == ("Plain", (1, 2), (), (1, 2))
    assert not Path(armed.MARKER).exists()


def test_object_array_elements_go_through_the_same_rules(armed: ModuleType) -> None:
    array = np.array([armed.Plain(1, 2), 3.5], dtype=object)
    back = loads_pickle(pickle.dumps(array, protocol=5))
    assert back.dtype == object and isinstance(back[0], PickledObject) and back[1] == 3.5
    assert attributes(back[0]) == {"x": 1, "y": 2}


# --- placeholders and records ------------------------------------------------------------------


def test_placeholders_are_read_only_and_compare_by_name() -> None:
    thing = PickledGlobal("mylab.robots", "Robot")
    assert isinstance(thing, type)
    assert thing == PickledGlobal("mylab.robots", "Robot") != PickledGlobal("mylab", "Robot")
    assert len({thing, PickledGlobal("mylab.robots", "Robot")}) == 1
    assert repr(thing) == "PickledGlobal('mylab.robots', 'Robot')"
    with pytest.raises(AttributeError):
        thing.module = "os"
    with pytest.raises(AttributeError):
        del thing.name
    record = thing.__new__(thing, 1, k=2)
    assert (record.module, record.name, record.args, record.kwargs) == (
        thing.module,
        "Robot",
        (1,),
        {"k": 2},
    )


def test_a_global_named_twice_is_one_placeholder() -> None:
    first, second = loads_pickle(b"(cmylab\nThing\ncmylab\nThing\nl.")
    assert first is second


def test_stdlib_placeholders_stay_inert() -> None:
    for_type, for_object = loads_pickle(b"(c__builtin__\ntype\n(NtRc__builtin__\nobject\n)Rl.")
    assert (for_type.module, for_type.name, for_type.args) == ("builtins", "type", (None,))
    assert (for_object.name, for_object.args) == ("object", ())


def test_attributes_of_every_state_form() -> None:
    def record_with(state: object) -> PickledObject:
        record = PickledObject("m", "C")
        record.__setstate__(state)
        return record

    assert attributes(PickledObject("m", "C")) == {}
    assert attributes(record_with({"a": 1})) == {"a": 1}
    assert attributes(record_with((None, {"b": 2}))) == {"b": 2}
    assert attributes(record_with(({"a": 1}, {"b": 2}))) == {"a": 1, "b": 2}
    with pytest.raises(InputError, match="not an attribute dict"):
        attributes(record_with(b"\x01\x03"))
    with pytest.raises(InputError, match="expected a PickledObject"):
        attributes({"a": 1})


def test_records_copy_and_pickle_as_records() -> None:
    record = PickledObject("m", "C", (np.arange(2.0),))
    record.__setstate__({"self": record, "xs": [1.0]})
    clone = copy.deepcopy(record)
    assert clone is not record and clone.state["self"] is clone
    assert (clone.module, clone.name, clone.state["xs"]) == ("m", "C", [1.0])
    np.testing.assert_array_equal(clone.args[0], record.args[0])
    again = pickle.loads(pickle.dumps(record))
    assert isinstance(again, PickledObject) and again.state["self"] is again


# --- files that are not (whole) pickles --------------------------------------------------------


@pytest.mark.parametrize(
    ("data", "words"),
    [
        (b"", "empty, not a pickle"),
        (b"hello world\n", "not a pickle"),
        (b"PK\x03\x04\x14\x00\x00\x00", "persistent id|not a pickle"),
        (b"\x89PNG\r\n\x1a\n", "persistent id|not a pickle"),
        (b"\x80\x04\x95\x10\x00\x00\x00\x00\x00\x00\x00}", "truncated"),
        (b"\x80\x09N.", "malformed"),
        (b"\x80\x04N.extra", "bytes follow"),
        (b"N.\n", "bytes follow"),
    ],
)
def test_foreign_and_broken_data_raise_dataset_error(data: bytes, words: str) -> None:
    with pytest.raises(DatasetError, match=words) as caught:
        loads_pickle(data, "odd.bin")
    assert str(caught.value).startswith("odd.bin: ")


def test_missing_file_and_wrong_argument(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="cannot be read"):
        load_pickle(tmp_path / "absent")
    with pytest.raises(InputError, match="data: expected bytes"):
        loads_pickle("N.")  # type: ignore[arg-type]


def test_unsafe_pickle_error_is_a_dataset_error() -> None:
    assert issubclass(UnsafePickleError, DatasetError)
    assert issubclass(UnsafePickleError, ValueError)
