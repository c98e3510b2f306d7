"""Scenes of a benchmark run in parallel on Ray: a local runtime of N worker processes, or an existing cluster.

Every scene-level benchmark hands its scenes to :func:`map_scenes` instead of looping over them. Without workers
(the default) the scenes run here, one after the other, and Ray is not imported. With ``workers`` or ``address``,
each worker is a Ray actor, one process that keeps its compiled functions across the scenes it runs; the scenes
are independent tasks, each handed to the next free worker. Workers return rows; this process alone appends them
to the run's ``.jsonl`` (:class:`~eos_pomdp.bench.results.SceneLog`) as they arrive, in completion order, and
returns them in scene order, so the summary is computed as in a serial run.

A row is the serial run's, scene by scene: a worker computes with this process's settings (:func:`worker_env`:
the platform, XLA's flags, the thread counts of OpenMP and OpenBLAS, which change the last bits of sums) and reads
and writes the same persistent compilation cache (XLA's flags are part of its key, so a warm cache stays warm).
Only timings and the counts of ``compilations`` differ (each worker compiles for itself what is not in the cache).

``run_scene`` travels to each worker once, pickled: a module-level function or a picklable callable of plain
arguments (configs, names), never JAX arrays. Files it writes (panels, recorded episodes) land on the machine that
ran the scene; on a cluster, every machine needs ``eos_pomdp`` installed.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable, Iterable

from eos_pomdp.bench.results import SceneLog, scene_row
from eos_pomdp.errors import BackendUnavailableError, ConfigError, EOSError

#: Environment variables a worker takes from this process, where set: the platform, the renderer, XLA's flags, MKL's
#: thread count.
INHERITED_ENV = ("JAX_PLATFORMS", "MUJOCO_GL", "PYOPENGL_PLATFORM", "XLA_FLAGS", "MKL_NUM_THREADS")


def map_scenes(run_scene: Callable[[object], dict], scenes: Iterable[tuple[object, object]], log: SceneLog, *,
               workers: int = 0, address: str | None = None, progress: str | None = None,
               total: int | None = None) -> list[dict]:
    """One row per ``(scene id, scene)`` of ``scenes``, in their order (:func:`~eos_pomdp.bench.results.scene_row`:
    a scene that raises an :class:`EOSError` is a row with its error), each recorded in ``log`` as it finishes;
    scenes ``log`` already holds (``--resume``) are not run again. ``workers``: 0 runs them here; N > 0 runs them
    on N Ray workers, in a local runtime of N CPUs, or on the cluster at ``address`` (``"auto"``, ``"HOST:PORT"``;
    without ``workers``: one worker per CPU of the cluster). ``progress``: the label of one progress bar over the
    scenes (None: no bar); ``total``: their number, when ``scenes`` has no length. Raises
    :class:`BackendUnavailableError` when Ray is wanted but not installed, :class:`ConfigError` for ``workers`` < 0."""
    if workers < 0:
        raise ConfigError(f"workers must be >= 0 (0: run the scenes in this process), got {workers}")
    total = len(scenes) if total is None and hasattr(scenes, "__len__") else total
    bar = _bar(progress, total)
    try:
        if not workers and address is None:
            return log.rows(_counted(scenes, bar), run_scene)
        return _map_on_ray(run_scene, scenes, log, workers, address, bar)
    finally:
        if bar is not None:
            bar.close()


def _bar(label: str | None, total: int | None):
    if label is None:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=label, unit="scene")


def _counted(scenes, bar):
    for item in scenes:
        yield item
        if bar is not None:
            bar.update(1)


class SceneWorker:
    """A Ray actor's state: ``run_scene`` and the process's warm JAX caches, kept across the scenes it runs;
    ``cache_dir``: the persistent compilation cache's directory."""

    def __init__(self, run_scene: Callable[[object], dict], cache_dir: str):
        from eos_pomdp.jax_cache import enable_compilation_cache

        enable_compilation_cache(cache_dir)
        self.run_scene = run_scene

    def row(self, scene_id, scene) -> dict:
        """The scene's row (:func:`~eos_pomdp.bench.results.scene_row`)."""
        return scene_row(self.run_scene, scene_id, scene)


