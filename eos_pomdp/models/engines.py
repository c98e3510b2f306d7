"""Physics engines behind one small interface: batched open-loop rollouts of the pusher over many worlds.

``native``: MuJoCo's C engine through ``mujoco.rollout`` on a persistent pool of threads, one ``MjData`` per
thread (the fast path on a small CPU: its broad phase skips the parked objects). ``mjx``: ``mujoco.mjx`` with
``jax.jit`` over ``jax.vmap`` of a ``lax.scan`` of ``mjx.step``; that vmap over the batch of (world, push) pairs is
the only one. ``mjx-warp``: the same function over MJX's Warp implementation (MuJoCo Warp's kernels under the MJX
API; the ``gpu`` extra), the fast path on a GPU for large batches. ``auto`` (opt-in) takes ``mjx-warp`` for batches
of at least :data:`AUTO_WARP_ROWS` rows where JAX sees a GPU and Warp is installed, else ``native``. All run the
same model (``BatchedScene.mj_model``) with the same solver budget, and agree on a test scene within the tolerance
stated in ``tests/models/test_engines.py``. MuJoCo Warp is not bit-deterministic (atomic sums on the GPU), so no
default picks it.
"""

from __future__ import annotations

import importlib.util
import os
from typing import Callable, Protocol

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from eos_pomdp.belief.config import bucket
from eos_pomdp.errors import BackendUnavailableError, CapacityError, ConfigError, InputError
from eos_pomdp.models.scene import BatchedScene

ACCELERATOR_BACKENDS = ("gpu", "cuda", "rocm", "tpu")
# ``auto``: from this many rows on, MJX-Warp on a GPU beats native MuJoCo on 16 CPU threads
# (docs/results/planner_engines_h100.json).
AUTO_WARP_ROWS = 16384
#: The environment variable that sets the native engine's default thread count (a Ray worker of the benchmarks gets
#: its one CPU's worth, :func:`eos_pomdp.bench.distributed.worker_env`); unset: every CPU core.
PHYSICS_THREADS_ENV = "EOS_POMDP_PHYSICS_THREADS"
# MuJoCo Warp's overflow bits that mean lost contacts or constraints (its solver's iteration limit is not one).
_WARP_CAPACITY_BITS = 1 | 2 | 4 | 8  # NEFC, NJMAX_NNZ, BROADPHASE, NARROWPHASE
_WARP_BADQACC_BIT = 4096


class PhysicsEngine(Protocol):
    """Batched rollouts on one scene.

    ``rollout(qpos (B, nq), qvel (B, nv), path (B, T, 3)) -> (qpos, qvel)`` after T steps, where ``path`` holds
    the pusher's mocap position at each step (table frame, metres). Arrays are numpy (native) or JAX (mjx). A row
    whose simulation went unstable (MuJoCo's "Nan, Inf or huge value in QACC", e.g. interpenetrating objects)
    comes back as NaN, so that no caller mistakes its reset or diverged state for an outcome.
    """

    name: str
    scene: BatchedScene

    def rollout(self, qpos, qvel, path): ...


def default_physics_threads() -> int:
    """The native engine's thread count: ``$EOS_POMDP_PHYSICS_THREADS`` where set, else every CPU core. Raises
    :class:`ConfigError` for a value that is not a whole number >= 1."""
    text = os.environ.get(PHYSICS_THREADS_ENV, "")
    if not text:
        return os.cpu_count() or 1
    if not text.isdigit() or int(text) < 1:
        raise ConfigError(f"{PHYSICS_THREADS_ENV} must be a whole number >= 1 (threads of the native physics "
                          f"engine), got {text!r}")
    return int(text)


class NativeEngine:
    """MuJoCo's C engine on ``nthread`` threads (default: ``$EOS_POMDP_PHYSICS_THREADS``, else every CPU core).
    Each rollout runs on one thread from its own state, so the thread count changes the time, never the result."""

    name = "native"

    def __init__(self, scene: BatchedScene, nthread: int | None = None):
        self.scene = scene
        m = scene.mj_model
        self.nthread = int(nthread or default_physics_threads())
        self._datas = [mujoco.MjData(m) for _ in range(self.nthread)]
        self._pool = mj_rollout.Rollout(nthread=self.nthread)
        self._spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self._nstate = mujoco.mj_stateSize(m, self._spec)
        # Where qpos and qvel sit in a full-physics state vector: the order is time, qpos, qvel, ...
        self._q0 = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_TIME)
        self._v0 = self._q0 + m.nq

    def rollout(self, qpos, qvel, path):
        m = self.scene.mj_model
        qpos, qvel, path = (np.asarray(a, np.float64) for a in (qpos, qvel, path))
        if qpos.shape[1:] != (m.nq,) or qvel.shape != (len(qpos), m.nv) or path.shape[::2] != (len(qpos), 3):
            raise InputError(f"rollout wants qpos (B, {m.nq}), qvel (B, {m.nv}), path (B, T, 3); got "
                             f"{qpos.shape}, {qvel.shape}, {path.shape}")
        state0 = np.zeros((len(qpos), self._nstate))
        state0[:, self._q0:self._q0 + m.nq] = qpos
        state0[:, self._v0:self._v0 + m.nv] = qvel
        state, _ = self._pool.rollout(m, self._datas, state0, path, control_spec=mujoco.mjtState.mjSTATE_MOCAP_POS,
                                      skip_checks=False)
        last = state[:, -1]
        qpos, qvel = last[:, self._q0:self._q0 + m.nq].copy(), last[:, self._v0:self._v0 + m.nv].copy()
        # MuJoCo resets an unstable row to the model's qpos0 and time 0 and goes on: its clock falls behind.
        reset = last[:, 0] < (path.shape[1] - 0.5) * m.opt.timestep
        qpos[reset], qvel[reset] = np.nan, np.nan
        return qpos, qvel

    def close(self) -> None:
        self._pool.close()


