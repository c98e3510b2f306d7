"""Batched scene, engines and the simulated push: parking, agreement of native and MJX, purity, composition."""

import numpy as np
import pytest

from eos_pomdp.camera import Intrinsics
from eos_pomdp.errors import CapacityError, ConfigError, InputError
from eos_pomdp.bench.distributed import worker_env
from eos_pomdp.models import (ENGINES, BatchedScene, PushBatch, PushSimulator, PhysicsConfig, box_object,
                              default_engine_name, look_at, make_engine)
from eos_pomdp.models.engines import PHYSICS_THREADS_ENV, default_physics_threads

ONE = box_object([0.0, 0.0, 0.025], [0.05, 0.025, 0.025])
LEFT = box_object([-0.025, 0.0, 0.025], [0.025, 0.025, 0.025])
RIGHT = box_object([0.025, 0.0, 0.025], [0.025, 0.025, 0.025])
WORLDS = np.array([[1, 0, 0], [0, 1, 1]], bool)
ALONG_X = (np.array([-0.075, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]))  # through both centroids
ALONG_Y = (np.array([-0.025, -0.05, 0.0]), np.array([0.0, 1.0, 0.0]))  # on the left half only


def pushes(*lines, distance=0.05, height=0.02):
    start, direction = (np.array(v) for v in zip(*lines))
    return PushBatch(start, direction, np.full(len(lines), distance), np.full(len(lines), height))


def test_scene_parks_objects_outside_each_world():
    scene = BatchedScene([ONE, LEFT, RIGHT], WORLDS)
    qpos = scene.world_qpos(WORLDS)
    poses = scene.object_poses(qpos)
    np.testing.assert_allclose(poses[0, 0, :3], ONE.position)
    assert (np.linalg.norm(poses[0, 1:, :3], axis=1) > 5).all()  # the halves are parked in world 0
    assert (np.linalg.norm(poses[1, 0, :3]) > 5) and np.allclose(poses[1, 1, :3], LEFT.position)
    assert scene.mj_model.nexclude == 2  # the single box never meets either half
    with pytest.raises(CapacityError):
        BatchedScene([ONE, LEFT, RIGHT], WORLDS, capacity=2)
    with pytest.raises(InputError):
        BatchedScene([ONE], WORLDS)
    with pytest.raises(ConfigError):
        PhysicsConfig(collision="cylinder")


def test_registry_and_default():
    from eos_pomdp.cli.bench import ENGINE_NAMES

    assert set(ENGINES) == {"native", "mjx", "mjx-warp", "auto"} == set(ENGINE_NAMES)
    assert default_engine_name() == "native"  # the tests run JAX on the CPU
    with pytest.raises(ConfigError):
        make_engine("bullet", BatchedScene([ONE], np.ones((1, 1), bool)))


def _two_box_rollout_inputs():
    config = PhysicsConfig(collision="box", max_distance=0.04, settle_steps=2)
    scene = BatchedScene([LEFT, RIGHT], np.array([[1, 1]], bool), config)
    rows = pushes(((-0.06, 0.0, 0.0), (1.0, 0.0, 0.0)), ((-0.025, -0.05, 0.0), (0.0, 1.0, 0.0)), distance=0.04)
    path = scene.pusher_path(rows.start, rows.direction, rows.distance, rows.height)
    qpos = scene.world_qpos(np.ones((2, 2), bool))
    return scene, qpos, np.zeros((2, scene.mj_model.nv)), path


def test_auto_engine_runs_native_on_a_cpu_and_mjx_warp_needs_warp(monkeypatch):
    from eos_pomdp.errors import BackendUnavailableError
    from eos_pomdp.models import engines

    scene, qpos, qvel, path = _two_box_rollout_inputs()
    auto = make_engine("auto", scene)
    assert auto.engine_for(1) == auto.engine_for(10**6) == "native"  # JAX runs on the CPU here
    np.testing.assert_array_equal(auto.rollout(qpos, qvel, path)[0], make_engine("native", scene).rollout(
        qpos, qvel, path)[0])
    monkeypatch.setattr(engines, "warp_available", lambda: False)
    with pytest.raises(BackendUnavailableError, match="gpu"):
        make_engine("mjx-warp", scene)


