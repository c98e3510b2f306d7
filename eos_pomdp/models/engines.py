"""Physics engines behind one small interface: batched open-loop rollouts of the pusher over many worlds.

``native``: MuJoCo's C engine through ``mujoco.rollout`` on a persistent pool of threads, one ``MjData`` per
thread (the fast path on a small CPU: its broad phase skips the parked objects). ``mjx``: ``mujoco.mjx`` with
``jax.jit`` over ``jax.vmap`` of a ``lax.scan`` of ``mjx.step`` (the fast path on an accelerator); that vmap
over the batch of (world, push) pairs is the only one. Both run the same model (``BatchedScene.mj_model``) with the
same solver budget, and agree on a test scene within the tolerance stated in ``tests/models/test_engines.py``.
"""

from __future__ import annotations

import os
from typing import Callable, Protocol

import jax
import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from eos_pomdp.belief.config import bucket
from eos_pomdp.errors import ConfigError, InputError
from eos_pomdp.models.scene import BatchedScene

ACCELERATOR_BACKENDS = ("gpu", "cuda", "rocm", "tpu")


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


class NativeEngine:
    """MuJoCo's C engine on ``nthread`` threads (default: every CPU core)."""

    name = "native"

    def __init__(self, scene: BatchedScene, nthread: int | None = None):
        self.scene = scene
        m = scene.mj_model
        self.nthread = int(nthread or os.cpu_count() or 1)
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
    return d.qpos, d.qvel


# The one vmap over (world, push) pairs; module level, so that scenes of the same capacities share the compilation.
_mjx_rollout = jax.jit(jax.vmap(_mjx_one, in_axes=(None, None, 0, 0, 0)))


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
        """The rows padded to a power-of-two bucket (at least 16; the padding repeats row 0), so that the numbers of
        worlds and pushes of a plan, and the rows that share a simulation, do not each compile anew."""
        n = len(qpos)
        rows = np.minimum(np.arange(bucket(n, 16)), n - 1)
        take = lambda a: jax.device_put(np.asarray(a, np.float32)[rows])  # noqa: E731
        qpos_out, qvel_out = _mjx_rollout(self.mx, self._d0, take(qpos), take(qvel), take(path))
        return np.asarray(qpos_out)[:n], np.asarray(qvel_out)[:n]

    def close(self) -> None:
        """Nothing to release (the compiled function is shared)."""


ENGINES: dict[str, Callable[[BatchedScene], PhysicsEngine]] = {"native": NativeEngine, "mjx": MjxEngine}


def default_engine_name() -> str:
    """``"mjx"`` when JAX sees an accelerator, else ``"native"``."""
    return "mjx" if jax.default_backend() in ACCELERATOR_BACKENDS else "native"


def make_engine(name: str | None, scene: BatchedScene) -> PhysicsEngine:
    """The engine registered as ``name`` (``None``: :func:`default_engine_name`) on ``scene``."""
    name = name or default_engine_name()
    if name not in ENGINES:
        raise ConfigError(f"unknown physics engine {name!r}; choose one of {sorted(ENGINES)}")
    return ENGINES[name](scene)


__all__ = ["ENGINES", "MjxEngine", "NativeEngine", "PhysicsEngine", "default_engine_name", "make_engine"]
