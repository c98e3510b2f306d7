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


def test_top_level_help_imports_no_heavy_package():
    """``eos-pomdp --help`` defines no command's arguments, so it imports neither JAX nor MuJoCo nor Open3D."""
    import subprocess
    import sys

    code = ("import sys\nfrom eos_pomdp.cli.main import main\ntry:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('jax', 'mujoco', 'open3d', 'cv2') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and "COMMAND" in done.stdout and done.stdout.strip().endswith("[]")
