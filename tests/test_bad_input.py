"""Bad input at the public boundary, table-driven: each case gives its input, the error class it must raise and the
command line's exit code (``eos_pomdp.errors.EXIT_CODES``). On the command line every case must print exactly one
line, ``error: <Class>: <message>``, no traceback, and leave no file behind (partial or whole).

The scene is a 160×120 ray-cast of two boxes on a table (``tests/perception/synth.py``), seen from 0.55 m above it;
the CLI runs in-process with the weight-free embedded segmenter (a few cases run it as a subprocess)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

import eos_pomdp as eos
from eos_pomdp.cli.main import main
from eos_pomdp.errors import (CheckpointError, ConfigError, DepthUnitsError, EmptyDepthError, EmptySceneError,
                              InputError, NoTablePlaneError, OutputError, exit_code)
from eos_pomdp.eval.datasets import DatasetError
from eos_pomdp.validate import prng_key
from perception.synth import render

BOXES = [((-0.1, -0.05, 0.0), (0.0, 0.05, 0.08), (200, 40, 40)),
         ((0.05, -0.05, 0.0), (0.12, 0.04, 0.06), (40, 200, 40))]
EMBEDDED = ["--segmenter", "embedded", "--topdown", "embedded"]


def _write_depth(path: Path, depth_m: np.ndarray) -> Path:
    cv2.imwrite(str(path), np.round(depth_m * 1000).astype(np.uint16))
    return path


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    root = tmp_path_factory.mktemp("scene")
    rgb, depth, _, K = render(BOXES)
    table_rgb, table_depth, _, _ = render([])
    cv2.imwrite(str(root / "rgb.png"), rgb[:, :, ::-1])
    cv2.imwrite(str(root / "table_rgb.png"), table_rgb[:, :, ::-1])
    cv2.imwrite(str(root / "small_rgb.png"), cv2.resize(rgb, (80, 60))[:, :, ::-1])
    _write_depth(root / "depth.png", depth)
    _write_depth(root / "table_depth.png", table_depth)
    _write_depth(root / "zero_depth.png", np.zeros_like(depth))
    _write_depth(root / "random_depth.png", np.random.default_rng(0).uniform(0.3, 2.0, depth.shape))
    cv2.imwrite(str(root / "depth8.png"), np.full(depth.shape, 100, np.uint8))
    (root / "not_an_image.png").write_text("this is text")
    (root / "episodes").mkdir()
    (root / "episodes" / "000.npz").write_bytes(b"PK not a zip")
    K.save(root / "camera.json", depth_scale=0.001)
    for name, text in {"truncated.json": '{"fx": 138.5, "fy": 138.5, "cx": 79', "list.json": "[1, 2, 3]",
                       "bad.safetensors": "garbage"}.items():
        (root / name).write_text(text)
    full = (Path(eos.__file__).parent / "perception" / "net" / "weights")
    weights = next(full.glob("*.safetensors"))
    (root / "truncated.safetensors").write_bytes(weights.read_bytes()[:4096])
    return SimpleNamespace(root=root, rgb=rgb, depth=depth, K=K, table_rgb=table_rgb, table_depth=table_depth)


def _camera(scene, tmp_path, **changes) -> Path:
    d = {**scene.K.to_dict(), "depth_scale": 0.001}
    for k, v in changes.items():
        if v is _DROP:
            d.pop(k)
        else:
            d[k] = v
    path = tmp_path / "camera_case.json"
    path.write_text(json.dumps(d))  # NaN and Infinity as Python's json writes them
    return path


_DROP = object()


def _folder(path: Path) -> Path:
    """``path`` made a folder; returns the folder above it (the command's --out)."""
    path.mkdir(parents=True)
    return path.parent


def _files(folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*") if p.is_file()] if folder.exists() else []


def _segment(scene, tmp_path, *, rgb="rgb.png", depth="depth.png", camera=None, out=None, extra=EMBEDDED):
    root = scene.root
    return ["segment", "--rgb", str(root / rgb), "--depth", str(root / depth),
            "--camera", str(camera or root / "camera.json"), "--out", str(out or tmp_path / "out"), *extra]


# (case, argv builder (scene, tmp_path) -> argv, error class, exit code)
CLI_CASES = [
    ("fx infinite", lambda s, t: _segment(s, t, camera=_camera(s, t, fx=math.inf)), InputError, 2),
    ("fx zero", lambda s, t: _segment(s, t, camera=_camera(s, t, fx=0.0)), InputError, 2),
    ("fx a string", lambda s, t: _segment(s, t, camera=_camera(s, t, fx="abc")), InputError, 2),
    ("fy null", lambda s, t: _segment(s, t, camera=_camera(s, t, fy=None)), InputError, 2),
    ("cx NaN", lambda s, t: _segment(s, t, camera=_camera(s, t, cx=math.nan)), InputError, 2),
    ("cx outside the image", lambda s, t: _segment(s, t, camera=_camera(s, t, cx=500.0)), InputError, 2),
    ("width 160.5", lambda s, t: _segment(s, t, camera=_camera(s, t, width=160.5)), InputError, 2),
    ("camera for another image size", lambda s, t: _segment(s, t, camera=_camera(s, t, width=320, height=240)),
     InputError, 2),
    ("camera without height", lambda s, t: _segment(s, t, camera=_camera(s, t, height=_DROP)), InputError, 2),
    ("camera JSON truncated", lambda s, t: _segment(s, t, camera=s.root / "truncated.json"), InputError, 2),
    ("camera JSON a list", lambda s, t: _segment(s, t, camera=s.root / "list.json"), InputError, 2),
    ("camera JSON missing", lambda s, t: _segment(s, t, camera=t / "nope.json"), InputError, 2),
    ("depth_scale 0", lambda s, t: _segment(s, t, camera=_camera(s, t, depth_scale=0.0)), InputError, 2),
    ("millimetres as metres", lambda s, t: _segment(s, t, camera=_camera(s, t, depth_scale=1.0)), DepthUnitsError, 2),
    ("depth five times too large", lambda s, t: _segment(s, t, camera=_camera(s, t, depth_scale=0.005)),
     DepthUnitsError, 2),
    ("depth ten times too large", lambda s, t: _segment(s, t, camera=_camera(s, t, depth_scale=0.01)),
     DepthUnitsError, 2),
    ("rgb missing", lambda s, t: _segment(s, t, rgb="nope.png"), InputError, 2),
    ("depth missing", lambda s, t: _segment(s, t, depth="nope.png"), InputError, 2),
    ("rgb not an image", lambda s, t: _segment(s, t, rgb="not_an_image.png"), InputError, 2),
    ("depth an 8-bit PNG", lambda s, t: _segment(s, t, depth="depth8.png"), InputError, 2),
    ("rgb smaller than depth", lambda s, t: _segment(s, t, rgb="small_rgb.png"), InputError, 2),
    ("empty depth", lambda s, t: _segment(s, t, depth="zero_depth.png"), EmptyDepthError, 2),
    ("no table (random depth)", lambda s, t: _segment(s, t, depth="random_depth.png"), NoTablePlaneError, 3),
    ("empty scene (table only)", lambda s, t: _segment(s, t, rgb="table_rgb.png", depth="table_depth.png"),
     EmptySceneError, 4),
    ("--out an existing file", lambda s, t: _segment(s, t, out=s.root / "rgb.png"), OutputError, 8),
    ("--out under a file", lambda s, t: _segment(s, t, out=s.root / "rgb.png" / "out"), OutputError, 8),
    ("an output's name is a folder", lambda s, t: _segment(s, t, out=_folder(t / "out" / "rgb_segmentation.json")),
     OutputError, 8),
    ("checkpoint missing", lambda s, t: _segment(s, t, extra=["--segmenter", "net", "--checkpoint",
                                                              str(t / "nope.safetensors")]), CheckpointError, 6),
    ("checkpoint corrupt", lambda s, t: _segment(s, t, extra=["--segmenter", "net", "--checkpoint",
                                                              str(s.root / "bad.safetensors")]), CheckpointError, 6),
    ("checkpoint truncated", lambda s, t: _segment(s, t, extra=["--segmenter", "net", "--checkpoint",
                                                                str(s.root / "truncated.safetensors")]),
     CheckpointError, 6),
    ("sam settings with the embedded segmenter", lambda s, t: _segment(s, t, extra=EMBEDDED + ["--points-per-side",
                                                                                              "8"]), ConfigError, 2),
    ("bench --json a folder", lambda s, t: ["bench", "planner", "--json", str(s.root)], OutputError, 8),
    ("bench --json under a file", lambda s, t: ["bench", "tracking", "--json", str(s.root / "rgb.png" / "r.json")],
     OutputError, 8),
    ("bench compare of malformed JSON", lambda s, t: ["bench", "compare", str(s.root / "truncated.json"),
                                                      str(s.root / "truncated.json")], InputError, 2),
    ("bench compare of a missing file", lambda s, t: ["bench", "compare", str(t / "a.json"), str(t / "b.json")],
     InputError, 2),
    ("bench replay of a corrupt episode", lambda s, t: ["bench", "replay", "--frames", str(s.root / "episodes"),
                                                        "--quiet"], InputError, 2),
    ("bench replay of an empty folder", lambda s, t: ["bench", "replay", "--frames", str(t), "--quiet"],
     InputError, 2),
    ("bench segment of a missing dataset", lambda s, t: ["bench", "segment", "--data", str(t / "nope"), "--quiet",
                                                         *EMBEDDED], DatasetError, 2),
    ("sim-dataset --out an existing file", lambda s, t: ["sim-dataset", "--out", str(s.root / "rgb.png"),
                                                         "--quiet"], OutputError, 8),
]


@pytest.mark.parametrize("case, argv, error, code", CLI_CASES, ids=[c[0] for c in CLI_CASES])
def test_cli_bad_input_is_one_line_with_its_exit_code(case, argv, error, code, scene, tmp_path, capsys):
    before = {p: p.stat().st_mtime_ns for p in _files(scene.root)}
    assert main(argv(scene, tmp_path)) == code
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert "Traceback" not in err and len(lines) == 1, err
    assert lines[0].startswith(f"error: {error.__name__}: "), lines[0]
    assert _files(tmp_path / "out") == []
    assert {p: p.stat().st_mtime_ns for p in _files(scene.root)} == before  # nothing overwritten, nothing left


def test_a_good_frame_runs_and_writes_the_three_files(scene, tmp_path, capsys):
    """The reference for the cases above: the same command with good inputs exits 0."""
    assert main(_segment(scene, tmp_path)) == 0
    assert sorted(p.name for p in _files(tmp_path / "out")) == ["rgb_hypotheses.npz", "rgb_overlay.png",
                                                                 "rgb_segmentation.json"]


@pytest.mark.parametrize("where", ["computation", "writing"])
def test_an_interrupted_run_exits_130_and_leaves_no_file(where, scene, tmp_path, capsys, monkeypatch):
    from eos_pomdp.perception.hypotheses import SegmentationHypotheses
    from eos_pomdp.perception.uncos import UncOS

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    def write_half_then_interrupt(self, path):
        Path(path).write_bytes(b"half a file")
        raise KeyboardInterrupt

    if where == "computation":
        monkeypatch.setattr(UncOS, "hypotheses", interrupt)
    else:
        monkeypatch.setattr(SegmentationHypotheses, "save", write_half_then_interrupt)
    assert main(_segment(scene, tmp_path)) == 130
    err = capsys.readouterr().err
    assert err.strip() == "error: interrupted"
    assert _files(tmp_path / "out") == []


@pytest.mark.parametrize("argv, says", [
    (["segment", "--rgb", "x.png"], "required"),
    (["bench", "embodied", "--scenes", "0", "--quiet"], "argument --scenes: want a whole number >= 1, got 0"),
    (["sim-dataset", "--out", "o", "--width", "0"], "argument --width: want a whole number >= 48, got 0"),
    (["segment", "--rgb", "a", "--depth", "b", "--camera", "c", "--seed", "-1"], "argument --seed"),
    (["bench", "embodied", "--workers", "two"], "want a whole number >= 0, got 'two'"),
])
def test_a_usage_error_exits_2_without_traceback(argv, says, capsys):
    with pytest.raises(SystemExit) as stop:
        main(argv)
    err = capsys.readouterr().err
    assert stop.value.code == 2 and "Traceback" not in err and says in err


def test_the_command_as_a_subprocess_prints_one_line_and_debug_prints_the_traceback(scene, tmp_path):
    argv = _segment(scene, tmp_path, camera=_camera(scene, tmp_path, cx=math.nan))
    for debug in (False, True):
        done = subprocess.run([sys.executable, "-m", "eos_pomdp", *(["--debug"] if debug else []), *argv],
                              capture_output=True, text=True, timeout=120, cwd=tmp_path)
        if debug:
            assert done.returncode == 1 and "Traceback" in done.stderr and "cx must be finite" in done.stderr
        else:
            assert done.returncode == 2 and done.stderr.strip().splitlines() == [
                f"error: InputError: camera JSON {tmp_path / 'camera_case.json'}: cx must be finite, got nan"]
    assert _files(tmp_path / "out") == [] and not (tmp_path / "MUJOCO_LOG.TXT").exists()


# -- the API: (case, call(scene, uncos) -> anything, error class, exit code on the command line) ---------------
def _depth(scene, f):
    return f(scene.depth.copy())


API_CASES = [
    ("rgb float", lambda s, u: u(s.rgb.astype(np.float32), s.depth, s.K), InputError, 2),
    ("rgb with four channels", lambda s, u: u(np.dstack([s.rgb, s.rgb[..., :1]]), s.depth, s.K), InputError, 2),
    ("depth H×W×1", lambda s, u: u(s.rgb, s.depth[..., None], s.K), InputError, 2),
    ("depth of another size", lambda s, u: u(s.rgb, s.depth[:-1], s.K), InputError, 2),
    ("depth uint16 millimetres", lambda s, u: u(s.rgb, (s.depth * 1000).astype(np.uint16), s.K), DepthUnitsError, 2),
    ("depth float millimetres", lambda s, u: u(s.rgb, s.depth * 1000, s.K), DepthUnitsError, 2),
    ("depth five times too large", lambda s, u: u(s.rgb, s.depth * 5, s.K), DepthUnitsError, 2),
    ("depth all NaN", lambda s, u: u(s.rgb, s.depth * np.nan, s.K), EmptyDepthError, 2),
    ("depth negative", lambda s, u: u(s.rgb, -s.depth, s.K), InputError, 2),
    ("depth random (no table)", lambda s, u: u(s.rgb, np.random.default_rng(1).uniform(0.3, 2.0, s.depth.shape)
                                               .astype(np.float32), s.K), NoTablePlaneError, 3),
    ("K a 3×3 matrix", lambda s, u: u(s.rgb, s.depth, s.K.matrix), InputError, 2),
    ("K with fx inf", lambda s, u: u(s.rgb, s.depth, {**s.K.to_dict(), "fx": math.inf}), InputError, 2),
    ("K with a string fx", lambda s, u: u(s.rgb, s.depth, {**s.K.to_dict(), "fx": "138"}), InputError, 2),
    ("K for another size", lambda s, u: u(s.rgb, s.depth, s.K.scaled(80, 60)), InputError, 2),
    ("table only, raise_on_empty", lambda s, u: eos.UncOS(eos.UncOSConfig(raise_on_empty=True), "embedded",
                                                          "embedded")(s.table_rgb, s.table_depth, s.K),
     EmptySceneError, 4),
    ("UncOS config of another type", lambda s, u: eos.UncOS({"work_max_side": 160}), ConfigError, 2),
    ("UncOSConfig out of range", lambda s, u: eos.UncOSConfig(work_max_side=8), ConfigError, 2),
    ("camera file malformed", lambda s, u: eos.Intrinsics.load(s.root / "truncated.json"), InputError, 2),
    ("camera file missing", lambda s, u: eos.Intrinsics.load(s.root / "nope.json"), InputError, 2),
    ("dataset folder missing", lambda s, u: __import__("eos_pomdp.eval", fromlist=["open_dataset"])
     .open_dataset(s.root / "nope"), DatasetError, 2),
    ("dataset with a bad camera", lambda s, u: __import__("eos_pomdp.eval", fromlist=["open_dataset"])
     .open_dataset(s.root, camera=s.root / "list.json"), InputError, 2),
    ("key a string", lambda s, u: prng_key("seed"), InputError, 2),
    ("key a float", lambda s, u: prng_key(1.5), InputError, 2),
    ("key an array of 3", lambda s, u: prng_key(np.zeros(3, np.uint32)), InputError, 2),
]


@pytest.fixture(scope="module")
def uncos():
    return eos.UncOS(segmenter="embedded", topdown="embedded")


@pytest.mark.parametrize("case, call, error, code", API_CASES, ids=[c[0] for c in API_CASES])
def test_api_bad_input_raises_its_typed_error(case, call, error, code, scene, uncos):
    with pytest.raises(error) as raised:
        call(scene, uncos)
    assert exit_code(raised.value) == code and str(raised.value)


def test_an_int_seed_is_taken_as_the_key_it_names():
    import jax

    key = prng_key(3)
    assert jax.numpy.array_equal(jax.random.key_data(key), jax.random.key_data(jax.random.key(3)))
    assert prng_key(key) is key


def test_a_read_only_output_folder_is_found_before_the_work(scene, tmp_path, capsys, monkeypatch):
    """A folder the user may not write in (simulated: the probe file is refused, as for a non-root user on a
    read-only folder) stops the command before it reads or computes anything."""
    import eos_pomdp.io
    from eos_pomdp.perception.uncos import UncOS

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    def never(*args, **kwargs):
        raise AssertionError("the computation started")

    monkeypatch.setattr(eos_pomdp.io.tempfile, "TemporaryFile", refuse)
    monkeypatch.setattr(UncOS, "__call__", never)
    assert main(_segment(scene, tmp_path)) == 8
    assert capsys.readouterr().err.strip() == (f"error: OutputError: --out {tmp_path / 'out'}: cannot write in "
                                               f"{tmp_path} (Permission denied)")
    assert _files(tmp_path) == []


def _spiked(depth, value, dtype=np.float32):
    out = depth.astype(dtype)
    out[::7, ::5] = value
    return out


# Inputs that once reached deep into a library or gave an answer where they should not (case, call, error)
MORE_API_CASES = [
    ("depth spikes of 1e30 m", lambda s, u: u(s.rgb, _spiked(s.depth, 1e30), s.K), InputError),
    ("float64 depth spikes of 1e300 m", lambda s, u: u(s.rgb, _spiked(s.depth, 1e300, np.float64), s.K), InputError),
    ("focal length of 1e-6 pixels", lambda s, u: u(s.rgb, s.depth, {**s.K.to_dict(), "fx": 1e-6, "fy": 1e-6}),
     InputError),
    ("focal length of 1e12 pixels", lambda s, u: u(s.rgb, s.depth, {**s.K.to_dict(), "fx": 1e12}), InputError),
    ("seed -1", lambda s, u: u(s.rgb, s.depth, s.K, seed=-1), InputError),
    ("seed 1.5", lambda s, u: u(s.rgb, s.depth, s.K, seed=1.5), InputError),
    ("EOS seed a string", lambda s, u: eos.EOS(seed="a"), InputError),
    ("belief_from of None", lambda s, u: eos.belief_from(None, s.rgb, s.depth, s.K), InputError),
    ("most_likely of None", lambda s, u: eos.most_likely(None), InputError),
    ("object_confidence of a segmentation", lambda s, u: eos.object_confidence(s.segmentation), InputError),
    ("plan of None", lambda s, u: eos.plan(None, 0), InputError),
    ("plan with depth H×W×1", lambda s, u: eos.plan(s.belief, 0, depth=s.depth[..., None]), InputError),
    ("plan with depth in millimetres", lambda s, u: eos.plan(s.belief, 0, depth=s.depth * 1000), DepthUnitsError),
    ("plan with depth of another size", lambda s, u: eos.plan(s.belief, 0, depth=s.depth[:-1]), InputError),
    ("update with a push as a dict", lambda s, u: eos.update(s.belief, s.push.to_dict(), s.rgb, s.depth),
     InputError),
    ("update with a frame of a wall", lambda s, u: eos.update(s.belief, s.push, s.rgb, np.full_like(s.depth, 0.8)),
     InputError),
    ("push distance a string", lambda s, u: eos.Push([0, 0, 0], [1, 0, 0], "x", 0.02), InputError),
    ("push height NaN", lambda s, u: eos.Push([0, 0, 0], [1, 0, 0], 0.1, math.nan), InputError),
    ("push height below the table", lambda s, u: eos.Push([0, 0, 0], [1, 0, 0], 0.1, -5.0), InputError),
    ("extrinsics in millimetres", lambda s, u: eos.Extrinsics([[1, 0, 0, 1157], [0, 1, 0, 0], [0, 0, 1, 697],
                                                               [0, 0, 0, 1]]), InputError),
    ("extrinsics of booleans", lambda s, u: eos.Extrinsics(np.eye(4, dtype=bool)), InputError),
    ("dataset path None", lambda s, u: eos.eval.open_dataset(None), DatasetError),
    ("dataset limit 1.5", lambda s, u: eos.eval.open_dataset(s.dataset, limit=1.5), DatasetError),
    ("most_likely of a batch", lambda s, u: eos.most_likely(eos.stack_beliefs([s.belief, s.belief])), InputError),
    ("unstack_beliefs of None", lambda s, u: eos.unstack_beliefs(None), InputError),
    ("plan with a dict for its config", lambda s, u: eos.plan(s.belief, 0, {"horizon": 2}), InputError),
    ("plan with a tuple for its task", lambda s, u: eos.plan(s.belief, 0, task=(3, 4)), InputError),
    ("EOS with planner None", lambda s, u: eos.EOS(planner=None), InputError),
    ("PlannerConfig actions a string", lambda s, u: eos.PlannerConfig(actions="8"), ConfigError),
    ("PlannerConfig actions 1.5", lambda s, u: eos.PlannerConfig(actions=1.5), ConfigError),
    ("PlannerConfig rollout None", lambda s, u: eos.PlannerConfig(rollout=None), ConfigError),
    ("PlannerConfig min_motion NaN", lambda s, u: eos.PlannerConfig(min_motion=math.nan), ConfigError),
    ("save_belief of a string", lambda s, u: eos.save_belief(s.root / "b.npz", "abc"), InputError),
    ("load_belief of None", lambda s, u: eos.load_belief(None), InputError),
    ("a belief file whose masks are of another size", lambda s, u: eos.load_belief(
        _edited_belief(s, masks=lambda m: m[:, :10, :10])), InputError),
    ("a belief file with a NaN log weight", lambda s, u: eos.load_belief(
        _edited_belief(s, hyp_valid=lambda v: np.ones_like(v), log_weight=lambda w: w * np.nan)), InputError),
    ("a belief file with a float object_valid", lambda s, u: eos.load_belief(
        _edited_belief(s, object_valid=lambda v: v.astype(np.float32))), InputError),
    ("a segmentation file truncated", lambda s, u: eos.SegmentationHypotheses.load(_truncated_segmentation(s)),
     InputError),
    ("an update setting that is no number", lambda s, u: __import__("eos_pomdp.posterior", fromlist=["x"])
     .UpdateConfig().with_settings(
        {"coherence.rigid_gain": "abc"}), ConfigError),
    ("training with a NaN learning rate", lambda s, u: __import__("eos_pomdp.perception.net.train", fromlist=["x"])
     .TrainConfig(lr=math.nan), ConfigError),
]


def _edited_belief(scene, **edits) -> Path:
    """The scene's belief saved, with each of ``edits``' fields changed by its function, as another file."""
    path = scene.root / "belief.npz"
    eos.save_belief(path, scene.belief)
    arrays = dict(np.load(path))
    for name, edit in edits.items():
        arrays[name] = edit(arrays[name])
    edited = scene.root / f"belief_{'_'.join(edits)}.npz"
    np.savez(edited, **arrays)
    return edited


def _truncated_segmentation(scene) -> Path:
    path = scene.root / "segmentation.npz"
    scene.segmentation.save(path)
    cut = scene.root / "segmentation_cut.npz"
    cut.write_bytes(path.read_bytes()[:300])
    return cut


@pytest.fixture(scope="module")
def looked(scene, uncos):
    """The scene with UncOS's result, the belief built from it and a push on the table."""
    segmentation = uncos(scene.rgb, scene.depth, scene.K)
    belief = eos.belief_from(segmentation, scene.rgb, scene.depth, scene.K)
    dataset = scene.root / "dataset"
    writer = eos.eval.DatasetWriter(dataset, scene.K)
    with writer:
        writer.add(scene.rgb, scene.depth, render(BOXES)[2], None)
    return SimpleNamespace(**vars(scene), segmentation=segmentation, belief=belief, dataset=dataset,
                           push=eos.Push([0.0, -0.15, 0.0], [0.0, 1.0, 0.0], 0.05, 0.02))


@pytest.mark.parametrize("case, call, error", MORE_API_CASES, ids=[c[0] for c in MORE_API_CASES])
def test_more_bad_input_raises_its_typed_error(case, call, error, looked, uncos):
    with pytest.raises(error) as raised:
        call(looked, uncos)
    assert str(raised.value)


def _results_file(folder: Path, *lines: str) -> Path:
    path = folder / "r.jsonl"
    path.write_text("".join(line + "\n" for line in lines))
    return path


RUN_LINE = json.dumps({"run": {"benchmark": "embodied", "scenes": 1, "seed": 0, "steps": 1, "methods": ["eos"]}})

# Result files and options that once crashed or passed for a result (case, argv builder (tmp_path), error class)
RESULT_CASES = [
    ("merge of a file whose first line is a number", lambda t: ["bench", "merge", str(_results_file(t, "5"))],
     InputError),
    ("merge of a row without its scene", lambda t: ["bench", "merge", str(_results_file(t, RUN_LINE, '{"foo": 1}'))],
     InputError),
    ("merge of a row without its methods", lambda t: ["bench", "merge", str(_results_file(t, RUN_LINE,
                                                                                          '{"scene": 0}'))],
     InputError),
    ("merge of a run line alone", lambda t: ["bench", "merge", str(_results_file(t, RUN_LINE))], InputError),
    ("merge of a missing file", lambda t: ["bench", "merge", str(t / "nope.jsonl")], InputError),
    ("fit calibration of a missing file", lambda t: ["fit", "calibration", "--runs", str(t / "nope.jsonl"), "--out",
                                                     str(t / "o.json")], InputError),
    ("compare of a list", lambda t: ["bench", "compare", str(_json(t / "a.json", [1, 2])),
                                     str(_json(t / "b.json", {"x": 1}))], InputError),
    ("compare with a NaN tolerance", lambda t: ["bench", "compare", str(_json(t / "a.json", {"x": 1})),
                                                str(_json(t / "b.json", {"x": 1})), "--tolerance", "nan"],
     ConfigError),
    ("an update setting that is no number", lambda t: ["bench", "replay", "--frames", str(t),
                                                       "--set", "coherence.rigid_gain=abc"], ConfigError),
    ("a cluster address that answers nothing", lambda t: ["bench", "embodied", "--scenes", "1", "--quiet",
                                                          "--address", "127.0.0.1:1"], ConfigError),
    ("training on a folder without shards", lambda t: ["train", "segmenter", "--data", str(t), "--out",
                                                       str(t / "out"), "--steps", "1", "--quiet"], InputError),
]


def _json(path: Path, value) -> Path:
    path.write_text(json.dumps(value))
    return path


@pytest.mark.parametrize("case, argv, error", RESULT_CASES, ids=[c[0] for c in RESULT_CASES])
def test_result_files_and_options_get_their_typed_error(case, argv, error, tmp_path, capsys):
    assert main(argv(tmp_path)) == exit_code(error("x"))
    err = capsys.readouterr().err
    assert err.startswith(f"error: {error.__name__}: ") and "Traceback" not in err, err
    assert not (tmp_path / "out").exists()


def test_compare_of_files_with_nothing_in_common_is_not_identical(tmp_path):
    from eos_pomdp.bench.compare import compare

    assert not compare(_json(tmp_path / "a.json", {"x": 1}), _json(tmp_path / "b.json", {"y": 1})).identical
    assert compare(_json(tmp_path / "c.json", {"x": 1}), _json(tmp_path / "d.json", {"x": 1})).identical


@pytest.mark.parametrize("argv", [["bench", "embodied", "--methods", ""], ["bench", "belief", "--image", "100000x100"]])
def test_an_empty_method_list_and_a_huge_image_are_usage_errors(argv, capsys):
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 2 and "Traceback" not in capsys.readouterr().err