def _mjx_one(mx, d0, qpos, qvel, path):
    from mujoco import mjx

    def step(d, p):
        return mjx.step(mx, d.replace(mocap_pos=p[None, :])), None

    d, _ = jax.lax.scan(step, d0.replace(qpos=qpos, qvel=qvel), path)
    # MuJoCo Warp ORs each step's overflows into a per-world bit mask; the pure-JAX implementation has none.
    overflow = getattr(d._impl, "overflow", jnp.zeros((), jnp.int32))
    return d.qpos, d.qvel, jnp.reshape(overflow, (-1,))[0]


# The one vmap over (world, push) pairs; module level, so that scenes of the same capacities share the compilation.
_mjx_rollout = jax.jit(jax.vmap(_mjx_one, in_axes=(None, None, 0, 0, 0)))


def _padded_rows(n: int) -> np.ndarray:
    """Rows padded to a power-of-two bucket (at least 16; the padding repeats row 0), so that the numbers of worlds
    and pushes of a plan, and the rows that share a simulation, do not each compile anew."""
    return np.minimum(np.arange(bucket(n, 16)), n - 1)


class MjxEngine:
    """``mujoco.mjx`` (pure-JAX implementation) on JAX's default device."""

    name = "mjx"

    def __init__(self, scene: BatchedScene):
        from mujoco import mjx

        if scene.mj_model.nmocap != 1:
            raise InputError("the MJX engine expects exactly one mocap body (the pusher)")
        self.scene = scene
        self.mx = mjx.put_model(scene.mj_model, impl="jax")
        self._d0 = mjx.make_data(self.mx, impl="jax")

    def rollout(self, qpos, qvel, path):
        n = len(qpos)
        rows = _padded_rows(n)
        take = lambda a: jax.device_put(np.asarray(a, np.float32)[rows])  # noqa: E731
        qpos_out, qvel_out, _ = _mjx_rollout(self.mx, self._d0, take(qpos), take(qvel), take(path))
        return np.asarray(qpos_out)[:n], np.asarray(qvel_out)[:n]

    def close(self) -> None:
        """Nothing to release (the compiled function is shared)."""


def warp_available() -> bool:
    """Whether MJX's Warp implementation can run here (``warp-lang`` installed: the ``gpu`` extra)."""
    return importlib.util.find_spec("warp") is not None