def _map_on_ray(run_scene, scenes, log: SceneLog, workers: int, address: str | None, bar) -> list[dict]:
    """:func:`map_scenes` on Ray: each worker runs one scene at a time and gets the next one pulled from ``scenes``
    when it returns; rows are recorded as they arrive. On the way out, Ctrl-C included, the workers end, and a Ray
    runtime started here shuts down. Raises :class:`ConfigError` for more workers than the runtime has CPUs."""
    ray = _import_ray()
    started = not ray.is_initialized()
    if started:
        _start(ray, workers, address)
    actors = []
    try:
        cpus = int(ray.cluster_resources().get("CPU", 0))
        if workers > cpus:  # the workers beyond the CPUs would never start, nor the scenes handed to them
            raise ConfigError(f"{workers} workers need as many CPUs; the Ray runtime "
                              f"{'at ' + address if address else 'of this process'} has {cpus}")
        actor = ray.remote(num_cpus=1, runtime_env={"env_vars": worker_env()})(SceneWorker)
        actors = [actor.remote(run_scene, _cache_dir()) for _ in range(workers or cpus)]
        order, pending, todo = [], {}, iter(scenes)

        def hand_out(worker) -> None:
            for scene_id, scene in todo:
                order.append(scene_id)
                if log.get(scene_id) is None:
                    pending[worker.row.remote(scene_id, scene)] = worker
                    return
                if bar is not None:
                    bar.update(1)

        for worker in actors:
            hand_out(worker)
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            worker = pending.pop(ref)
            log.add(_result(ray, ref))
            if bar is not None:
                bar.update(1)
            hand_out(worker)
        return [log.get(scene_id) for scene_id in order]
    finally:
        for worker in actors:
            ray.kill(worker)
        if started:
            ray.shutdown()


def _result(ray, ref) -> dict:
    """The row of a finished task; a library error raised in the worker (a :class:`ConfigError`: the run's, not the
    scene's) is raised here as itself, not wrapped in Ray's error."""
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as err:
        if isinstance(err.cause, EOSError):
            raise err.cause from None
        raise


def _cache_dir() -> str:
    """The persistent compilation cache's directory in this process (the default one when it is off here)."""
    import jax

    from eos_pomdp.jax_cache import DEFAULT_CACHE_DIR

    return jax.config.jax_compilation_cache_dir or str(DEFAULT_CACHE_DIR)


def _import_ray():
    try:
        import ray
    except ImportError:
        raise BackendUnavailableError("running scenes on workers (--workers, --address) needs Ray: "
                                      "pip install 'eos_pomdp[distributed]'") from None
    return ray


def worker_env() -> dict[str, str]:
    """The environment variables of every worker: :data:`INHERITED_ENV` as set here, the thread counts of OpenMP
    (Open3D) and OpenBLAS (numpy) this process computes with, and the native physics engine's threads. The first two
    change the last bits of sums, and through thresholds a row, so a worker keeps them rather than taking Ray's one
    thread; the physics threads change only the time (each rollout runs on one thread), so a worker, which Ray
    gives one CPU, simulates on one thread (:data:`~eos_pomdp.models.engines.PHYSICS_THREADS_ENV`, unless set here):
    N workers use N CPUs, and 16 workers on 16 cores do not each start 16 physics threads."""
    from eos_pomdp.models.engines import PHYSICS_THREADS_ENV

    env = {name: os.environ[name] for name in INHERITED_ENV if name in os.environ}
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    env["OMP_NUM_THREADS"] = os.environ.get("OMP_NUM_THREADS") or str(cpus)
    env["OPENBLAS_NUM_THREADS"] = os.environ.get("OPENBLAS_NUM_THREADS") or env["OMP_NUM_THREADS"]
    env[PHYSICS_THREADS_ENV] = os.environ.get(PHYSICS_THREADS_ENV) or "1"
    return env


def _start(ray, workers: int, address: str | None) -> None:
    """A local runtime of ``workers`` CPUs, or a connection to the cluster at ``address`` (whose own settings hold:
    Ray refuses resource and dashboard options when it connects)."""
    with warnings.catch_warnings():
        # Ray starts its processes with subprocess (fork, then exec at once), which JAX's warning about forking a
        # multithreaded process does not concern.
        warnings.filterwarnings("ignore", "os.fork", RuntimeWarning)
        if address is None:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        else:
            _reachable(address)
            ray.init(address=address, log_to_driver=False)


#: Seconds to wait for a cluster's head to answer before the run is given up (Ray itself retries for minutes).
CONNECT_TIMEOUT_S = 10.0


def _reachable(address: str) -> None:
    """Raise :class:`ConfigError` unless a ``HOST:PORT`` address accepts a connection within
    :data:`CONNECT_TIMEOUT_S` (``"auto"`` and ``ray://`` addresses are left to Ray)."""
    import socket

    host, sep, port = address.rpartition(":")
    if address == "auto" or "://" in address:
        return
    if not sep or not host or not port.isdigit():
        raise ConfigError(f"a Ray cluster's address is 'auto' or HOST:PORT (e.g. head:6379), got {address!r}")
    try:
        socket.create_connection((host, int(port)), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as err:
        raise ConfigError(f"no Ray cluster answers at {address} ({err.strerror or err}); start one with "
                          f"`ray start --head` or give its head's HOST:PORT") from None


__all__ = ["INHERITED_ENV", "SceneWorker", "map_scenes", "worker_env"]
