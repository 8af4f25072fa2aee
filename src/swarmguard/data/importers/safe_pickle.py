"""Load pickles without running their code: a restricted unpickler for the published data.

The published AntagonisticAgents data are Python pickles of nested dicts that name classes of the
original code (``src.robots...``), ``threading.Thread``, ``scipy.stats`` distributions, numpy
arrays and shapely polygons. Unpickling them the standard way imports and runs whatever globals a
file names, so :func:`load_pickle` and :func:`loads_pickle` decide every global themselves
(:meth:`pickle.Unpickler.find_class` of the C unpickler) and never import anything:

1. **Rebuilt for real** (an allow-list of data constructors, looked up in a fixed table):

   - numpy arrays, dtypes and scalars, under the names numpy 1.x and 2.x pickles use:
     ``numpy.ndarray``, ``numpy.dtype``, ``numpy.core.multiarray._reconstruct``,
     ``numpy.core.multiarray.scalar``, ``numpy.core.numeric._frombuffer`` (protocol 5) and the
     same three under ``numpy._core``;
   - the builtins pickle itself names for plain data: ``set``, ``frozenset``, ``complex``,
     ``slice``, ``range``, ``Ellipsis``, ``NotImplemented``, and ``bytes`` and ``bytearray`` only
     in the layouts pickle writes (no argument; bytes; a ``str`` with ``"latin-1"``);
   - ``_codecs.encode``, only as protocols 0-2 use it for bytes (a ``str`` and ``"latin1"``);
   - ``shapely.io.from_wkb``, the shapely 2.x pickle of a geometry, only with one ``bytes``
     argument: the geometry is rebuilt by :func:`shapely.from_wkb` from its WKB, shapely's own
     pickle hooks are never used;
   - ``copyreg._reconstructor``, only as protocols 0-1 use it for a plain instance (a placeholder
     class, base ``object``, no state): the result is a :class:`PickledObject`.

2. **Inert placeholders**: a global of any module outside the standard library and numpy (the
   original ``src...`` classes, ``scipy.stats...``, shapely 1.x geometry classes, ...), plus the
   three standard-library names the published files hold as bare values, ``builtins.type``,
   ``builtins.object`` and ``threading.Thread``, becomes a :class:`PickledGlobal` that remembers
   its module and name and nothing else. Calling it, as the REDUCE, NEWOBJ, NEWOBJ_EX, INST and
   OBJ opcodes do, builds a :class:`PickledObject` record of the arguments, and BUILD stores the
   object's state in that record. No class of the original code is ever imported or instantiated.

3. **Refused**: every other global of the standard library (top-level module in
   :data:`sys.stdlib_module_names`, such as ``os``, ``posix``, ``subprocess``, ``sys``,
   ``importlib``, ``pickle``, ``codecs``, ``operator``, ``functools``, ``types``, and every
   builtin not listed above: ``eval``, ``exec``, ``getattr``, ``__import__``, ``open``, ...) and of
   numpy (``numpy.load``, ``numpy.testing...``, ...) raises :class:`UnsafePickleError` naming the
   file and the global; the file is not loaded. Python 2 module names (``__builtin__``,
   ``copy_reg``, ...) are mapped to their Python 3 names before the decision. (So an object with
   ``__getnewargs_ex__`` pickled at protocol 2-3, which goes through ``functools.partial``, is
   refused; at protocol 4-5 it is a record.) Persistent ids are refused with a
   :class:`~swarmguard.errors.DatasetError`.

A shapely 1.x geometry (pickled as its class, called with no arguments, then BUILD with its WKB)
becomes a record whose ``state`` holds the WKB bytes; the published files use shapely 2.x.

Object-dtype arrays are no way around this: their elements are unpickled by the same unpickler.
Only allow-listed constructors are ever called, and only with values from the file, so the worst
a hostile file can still do is ask for a lot of memory.

A file that is empty, not a pickle, cut short, or followed by stray bytes raises
:class:`~swarmguard.errors.DatasetError` naming the file and what is wrong.
"""

from __future__ import annotations

import io
import os
import pickle
import sys
from _compat_pickle import IMPORT_MAPPING, NAME_MAPPING
from dataclasses import dataclass, field

import numpy as np
import shapely

from swarmguard.errors import DatasetError, InputError, UnsafePickleError

__all__ = [
    "PickledGlobal",
    "PickledObject",
    "attributes",
    "load_pickle",
    "loads_pickle",
]


