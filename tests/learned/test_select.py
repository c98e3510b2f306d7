"""The CLI path: flags -> backends -> the segmentation benchmark / a tracker, with the tiny saved checkpoints."""

import argparse

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("segment_anything")
pytest.importorskip("sam2")

from tiny_models import scene  # noqa: E402

from eos_pomdp.bench.segment import run_bench_segment  # noqa: E402
from eos_pomdp.bench.segment_image import run_segment  # noqa: E402
from eos_pomdp.errors import CheckpointError, ConfigError  # noqa: E402
from eos_pomdp.perception.base import DEFAULT_SEGMENTER  # noqa: E402
from eos_pomdp.eval.datasets import DatasetWriter  # noqa: E402
from eos_pomdp.perception.learned import add_backend_arguments, perception_from_args, tracker_from_args  # noqa: E402
from eos_pomdp.perception.learned.sam2 import Sam2Segmenter  # noqa: E402
from eos_pomdp.tracking.sam2 import Sam2Tracker  # noqa: E402

FAST_FLAGS = ["--device", "cpu", "--points-per-side", "4", "--pred-iou-thresh", "0", "--stability-score-thresh", "0",
              "--max-background-fraction", "1"]  # keep every mask of the untrained models


def parse(argv, tracker=False):
    p = argparse.ArgumentParser()
    add_backend_arguments(p, tracker=tracker)
    return p.parse_args(argv)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("data") / "tiny"
    rgb, depth, K = scene()
    label = np.zeros(depth.shape, np.int32)
    label[35:65, 25:55], label[25:50, 85:115], label[75:100, 100:135] = 1, 2, 3
    with DatasetWriter(root, K) as w:
        w.add(rgb, depth, label)
    return root


def test_bench_segment_with_sam_checkpoint(sam_ckpt, dataset):
    args = parse(["--segmenter", "sam", "--checkpoint", str(sam_ckpt[0]), "--model-config", str(sam_ckpt[1]),
                  *FAST_FLAGS])
    seg, topdown = perception_from_args(args)
    assert seg.config.generator.points_per_side == 4 and topdown == DEFAULT_SEGMENTER
    result = run_bench_segment(dataset, methods=("dense", "uncos"), segmenter=seg, topdown=topdown, progress=False)
    assert result["images"] == 1
    for row in result["methods"].values():
        assert all(0 <= row[k] <= 100 for k in row if k != "seconds_per_image")


def test_segment_command_with_sam2_checkpoint_and_tracker(sam2_ckpt, dataset, tmp_path):
    args = parse(["--segmenter", "sam2", "--checkpoint", str(sam2_ckpt[0]), "--model-config", str(sam2_ckpt[1]),
                  "--tracker", "sam2", *FAST_FLAGS], tracker=True)
    seg, topdown = perception_from_args(args)
    assert isinstance(seg, Sam2Segmenter) and isinstance(tracker_from_args(args), Sam2Tracker)
    summary = run_segment(dataset / "rgb" / "000000.png", dataset / "depth" / "000000.png", dataset / "camera.json",
                          tmp_path, segmenter=seg, topdown=topdown)
    assert all((tmp_path / p).is_file() for p in summary["files"].values())
    assert tracker_from_args(parse([], tracker=True)).name == "flow"


def test_inconsistent_flags():
    with pytest.raises(ConfigError, match="--segmenter sam"):
        perception_from_args(parse(["--points-per-side", "8"]))
    with pytest.raises(ConfigError, match="need --segmenter"):
        perception_from_args(parse(["--segmenter", "embedded", "--checkpoint", "x.pth"]))
    with pytest.raises(CheckpointError, match="x.safetensors"):  # the network's weights from a missing file
        perception_from_args(parse(["--segmenter", "net", "--checkpoint", "x.safetensors"]))
    with pytest.raises(ConfigError, match="--topdown grounded"):
        perception_from_args(parse(["--detector", "gdino"]))


def test_cli_bench_segment_and_segment_with_tiny_checkpoints(sam_ckpt, sam2_ckpt, dataset, tmp_path, capsys):
    """The commands of issue 7's "done when", through the command line itself."""
    from eos_pomdp.cli.main import main

    out = tmp_path / "bench.json"
    assert main(["bench", "segment", "--data", str(dataset), "--methods", "dense,uncos", "--quiet", "--json",
                 str(out), "--segmenter", "sam", "--checkpoint", str(sam_ckpt[0]), "--model-config",
                 str(sam_ckpt[1]), *FAST_FLAGS]) == 0
    assert out.is_file()
    assert main(["segment", "--rgb", str(dataset / "rgb" / "000000.png"), "--depth",
                 str(dataset / "depth" / "000000.png"), "--camera", str(dataset / "camera.json"), "--out",
                 str(tmp_path / "seg"), "--segmenter", "sam2", "--checkpoint", str(sam2_ckpt[0]), "--model-config",
                 str(sam2_ckpt[1]), *FAST_FLAGS]) == 0
    assert (tmp_path / "seg" / "000000_overlay.png").is_file()
    assert main(["segment", "--rgb", str(dataset / "rgb" / "000000.png"), "--depth",
                 str(dataset / "depth" / "000000.png"), "--camera", str(dataset / "camera.json"),
                 "--segmenter", "sam", "--checkpoint", str(tmp_path / "missing.pth")]) == 6  # CheckpointError
    assert "missing.pth" in capsys.readouterr().err.strip().splitlines()[-1]
