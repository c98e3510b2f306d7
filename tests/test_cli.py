import numpy as np
import pytest

from eos_pomdp.cli.main import main
from eos_pomdp.eval import open_dataset, segmentation_metrics


def test_sim_dataset_writes_a_readable_dataset(tmp_path, capsys):
    out = tmp_path / "ds"
    assert main(["sim-dataset", "--scenes", "2", "--seed", "7", "--out", str(out),
                 "--width", "160", "--height", "120", "--quiet"]) == 0
    ds = open_dataset(out)
    assert len(ds) == 2 and ds.layout == "project"
    for frame in ds:
        assert frame.rgb.shape == (120, 160, 3) and frame.label is not None
        assert frame.label.max() >= 1 and frame.spec["tags"] is not None
        assert (frame.depth[frame.label > 0] > 0).mean() > 0.5
        assert segmentation_metrics(frame.label, frame.label).F_n == 1.0
    assert '"scenes": 2' in capsys.readouterr().out


def test_cli_errors_are_one_line(tmp_path, capsys):
    out = tmp_path / "ds"
    args = ["sim-dataset", "--scenes", "1", "--out", str(out), "--width", "160", "--height", "120", "--quiet"]
    assert main(args) == 0
    assert main(args) == 2  # the writer refuses a folder that already holds a dataset
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: DatasetError: ")
    assert np.all(np.isfinite(open_dataset(out)[0].depth))


def test_version_and_module_entry_point():
    import subprocess
    import sys

    import eos_pomdp

    for cmd in ([sys.executable, "-m", "eos_pomdp", "--version"], [sys.executable, "-m", "eos_pomdp.cli", "--version"]):
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        assert done.returncode == 0 and done.stdout.strip() == f"eos-pomdp {eos_pomdp.__version__}"


def test_randomized_sim_dataset_is_a_labelled_dataset_of_one_camera(tmp_path):
    """``sim-dataset --randomized`` writes domain-randomised views in the dataset layout, seeded."""
    runs = []
    for name in ("a", "b"):
        assert main(["sim-dataset", "--randomized", "--scenes", "2", "--seed", "120000", "--width", "96", "--height",
                     "72", "--out", str(tmp_path / name), "--quiet"]) == 0
        runs.append(open_dataset(tmp_path / name))
    a, b = runs
    assert len(a) == 2 and (a.K.width, a.K.height) == (96, 72)
    for fa, fb in zip(a, b):
        assert fa.label.max() >= 1 and (fa.depth > 0).mean() > 0.5
        np.testing.assert_array_equal(fa.rgb, fb.rgb)
        np.testing.assert_array_equal(fa.label, fb.label)


@pytest.mark.slow
def test_train_command_trains_from_shards_and_draws_the_loss(tmp_path, capsys):
    from eos_pomdp.perception.net.weights import load_weights

    shards = tmp_path / "shards"
    assert main(["sim-dataset", "--train", "--scenes", "1", "--seed", "1000000", "--views", "2", "--width", "96",
                 "--height", "72", "--out", str(shards), "--quiet"]) == 0
    out = tmp_path / "net"
    assert main(["train", "segmenter", "--data", str(shards), "--out", str(out), "--steps", "2", "--batch", "1",
                 "--quiet"]) == 0
    _, _, record = load_weights(out / "segnet.safetensors")
    assert record["steps"] == 2 and record["images"] == 2 and (out / "loss.png").stat().st_size > 0


def test_sim_dataset_train_takes_the_correlated_share_of_the_noise_and_the_benchmark_share(monkeypatch, tmp_path):
    import eos_pomdp.bench.sim_dataset as sim_dataset

    seen = []
    monkeypatch.setattr(sim_dataset, "write_training_data",
                        lambda out, scenes, seed, **kw: seen.append(kw["config"]) or {"out": str(out)})
    args = ["sim-dataset", "--train", "--scenes", "1", "--out", str(tmp_path / "d"), "--quiet"]
    assert main(args + ["--correlated-share", "0", "0.5"]) == 0 and main(args) == 0
    assert seen[0].correlated_fraction == (0.0, 0.5) and seen[1].correlated_fraction == (0.8, 1.0)
    assert main(args + ["--correlated-share", "1", "0"]) == 2 and len(seen) == 2  # a reversed range: a typed error
    assert main(args + ["--benchmark-share", "0.3"]) == 0 and (seen[1].p_benchmark, seen[2].p_benchmark) == (0, 0.3)
    assert main(args + ["--benchmark-share", "2"]) == 2 and len(seen) == 3