@dataclass(frozen=True, slots=True, eq=False, repr=False)
class PickledObject:
    """The inert record of an object a pickle built from a :class:`PickledGlobal`.

    Records compare and hash by identity, like the objects they stand for.

    Attributes:
        module: module of the global the pickle called, e.g. ``"src.robots.deployment_robot"``.
        name: its (qualified) name, e.g. ``"VoronoiRobot"``.
        args: the positional arguments the pickle passed (REDUCE, NEWOBJ, INST, OBJ).
        kwargs: the keyword arguments (NEWOBJ_EX only), usually empty.
        state: what BUILD handed over: an attribute dict, a ``(dict | None, dict)`` tuple for
            classes with ``__slots__``, any other value for a custom ``__setstate__``, or ``None``.
            Read attribute dicts with :func:`attributes`.

    Example:
        >>> record = PickledObject("mylab.robots", "Robot", (1,))
        >>> record.__setstate__({"x": 2.0})
        >>> record.name, record.args, record.state
        ('Robot', (1,), {'x': 2.0})
    """

    module: str
    name: str
    args: tuple[object, ...] = ()
    kwargs: dict[str, object] = field(default_factory=dict)
    state: object = None

    def __setstate__(self, state: object) -> None:
        """Store the state a pickle's BUILD opcode hands over (once).

        Raises:
            pickle.UnpicklingError: the record already holds a state.
        """
        if self.state is not None:
            raise pickle.UnpicklingError(f"BUILD applied twice to {self!r}")
        object.__setattr__(self, "state", state)

    def __reduce__(self) -> tuple[type[PickledObject], tuple[object, ...], object]:
        """Copy and pickle records as records (the state comes last, so cycles survive)."""
        return PickledObject, (self.module, self.name, self.args, self.kwargs), self.state

    def __repr__(self) -> str:
        state = "None" if self.state is None else f"<{type(self.state).__name__}>"
        return (
            f"PickledObject({self.module!r}, {self.name!r}, args=<{len(self.args)} items>, "
            f"state={state})"
        )


def _new_record(cls: PickledGlobal, *args: object, **kwargs: object) -> PickledObject:
    """``__new__`` of every placeholder class: NEWOBJ and NEWOBJ_EX get a record."""
    return PickledObject(cls.module, cls.name, args, kwargs)


class PickledGlobal(type):
    """An inert, read-only stand-in for a global (class or function) that a pickle names.

    ``PickledGlobal(module, name)`` is a class, because the NEWOBJ opcodes demand one, but it
    resolves nothing and runs nothing: calling it or its ``__new__`` returns a
    :class:`PickledObject` of the arguments. Placeholders compare equal by module and name.

    Attributes:
        module: the module named in the pickle, e.g. ``"src.robots.deployment_robot"``.
        name: the name, e.g. ``"VoronoiRobot"``.

    Example:
        >>> robot_class = PickledGlobal("src.robots.deployment_robot", "VoronoiRobot")
        >>> robot_class.name, robot_class == PickledGlobal(robot_class.module, "VoronoiRobot")
        ('VoronoiRobot', True)
        >>> robot_class(1, 2).args
        (1, 2)
    """

    module: str
    name: str

    def __new__(mcs, module: str, name: str) -> PickledGlobal:
        namespace = {
            "__slots__": (),
            "__module__": __name__,
            "__qualname__": "PickledGlobal",
            "__new__": _new_record,
            "module": module,
            "name": name,
        }
        return super().__new__(mcs, "PickledGlobal", (), namespace)

    def __init__(cls, module: str, name: str) -> None:
        super().__init__("PickledGlobal", (), {})

    def __call__(cls, *args: object, **kwargs: object) -> PickledObject:
        return PickledObject(cls.module, cls.name, args, kwargs)

    def __setattr__(cls, key: str, value: object) -> None:
        raise AttributeError(f"{cls!r} is read-only")

    def __delattr__(cls, key: str) -> None:
        raise AttributeError(f"{cls!r} is read-only")

    def __eq__(cls, other: object) -> bool:
        if not isinstance(other, PickledGlobal):
            return NotImplemented
        return (cls.module, cls.name) == (other.module, other.name)

    def __hash__(cls) -> int:
        return hash((PickledGlobal, cls.module, cls.name))

    def __repr__(cls) -> str:
        return f"PickledGlobal({cls.module!r}, {cls.name!r})"


def attributes(record: PickledObject) -> dict[str, object]:
    """The attribute dict of a record, whatever form its pickled state came in.

    Args:
        record: a record built by :func:`load_pickle`.

    Returns:
        A new dict: the state dict, merged with the slot dict when the state is a
        ``(dict | None, dict | None)`` tuple; empty when the record has no state.

    Raises:
        InputError: ``record`` is not a :class:`PickledObject`, or its state is not an attribute
            dict (a custom ``__setstate__`` payload, say).

    Example:
        >>> record = PickledObject("mylab.robots", "Robot")
        >>> record.__setstate__(({"x": 1.0}, {"y": 2.0}))
        >>> attributes(record)
        {'x': 1.0, 'y': 2.0}
    """
    if not isinstance(record, PickledObject):
        raise InputError(f"record: expected a PickledObject, got {type(record).__name__}")
    state = record.state
    if state is None:
        return {}
    if isinstance(state, dict):
        return dict(state)
    if (
        isinstance(state, tuple)
        and len(state) == 2
        and all(part is None or isinstance(part, dict) for part in state)
    ):
        return {**(state[0] or {}), **(state[1] or {})}
    raise InputError(
        f"record: the state of {record!r} is a {type(state).__name__}, not an attribute dict "
        "or a (dict, slots) pair"
    )