def test_native_push_moves_the_pushed_objects_and_nothing_else():
    scene = BatchedScene([ONE, LEFT, RIGHT], WORLDS)
    sim = PushSimulator(scene, look_at([0, -0.4, 0.45], [0, 0, 0.02]), Intrinsics(60, 60, 39.5, 29.5, 80, 60),
                        engine="native")
    state = sim.initial_state(scene.worlds[[0, 1, 0, 1]])
    new, depth = sim.step(state, pushes(ALONG_X, ALONG_X, ALONG_Y, ALONG_Y))
    p0, p1 = scene.object_poses(np.asarray(state.qpos)), scene.object_poses(np.asarray(new.qpos))
    dx = p1[..., :3] - p0[..., :3]
    assert dx[0, 0, 0] > 0.02 and dx[1, 1, 0] > 0.02 and dx[1, 2, 0] > 0.02  # x: everything slides along x
    assert dx[3, 1, 1] > 0.02 and np.linalg.norm(dx[3, 2]) < 0.005  # y on the left half: the right one stays
    np.testing.assert_allclose(p1[0, 1:, :3], p0[0, 1:, :3])  # parked objects are re-parked
    assert depth.shape == (4, 60, 80) and np.isfinite(np.asarray(depth)).all()
    again, _ = sim.step(state, pushes(ALONG_X, ALONG_X, ALONG_Y, ALONG_Y))
    np.testing.assert_array_equal(np.asarray(again.qpos), np.asarray(new.qpos))  # pure: same input, same output
    later, _ = sim.step(new, pushes(ALONG_X, ALONG_X, ALONG_Y, ALONG_Y))  # a second push composes
    assert scene.object_poses(np.asarray(later.qpos))[0, 0, 0] > p1[0, 0, 0]


def test_native_thread_count_comes_from_the_environment_and_changes_no_row(monkeypatch):
    scene = BatchedScene([ONE, LEFT, RIGHT], WORLDS)
    camera = look_at([0, -0.4, 0.45], [0, 0, 0.02]), Intrinsics(60, 60, 39.5, 29.5, 80, 60)
    rows = []
    for threads in ("1", "3"):
        monkeypatch.setenv(PHYSICS_THREADS_ENV, threads)
        sim = PushSimulator(scene, *camera, engine="native")
        assert sim.engine.nthread == int(threads)
        state = sim.initial_state(scene.worlds[[0, 1, 0, 1]])
        rows.append(np.asarray(sim.step(state, pushes(ALONG_X, ALONG_X, ALONG_Y, ALONG_Y))[0].qpos))
    np.testing.assert_array_equal(rows[0], rows[1])  # each rollout on one thread: the count changes only the time
    assert worker_env()[PHYSICS_THREADS_ENV] == "3"  # set here: the workers keep it
    monkeypatch.delenv(PHYSICS_THREADS_ENV)
    assert worker_env()[PHYSICS_THREADS_ENV] == "1"  # else a Ray worker, which has one CPU, simulates on one
    for bad in ("0", "two", "-1"):
        monkeypatch.setenv(PHYSICS_THREADS_ENV, bad)
        with pytest.raises(ConfigError, match=PHYSICS_THREADS_ENV):
            default_physics_threads()


def test_objects_that_overlap_at_rest_do_not_collide_and_flush_ones_do():
    inside = box_object([0.01, 0.0, 0.02], [0.02, 0.02, 0.02])  # 4 cm into ONE, as two completed parts can be
    scene = BatchedScene([ONE, inside, LEFT, RIGHT], np.array([[1, 1, 0, 0], [0, 0, 1, 1]], bool))
    assert scene.overlapping == ((0, 1),)  # LEFT and RIGHT touch but do not overlap
    sim = PushSimulator(scene, look_at([0, -0.4, 0.45], [0, 0, 0.02]), Intrinsics(60, 60, 39.5, 29.5, 80, 60),
                        engine="native")
    state = sim.initial_state(scene.worlds)
    far = pushes(([0.0, -5.0, 0.0], [1.0, 0.0, 0.0]), ([0.0, -5.0, 0.0], [1.0, 0.0, 0.0]), distance=0.0)
    rest = scene.object_poses(np.asarray(sim.advance(state, far).qpos))
    np.testing.assert_allclose(rest[0, :2, :3], scene.object_poses(np.asarray(state.qpos))[0, :2, :3], atol=2e-3)
    strict = BatchedScene([ONE, inside], np.ones((1, 2), bool), PhysicsConfig(overlap=None))
    assert strict.overlapping == () and strict.mj_model.nexclude == 0