def test_sim_dataset_takes_the_shares_of_open_containers_and_flat_objects(monkeypatch, tmp_path):
    import eos_pomdp.bench.sim_dataset as sim_dataset

    seen = []
    monkeypatch.setattr(sim_dataset, "write_training_data",
                        lambda out, scenes, seed, **kw: seen.append(kw["config"].scene) or {"out": str(out)})
    monkeypatch.setattr(sim_dataset, "write_randomized_dataset",
                        lambda out, **kw: seen.append(kw["scene"]) or {"out": str(out)})
    args = ["--scenes", "1", "--out", str(tmp_path / "d"), "--quiet"]
    assert main(["sim-dataset", "--train", *args]) == 0 and main(["sim-dataset", "--randomized", *args]) == 0
    assert main(["sim-dataset", "--randomized", "--hollow-share", "0.5", "--flat-share", "0.1", *args]) == 0
    assert [(c.p_hollow, c.p_flat) for c in seen] == [(0.5, 0.08), (0.0, 0.0), (0.5, 0.1)]
    assert main(["sim-dataset", "--train", "--hollow-share", "1.5", *args]) == 2 and len(seen) == 3  # a typed error


def test_top_level_help_imports_no_heavy_package():
    """``eos-pomdp --help`` defines no command's arguments, so it imports neither JAX nor MuJoCo nor Open3D."""
    import subprocess
    import sys

    code = ("import sys\nfrom eos_pomdp.cli.main import main\ntry:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('jax', 'mujoco', 'open3d', 'cv2') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and "COMMAND" in done.stdout and done.stdout.strip().endswith("[]")


@pytest.mark.parametrize("bench, module, function", [
    ("planner", "eos_pomdp.bench.planner", "run_bench_planner"),
    ("tracking", "eos_pomdp.bench.tracking", "run_tracking_bench"),
])
def test_bench_prints_a_table_and_writes_json_with_json(bench, module, function, tmp_path, capsys, monkeypatch):
    import importlib
    import json

    figures = {"engine": "native", "plan_seconds_median": 0.123456, "moved": {"count": 3, "iou_mean": None}}
    monkeypatch.setattr(importlib.import_module(module), function, lambda **kwargs: figures)
    assert main(["bench", bench]) == 0
    table = capsys.readouterr().out
    assert "plan_seconds_median  0.1235" in table and "moved.count" in table and "moved.iou_mean" in table
    out = tmp_path / "r" / "bench.json"
    assert main(["bench", bench, "--json", str(out)]) == 0
    assert json.loads(out.read_text()) == figures and "moved.count" in capsys.readouterr().out


def test_segment_help_names_only_its_own_flags(capsys):
    with pytest.raises(SystemExit):
        main(["segment", "--help"])
    text = capsys.readouterr().out
    assert "--segmenter" in text and "--tracker" not in text


def test_mujoco_warnings_go_to_logging_not_to_a_file_in_the_working_directory(tmp_path, monkeypatch, caplog):
    import mujoco

    import eos_pomdp.sim  # noqa: F401  (installs the handler)

    monkeypatch.chdir(tmp_path)
    model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><body><freejoint/><geom size='.1'/></body>"
                                           "</worldbody></mujoco>")
    data = mujoco.MjData(model)
    data.qpos[:] = np.nan
    with caplog.at_level("WARNING", logger="eos_pomdp.mujoco"):
        mujoco.mj_step(model, data)
    assert any("unstable" in r.getMessage() for r in caplog.records)
    assert list(tmp_path.iterdir()) == []