def _bytes_from_latin1(text: str, encoding: str) -> bytes:
    """``_codecs.encode`` as pickle protocols 0-2 use it for bytes, and for nothing else."""
    if type(text) is not str or type(encoding) is not str or encoding != "latin1":
        raise pickle.UnpicklingError(
            "_codecs.encode is accepted only as pickle's encoding of bytes: (str, 'latin1')"
        )
    return text.encode("latin1")


def _empty_bytes() -> bytes:
    """``bytes`` as pickle protocols 0-2 use it: the empty bytes, called with no argument."""
    return b""


def _bytearray(data: bytes | str = b"", encoding: str | None = None) -> bytearray:
    """``bytearray`` as pickle uses it: from bytes, or from a str with ``"latin-1"`` (0-2)."""
    if type(data) is str and type(encoding) is str and encoding == "latin-1":
        return bytearray(data.encode("latin-1"))
    if type(data) is not bytes or encoding is not None:
        raise pickle.UnpicklingError(
            "bytearray is accepted only from bytes or from a str with 'latin-1'"
        )
    return bytearray(data)


def _geometry_from_wkb(wkb: bytes) -> shapely.Geometry:
    """``shapely.io.from_wkb`` as shapely 2.x pickles geometries: from one bytes argument."""
    if type(wkb) is not bytes:
        raise pickle.UnpicklingError(
            f"shapely.io.from_wkb is accepted only with WKB bytes, got {type(wkb).__name__}"
        )
    return shapely.from_wkb(wkb)


def _plain_instance(cls: object, base: object, state: object) -> PickledObject:
    """``copyreg._reconstructor`` as protocols 0-1 use it for a plain instance of a placeholder."""
    if not (
        isinstance(cls, PickledGlobal)
        and isinstance(base, PickledGlobal)
        and (base.module, base.name) == ("builtins", "object")
        and state is None
    ):
        raise pickle.UnpicklingError(
            "copyreg._reconstructor is accepted only for a plain instance of a foreign class"
        )
    return cls()


_NUMPY_RECONSTRUCT = np.ndarray.__reduce__(np.zeros(0))[0]
_NUMPY_SCALAR = np.float64(0.0).__reduce__()[0]
_NUMPY_FROMBUFFER = np.zeros(1).__reduce_ex__(5)[0]

_REBUILT: dict[tuple[str, str], object] = {
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
    ("numpy.core.multiarray", "_reconstruct"): _NUMPY_RECONSTRUCT,
    ("numpy._core.multiarray", "_reconstruct"): _NUMPY_RECONSTRUCT,
    ("numpy.core.multiarray", "scalar"): _NUMPY_SCALAR,
    ("numpy._core.multiarray", "scalar"): _NUMPY_SCALAR,
    ("numpy.core.numeric", "_frombuffer"): _NUMPY_FROMBUFFER,
    ("numpy._core.numeric", "_frombuffer"): _NUMPY_FROMBUFFER,
    ("builtins", "set"): set,
    ("builtins", "frozenset"): frozenset,
    ("builtins", "bytes"): _empty_bytes,
    ("builtins", "bytearray"): _bytearray,
    ("builtins", "complex"): complex,
    ("builtins", "slice"): slice,
    ("builtins", "range"): range,
    ("builtins", "Ellipsis"): Ellipsis,
    ("builtins", "NotImplemented"): NotImplemented,
    ("_codecs", "encode"): _bytes_from_latin1,
    ("shapely.io", "from_wkb"): _geometry_from_wkb,
    ("copyreg", "_reconstructor"): _plain_instance,
}
"""Globals rebuilt for real, by (module, name) after the Python 2 name mapping."""

_STDLIB_PLACEHOLDERS = frozenset(
    {("builtins", "type"), ("builtins", "object"), ("threading", "Thread")}
)
"""Standard-library globals that become placeholders instead of being refused."""

_REFUSED_PACKAGES = frozenset(sys.stdlib_module_names) | {"numpy"}
"""Top-level packages whose globals are refused unless rebuilt or placeholders."""