@pytest.mark.slow
def test_native_and_mjx_agree_on_two_boxes():
    """Tolerance: 5 mm on positions after a 4 cm push (the engines' contact models differ in detail)."""
    scene, qpos, qvel, path = _two_box_rollout_inputs()
    out = {name: np.asarray(make_engine(name, scene).rollout(qpos, qvel, path)[0]) for name in ("native", "mjx")}
    pos = {k: scene.object_poses(v)[..., :3] for k, v in out.items()}
    moved = np.linalg.norm(pos["native"] - scene.object_poses(qpos)[..., :3], axis=-1)
    assert moved.max() > 0.015
    np.testing.assert_allclose(pos["mjx"], pos["native"], atol=0.005)


@pytest.mark.slow
def test_mjx_warp_agrees_with_native_and_grows_its_contact_buffers():
    """MuJoCo Warp on Warp's CPU device here (the GPU's kernels are the same code); tolerance as for MJX. A buffer of
    2 contacts a row overflows (two boxes on a table touch at 8 or more points) and grows until nothing is lost."""
    pytest.importorskip("warp")
    from eos_pomdp.models.engines import MjxWarpEngine

    scene, qpos, qvel, path = _two_box_rollout_inputs()
    native = scene.object_poses(make_engine("native", scene).rollout(qpos, qvel, path)[0])[..., :3]
    warp = scene.object_poses(make_engine("mjx-warp", scene).rollout(qpos, qvel, path)[0])[..., :3]
    assert np.linalg.norm(native - scene.object_poses(qpos)[..., :3], axis=-1).max() > 0.015
    np.testing.assert_allclose(warp, native, atol=0.005)
    small = MjxWarpEngine(scene, contacts=2, grow=4)
    grown = scene.object_poses(small.rollout(qpos, qvel, path)[0])[..., :3]
    assert small.contacts > 2
    np.testing.assert_allclose(grown, warp, atol=1e-4)
    with pytest.raises(CapacityError, match="overflowed"):
        MjxWarpEngine(scene, contacts=1, grow=1).rollout(qpos, qvel, path)


@pytest.mark.slow
def test_mjx_warp_splits_a_batch_that_does_not_fit_the_device(monkeypatch):
    """A stand-in for a GPU's memory: calls over more than 16 rows fail to allocate, as MuJoCo Warp's FFI reports
    it; the engine runs the batch in chunks that fit, with the same result, and says so when none fits."""
    pytest.importorskip("warp")
    import jax

    from eos_pomdp.models import engines

    scene, qpos, qvel, path = _two_box_rollout_inputs()
    qpos, qvel, path = (np.concatenate([a] * 10) for a in (qpos, qvel, path))
    whole = make_engine("mjx-warp", scene).rollout(qpos, qvel, path)[0]
    real = engines._mjx_rollout

    def small_device(mx, d0, *rows):
        if len(rows[0]) > 16:
            raise jax.errors.JaxRuntimeError("FFI callback error: RuntimeError: Failed to allocate 5905580032 bytes")
        return real(mx, d0, *rows)

    monkeypatch.setattr(engines, "_mjx_rollout", small_device)
    engine = make_engine("mjx-warp", scene)
    np.testing.assert_allclose(engine.rollout(qpos, qvel, path)[0], whole, atol=1e-5)
    assert engine.max_rows == 10  # 20 rows (a bucket of 32) failed, 2 × 10 (buckets of 16) fit
    monkeypatch.setattr(engines, "_mjx_rollout", lambda *a: small_device(a[0], a[1], *[np.zeros((32, 1))] * 3))
    with pytest.raises(CapacityError, match="failed on"):
        make_engine("mjx-warp", scene).rollout(qpos, qvel, path)


def test_native_row_that_goes_unstable_comes_back_nan():
    scene = BatchedScene([LEFT, RIGHT], np.array([[1, 1]], bool))
    rows = pushes(ALONG_X, ALONG_X)
    path = scene.pusher_path(rows.start, rows.direction, rows.distance, rows.height)
    qpos = scene.world_qpos(np.ones((2, 2), bool))
    qvel = np.zeros((2, scene.mj_model.nv))
    qvel[1, scene.object_qvel[0] + 3] = 1e12  # MuJoCo resets this row ("huge value in QVEL") and goes on
    q, v = make_engine("native", scene).rollout(qpos, qvel, path)
    assert np.isfinite(q[0]).all() and np.isfinite(v[0]).all()
    assert np.isnan(q[1]).all() and np.isnan(v[1]).all()