class MjxWarpEngine:
    """MJX's Warp implementation (MuJoCo Warp's kernels, single precision) on JAX's default device; its GPU
    kernels compile on first use (about two minutes on an H100, cached by Warp after).

    MuJoCo Warp holds contacts and constraint rows in buffers of fixed size: ``contacts`` per row (default 8 per
    geom of the scene, the most a box–box pair makes) and 4 constraint rows per contact (pyramidal friction cones of
    dimension 3). A rollout whose buffers overflowed runs again with twice the room, up to ``grow`` times, and then
    raises :class:`~eos_pomdp.errors.CapacityError`. A batch whose buffers do not fit the device's memory runs in
    chunks of half as many rows (``max_rows`` remembers the largest that fits; at 16 worlds × 4,096 pushes an H100's
    80 GB did not hold them). A row whose accelerations went bad comes back NaN, as the other engines' do."""

    name = "mjx-warp"

    def __init__(self, scene: BatchedScene, contacts: int | None = None, grow: int = 3, max_rows: int | None = None):
        if not warp_available():
            raise BackendUnavailableError("the mjx-warp engine needs warp-lang: pip install 'eos_pomdp[gpu]'")
        from mujoco import mjx

        m = scene.mj_model
        if m.nmocap != 1:
            raise InputError("the MJX engine expects exactly one mocap body (the pusher)")
        self.scene = scene
        self.contacts = int(contacts or 8 * m.ngeom)
        self.grow = int(grow)
        self.max_rows = max_rows
        mx = mjx.put_model(m, impl="warp")
        # Overflows are read from the data after each rollout, not printed from inside the kernels.
        self.mx = mx.replace(opt=mx.opt.replace(_impl=mx.opt._impl.replace(warn_overflow=0)))
        self._data: dict[tuple[int, int], object] = {}

    def _d0(self, rows: int, contacts: int):
        from mujoco import mjx

        if (rows, contacts) not in self._data:
            self._data[rows, contacts] = mjx.make_data(self.scene.mj_model, impl="warp", naconmax=contacts * rows,
                                                       njmax=4 * contacts)
        return self._data[rows, contacts]

    def _run(self, qpos, qvel, path):
        """One call over all rows: (qpos, qvel, overflow bits) as numpy, the contact buffers grown as needed."""
        n = len(qpos)
        rows = _padded_rows(n)
        args = [jax.device_put(np.asarray(a, np.float32)[rows]) for a in (qpos, qvel, path)]
        for _ in range(self.grow + 1):
            qpos_out, qvel_out, overflow = _mjx_rollout(self.mx, self._d0(len(rows), self.contacts), *args)
            overflow = np.asarray(overflow)[:n]
            if not (overflow & _WARP_CAPACITY_BITS).any():
                return np.array(qpos_out[:n], np.float64), np.array(qvel_out[:n], np.float64), overflow
            self._data.clear()
            self.contacts *= 2
        raise CapacityError(f"MuJoCo Warp's contact buffers overflowed at {self.contacts // 2} contacts per row "
                            f"after {self.grow} doublings; pass MjxWarpEngine(contacts=...) larger")

    def rollout(self, qpos, qvel, path):
        n = len(qpos)
        while True:
            chunk = min(n, self.max_rows or n)
            try:
                parts = [self._run(qpos[i:i + chunk], qvel[i:i + chunk], path[i:i + chunk]) for i in range(0, n, chunk)]
                break
            except jax.errors.JaxRuntimeError as err:
                if "allocate" not in str(err) or chunk <= 16:
                    raise CapacityError(f"MuJoCo Warp failed on {chunk} rows of {self.contacts} contacts each: "
                                        f"{err}") from err
                self._data.clear()
                self.max_rows = chunk // 2
        qpos_out, qvel_out, overflow = (np.concatenate(a) for a in zip(*parts))
        finite = np.isfinite(qpos_out).all(1) & np.isfinite(qvel_out).all(1)
        bad = (overflow & _WARP_BADQACC_BIT).astype(bool) | ~finite
        qpos_out[bad], qvel_out[bad] = np.nan, np.nan
        return qpos_out, qvel_out

    def close(self) -> None:
        """Drops the cached data buffers (the compiled function is shared)."""
        self._data.clear()


class AutoEngine:
    """``native`` below :data:`AUTO_WARP_ROWS` rows or without a GPU, ``mjx-warp`` from there on (opt-in: the
    choice, and with it the last bits of the results, depends on the batch size and the machine)."""

    name = "auto"

    def __init__(self, scene: BatchedScene):
        self.scene = scene
        self._engines: dict[str, PhysicsEngine] = {}

    def engine_for(self, rows: int) -> str:
        """The engine that runs a batch of ``rows`` rows here."""
        gpu = jax.default_backend() in ("gpu", "cuda")
        return "mjx-warp" if gpu and rows >= AUTO_WARP_ROWS and warp_available() else "native"

    def rollout(self, qpos, qvel, path):
        name = self.engine_for(len(qpos))
        if name not in self._engines:
            self._engines[name] = ENGINES[name](self.scene)
        return self._engines[name].rollout(qpos, qvel, path)

    def close(self) -> None:
        for engine in self._engines.values():
            engine.close()
        self._engines.clear()


ENGINES: dict[str, Callable[[BatchedScene], PhysicsEngine]] = {
    "native": NativeEngine, "mjx": MjxEngine, "mjx-warp": MjxWarpEngine, "auto": AutoEngine}


def default_engine_name() -> str:
    """``"mjx"`` when JAX sees an accelerator, else ``"native"``."""
    return "mjx" if jax.default_backend() in ACCELERATOR_BACKENDS else "native"


def make_engine(name: str | None, scene: BatchedScene) -> PhysicsEngine:
    """The engine registered as ``name`` (``None``: :func:`default_engine_name`) on ``scene``."""
    name = name or default_engine_name()
    if name not in ENGINES:
        raise ConfigError(f"unknown physics engine {name!r}; choose one of {sorted(ENGINES)}")
    return ENGINES[name](scene)


__all__ = ["AUTO_WARP_ROWS", "ENGINES", "PHYSICS_THREADS_ENV", "AutoEngine", "MjxEngine", "MjxWarpEngine",
           "NativeEngine", "PhysicsEngine", "default_engine_name", "default_physics_threads", "make_engine",
           "warp_available"]
