"""Scale-out: running swarmguard's parallel work on a Ray cluster instead of local processes.

:class:`RayExecutor` is a :class:`concurrent.futures.Executor` whose tasks run on Ray, so any
step that takes an executor (simulation shards, search workers, ablation networks) runs on a
cluster unchanged and gives the same seeded result as on local processes. Ray is the optional
``ray`` extra (``pip install -e ".[ray]"``); :func:`executor_for` says which to install.
"""

from __future__ import annotations

from swarmguard.scaleout.ray_backend import BACKENDS, RayExecutor, executor_for, require_ray

__all__ = ["BACKENDS", "RayExecutor", "executor_for", "require_ray"]