class _SafeUnpickler(pickle.Unpickler):
    """The C unpickler with every global decided by the rule in the module docstring."""

    def __init__(self, file: io.BytesIO, source: str) -> None:
        super().__init__(file)
        self._source = source
        self._placeholders: dict[tuple[str, str], PickledGlobal] = {}

    def find_class(self, module: str, name: str) -> object:
        key = NAME_MAPPING.get((module, name), (IMPORT_MAPPING.get(module, module), name))
        if key in _REBUILT:
            return _REBUILT[key]
        package = key[0].partition(".")[0]
        if key not in _STDLIB_PLACEHOLDERS and package in _REFUSED_PACKAGES:
            raise UnsafePickleError(
                f"{self._source}: refused, the file was not loaded: the pickle references "
                f"{module}.{name}, a standard-library or numpy global outside the safe "
                "unpickler's allow-list (such globals can run code)"
            )
        if key not in self._placeholders:
            self._placeholders[key] = PickledGlobal(*key)
        return self._placeholders[key]

    def persistent_load(self, pid: object) -> object:
        raise DatasetError(
            f"{self._source}: refused, the file was not loaded: it holds a persistent id "
            f"(type {type(pid).__name__}), which only the loader of the program that wrote it "
            "can resolve; or it is not a pickle at all"
        )


def loads_pickle(data: bytes, source: str = "<bytes>") -> object:
    """Unpickle bytes without running any code from them (see the module docstring).

    Args:
        data: one complete pickle, any protocol 0-5.
        source: how error messages name the data, e.g. a file path.

    Returns:
        The unpickled object: builtins, numpy arrays and scalars, shapely geometries,
        :class:`PickledGlobal` placeholders and :class:`PickledObject` records.

    Raises:
        UnsafePickleError: the pickle references a refused global.
        DatasetError: the data are empty, not a pickle, truncated, malformed, hold a persistent
            id, or continue after the pickle's STOP opcode.

    Example:
        >>> import pickle
        >>> loads_pickle(pickle.dumps({"xs": np.arange(3.0)}))
        {'xs': array([0., 1., 2.])}
        >>> robot = loads_pickle(b"cmylab.robots\\nRobot\\n(tR(dVx\\nI1\\nsb.")
        >>> robot.module, robot.name, attributes(robot)
        ('mylab.robots', 'Robot', {'x': 1})
        >>> loads_pickle(b"cos\\nsystem\\n(S'echo hi'\\ntR.")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        swarmguard.errors.UnsafePickleError: <bytes>: refused, ... references os.system, ...
    """
    if not isinstance(data, bytes | bytearray):
        raise InputError(f"data: expected bytes, got {type(data).__name__}")
    if len(data) == 0:
        raise DatasetError(f"{source}: empty, not a pickle; the file was not loaded")
    stream = io.BytesIO(data)
    try:
        result = _SafeUnpickler(stream, source).load()
    except DatasetError:
        raise
    except Exception as exc:
        raise DatasetError(
            f"{source}: {_describe_failure(data, exc)}; the file was not loaded"
        ) from exc
    if stream.tell() != len(data):
        raise DatasetError(
            f"{source}: {len(data) - stream.tell()} bytes follow the pickle's STOP opcode: not a "
            "single pickle; the file was not loaded"
        )
    return result


def load_pickle(path: str | os.PathLike[str]) -> object:
    """Unpickle a file without running any code from it (see the module docstring).

    Args:
        path: the pickle file, e.g. ``.../validation_data_tune_model/rs_0``.

    Returns:
        The unpickled object, as :func:`loads_pickle` returns it.

    Raises:
        UnsafePickleError: the pickle references a refused global.
        DatasetError: the file cannot be read, is empty, not a pickle, truncated or malformed.

    Example:
        >>> import pickle, tempfile, pathlib
        >>> with tempfile.TemporaryDirectory() as folder:
        ...     path = pathlib.Path(folder) / "run"
        ...     _ = path.write_bytes(pickle.dumps({"n_robots": 8}))
        ...     load_pickle(path)
        {'n_robots': 8}
    """
    try:
        with open(path, "rb") as file:
            data = file.read()
    except OSError as exc:
        raise DatasetError(f"{os.fspath(path)}: cannot be read ({exc})") from exc
    return loads_pickle(data, os.fspath(path))


def _describe_failure(data: bytes, exc: Exception) -> str:
    """Say in words why unpickling failed: not a pickle, truncated, or malformed."""
    reason = f"{type(exc).__name__}: {exc}"
    if data[:1] != pickle.PROTO:
        return f"not a pickle, or a malformed protocol 0-1 pickle ({reason})"
    if isinstance(exc, EOFError) or "truncated" in str(exc):
        return f"truncated: the data end before the pickle's STOP opcode ({reason})"
    return f"a malformed or corrupted pickle ({reason})"