def test_atomic_writes_replace_whole_files_or_leave_them_as_they_were(tmp_path):
    from eos_pomdp.errors import OutputError
    from eos_pomdp.io import atomic_paths, atomic_write_json, check_output_folder

    a, b = tmp_path / "a.json", tmp_path / "sub" / "b.npz"
    atomic_write_json(a, {"v": 1})
    with pytest.raises(RuntimeError):
        with atomic_paths(a, b) as (ta, tb):
            ta.write_text("half")
            np.savez(tb, x=np.zeros(2))
            raise RuntimeError("stopped")
    assert a.read_text().strip() == '{\n "v": 1\n}' and not b.exists()
    assert sorted(p.name for p in tmp_path.rglob("*") if p.is_file()) == ["a.json"]
    with atomic_paths(a, b) as (ta, tb):
        ta.write_text("new")
        np.savez(tb, x=np.ones(2))
    assert a.read_text() == "new" and np.load(b)["x"].sum() == 2
    (tmp_path / "c.png").mkdir()  # the last rename fails: the first is undone and a.json is put back
    with pytest.raises(OutputError, match="is a folder"):
        with atomic_paths(a, tmp_path / "c.png") as (ta, tc):
            ta.write_text("newer")
            tc.write_bytes(b"png")
    assert a.read_text() == "new" and sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "c.png", "sub"]
    with pytest.raises(OutputError, match="is a file"):
        check_output_folder(a / "deeper", "--out")
    assert check_output_folder(tmp_path / "new" / "folder") and not (tmp_path / "new").exists()


def test_readme_lists_the_exit_code_of_every_error_class():
    import re
    from pathlib import Path

    from eos_pomdp.errors import EXIT_CODES, INTERRUPTED

    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    section = readme.split("## Errors and exit codes", 1)[1].split("\n## ", 1)[0]
    listed = {name: int(code) for name, code in re.findall(r"^\| `(\w+)`.*\| (\d+) \|$", section, re.M)}
    assert listed == {cls.__name__: code for cls, code in EXIT_CODES.items()} | {"KeyboardInterrupt": INTERRUPTED}


def test_bench_embodied_passes_the_task_and_the_lookahead_methods(monkeypatch):
    import eos_pomdp.bench.embodied as embodied

    seen = {}
    monkeypatch.setattr(embodied, "run_bench_embodied", lambda **kwargs: seen.update(kwargs) or {"methods": {}})
    assert main(["bench", "embodied", "--task", "target", "--methods", "eos,eos_h2,eos_task", "--quiet"]) == 0
    assert seen["task"] == "target" and seen["methods"] == ("eos", "eos_h2", "eos_task")
    assert main(["bench", "embodied", "--quiet"]) == 0
    assert seen["task"] is None and seen["methods"] == ("eos", "random", "final_frame")


def test_bench_embodied_takes_update_settings_over_the_observation(monkeypatch):
    """``bench embodied --set FIELD=VALUE`` runs the benchmark on --observation's update config with those fields
    replaced; without --set the benchmark builds the config from --observation itself."""
    import eos_pomdp.bench.embodied as embodied
    from eos_pomdp.posterior import UpdateConfig

    seen = []
    monkeypatch.setattr(embodied, "run_bench_embodied", lambda **kw: seen.append(kw) or {"methods": {}})
    assert main(["bench", "embodied", "--scenes", "1", "--observation", "both", "--set", "rebase=null",
                 "--set", "fresh.gain=2", "--quiet"]) == 0
    assert main(["bench", "embodied", "--scenes", "1", "--quiet"]) == 0
    expected = UpdateConfig.for_observation("both").with_settings({"rebase": None, "fresh.gain": 2})
    assert seen[0]["update"] == expected and seen[0]["update"].rebase is None
    assert seen[1]["update"] is None and seen[1]["observation"] == "rigidity"
    with pytest.raises(SystemExit):  # argparse's usage error, before anything runs
        main(["bench", "embodied", "--scenes", "1", "--set", "nosuchstep=1", "--quiet"])
    assert len(seen) == 2


def test_segment_and_bench_segment_take_the_weighting_of_the_readings(monkeypatch, capsys):
    import eos_pomdp.bench.segment as segment
    import eos_pomdp.bench.segment_image as segment_image

    seen = []
    monkeypatch.setattr(segment, "run_bench_segment", lambda *a, **kw: seen.append(kw["config"]) or {})
    monkeypatch.setattr(segment_image, "run_segment", lambda *a, **kw: seen.append(kw["config"]) or {})
    assert main(["bench", "segment", "--data", "d", "--weighting", "product", "--quiet"]) == 0
    assert main(["bench", "segment", "--data", "d", "--quiet"]) == 0
    assert main(["segment", "--rgb", "a", "--depth", "b", "--camera", "c", "--weighting", "counted"]) == 0
    assert [c.weighting for c in seen] == ["product", "scored", "counted"] and seen[2].raise_on_empty
    with pytest.raises(SystemExit):
        main(["bench", "segment", "--data", "d", "--weighting", "votes"])
    assert "invalid choice" in capsys.readouterr().err
