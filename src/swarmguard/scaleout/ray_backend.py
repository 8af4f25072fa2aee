"""Ray as a :class:`concurrent.futures.Executor`, and the choice of backend by name."""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import Executor, Future
from contextlib import AbstractContextManager, nullcontext
from types import ModuleType
from typing import Any

from swarmguard.checks import import_extra
from swarmguard.errors import ConfigurationError

__all__ = ["BACKENDS", "RayExecutor", "executor_for", "require_ray"]

#: The backends ``--backend`` takes.
BACKENDS = ("local", "ray")

#: Ray's switch that, at "0", keeps a local instance on 127.0.0.1 (no cluster networking).
_LOOPBACK_ONLY = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


def require_ray() -> ModuleType:
    """The ``ray`` module.

    Raises:
        ConfigurationError: it is not installed; the message says how to install it.
    """
    return import_extra("ray", "ray", "backend 'ray'")


class RayExecutor(Executor):
    """Tasks on Ray: a cluster at ``address`` (``HOST:PORT``, or ``"auto"`` on a cluster node),
    or, without one, a Ray instance of this machine bound to 127.0.0.1 alone.

    Example (with the ``ray`` extra)::

        with RayExecutor() as pool:
            squares = [f.result() for f in [pool.submit(pow, n, 2) for n in range(4)]]
    """

    def __init__(self, address: str | None = None, *, cpus: int | None = None) -> None:
        if address is None:
            # Ray binds a single-machine instance to the loopback address only when it does
            # not set up for a cluster; read when ray is first imported
            os.environ.setdefault(_LOOPBACK_ONLY, "0")
        self._ray = require_ray()
        self._started = False
        if not self._ray.is_initialized():
            settings: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if address is None:
                settings |= {"address": "local", "_node_ip_address": "127.0.0.1"}
                if self._ray._private.ray_constants.ENABLE_RAY_CLUSTER:
                    raise ConfigurationError(
                        f"a local Ray instance must stay on 127.0.0.1: set {_LOOPBACK_ONLY}=0 "
                        "before Ray is imported, or give a cluster's address"
                    )
                settings["num_cpus"] = cpus or os.cpu_count() or 1
            else:
                settings["address"] = address
            try:
                self._ray.init(**settings)
            except (ConnectionError, RuntimeError, ValueError) as error:
                raise ConfigurationError(
                    f"address: cannot reach Ray at {address}: {error}"
                ) from None
            self._started = True
        self._remotes: dict[Callable[..., Any], Any] = {}

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        """Run ``fn(*args, **kwargs)`` as a Ray task; its future."""
        if fn not in self._remotes:
            self._remotes[fn] = self._ray.remote(fn)
        return self._remotes[fn].remote(*args, **kwargs).future()

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """Stop the Ray instance this executor started (one it joined keeps running)."""
        if self._started:
            self._ray.shutdown()
            self._started = False


def executor_for(
    backend: str, address: str | None, workers: int
) -> AbstractContextManager[Executor | None]:
    """The executor of ``backend``: Ray (at ``address``), local processes (``workers`` > 1), or
    None (run here, one at a time).

    Raises:
        ConfigurationError: an unknown backend, an address without Ray, or Ray missing.
    """
    if backend not in BACKENDS:
        raise ConfigurationError(f"backend: expected one of {', '.join(BACKENDS)}, got {backend!r}")
    if backend == "ray":
        return RayExecutor(address)
    if address is not None:
        raise ConfigurationError("address: only with backend 'ray'")
    if workers > 1:
        from swarmguard.simulation.generate import worker_pool

        return worker_pool(workers)
    return nullcontext(None)
