import json

import numpy as np
import pytest

from eos_pomdp.camera import Intrinsics, as_intrinsics, backproject, pixel_grid_points, project, validate_rgbd
from eos_pomdp.errors import DepthUnitsError, EmptyDepthError, InputError
from eos_pomdp.validate import MAX_TABLE_DISTANCE_M, table_distance

K = Intrinsics(100.0, 100.0, 79.5, 59.5, 160, 120)


def frame(depth_value=0.7):
    return np.zeros((120, 160, 3), np.uint8), np.full((120, 160), depth_value, np.float32)


def test_backproject_then_project_returns_the_pixels():
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.4, 1.2, size=(120, 160)).astype(np.float32)
    depth[::7, ::5] = 0
    pts = backproject(depth, K)
    v, u = np.nonzero(depth > 0)
    np.testing.assert_allclose(project(pts, K), np.stack([u, v], 1), atol=1e-9)
    grid = pixel_grid_points(depth, K)
    np.testing.assert_allclose(grid[v, u], pts)


def test_validate_accepts_metres_and_reads_nan_as_missing():
    rgb, depth = frame()
    depth[0, :5] = np.nan
    depth[1, :5] = np.inf
    _, d, k = validate_rgbd(rgb, depth, K)
    assert d.dtype == np.float32 and (d[:2, :5] == 0).all() and k is K


@pytest.mark.parametrize(
    "mutate, error",
    [
        (lambda rgb, d: (rgb[..., :2], d), InputError),
        (lambda rgb, d: (rgb.astype(np.float32), d), InputError),
        (lambda rgb, d: (rgb, d[:-1]), InputError),
        (lambda rgb, d: (rgb, (d * 1000).astype(np.uint16)), DepthUnitsError),
        (lambda rgb, d: (rgb, d * 1000), DepthUnitsError),
        (lambda rgb, d: (rgb, d * 0), EmptyDepthError),
        (lambda rgb, d: (rgb, d * np.nan), EmptyDepthError),
        (lambda rgb, d: (rgb, -d), InputError),
    ],
)
def test_validate_rejects_bad_input(mutate, error):
    rgb, depth = mutate(*frame())
    with pytest.raises(error):
        validate_rgbd(rgb, depth, K)


def test_intrinsics_forms_and_round_trip(tmp_path):
    assert as_intrinsics((100, 100, 79.5, 59.5, 160, 120)) == K
    assert as_intrinsics(K.to_dict()) == K
    K.save(tmp_path / "camera.json", depth_scale=0.001)
    loaded, scale = Intrinsics.load(tmp_path / "camera.json")
    assert loaded == K and scale == 0.001
    with pytest.raises(InputError):
        as_intrinsics(np.eye(3))
    with pytest.raises(InputError):
        validate_rgbd(*frame(), K.scaled(80, 60))
    half = K.scaled(80, 60)
    assert half.width == 80 and half.fx == 50.0
    # A 2×2 block of the full image is one pixel of the half image: full pixels 0 and 1 -> half pixel 0.
    rng = np.random.default_rng(1)
    pts = np.c_[rng.uniform(-0.2, 0.2, (50, 2)), rng.uniform(0.5, 1.0, 50)]
    np.testing.assert_allclose(project(pts, half), (project(pts, K) + 0.5) / 2 - 0.5, atol=1e-9)


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"fx": float("inf")}, "fx must be finite"),
        ({"fy": -1.0}, "fy must be > 0"),
        ({"cx": float("nan")}, "cx must be finite"),
        ({"cy": 120.0}, "cy = 120.0 lies outside"),
        ({"fx": "100"}, "fx must be a number, got str"),
        ({"width": True}, "width must be a number, got bool"),
        ({"height": 0}, "height must be >= 1"),
    ],
)
def test_intrinsics_validate_themselves(changes, message):
    with pytest.raises(InputError, match=message):
        Intrinsics(**{**K.to_dict(), **changes})


def test_intrinsics_store_plain_numbers_and_accept_integral_floats():
    k = Intrinsics(np.float32(100), np.int64(100), 79.5, 59.5, 160.0, np.int32(120))
    assert k == K and type(k.fx) is float and type(k.width) is int and type(k.height) is int


def test_camera_json_errors_name_the_file_and_the_problem(tmp_path):
    path = tmp_path / "camera.json"
    for text, message in (('{"fx": 1', "not valid JSON"), ("[]", "must be a JSON object"),
                          (json.dumps({**K.to_dict(), "depth_scale": "0.001"}), "depth_scale must be a number"),
                          (json.dumps({"fx": 100}), "missing fy, cx, cy, width, height")):
        path.write_text(text)
        with pytest.raises(InputError, match=message) as raised:
            Intrinsics.load(path)
        assert str(path) in str(raised.value)
    with pytest.raises(InputError, match="no such file"):
        Intrinsics.load(tmp_path / "nope.json")


def test_the_table_distance_names_the_likely_unit():
    assert table_distance(0.7) == 0.7
    for metres, unit in ((700.0, "millimetres"), (70.0, "centimetres"), (3.5, "wrong depth scale")):
        with pytest.raises(DepthUnitsError, match=unit):
            table_distance(metres)
    assert table_distance(MAX_TABLE_DISTANCE_M) == MAX_TABLE_DISTANCE_M
