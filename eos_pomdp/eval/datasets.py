"""RGB-D dataset folders: this project's scene sets (writer and reader), OCID, and plain colour/depth folders.

Every reader yields :class:`Frame` objects in the project's conventions (DESIGN.md): ``rgb`` H×W×3 uint8,
``depth`` H×W float32 metres with 0 = missing, ``K`` an :class:`~eos_pomdp.camera.Intrinsics`, and ``label`` an
H×W int32 instance-id image (0 = background, objects 1..n) or ``None`` where the dataset has no ground truth.

Layouts that :func:`open_dataset` recognises:

``project`` (written by :class:`DatasetWriter`; recognised by ``rgb/NNNNNN.png``)::

    DIR/camera.json            fx, fy, cx, cy, width, height, depth_scale (metres per depth unit)
    DIR/scenes.json            optional: a list of scene-spec dicts (or null), one per frame, in frame order
    DIR/rgb/NNNNNN.png         8-bit RGB
    DIR/depth/NNNNNN.png       16-bit depth in depth units (millimetres), 0 = missing
    DIR/label/NNNNNN.png       optional: 16-bit instance ids, 0 = background

``ocid`` (the OCID dataset, Suchi et al. 2019, as distributed: ``ARID10``/``ARID20``/``YCB10`` trees)::

    .../<floor|table>/<top|bottom>/[...]/seqNN/{rgb,depth,label,pcd}/result_<time>.{png,pcd}

  Depth PNGs are 16-bit millimetres. Label ids 0 and 1 are background, and so is 2 in every sequence whose path has
  a folder named exactly ``table`` (there id 2 is the table top); the remaining ids become 1..n in increasing order.
  OCID ships no camera file. The intrinsics come, in this order of preference, from ``camera=`` (a camera JSON or an
  :class:`Intrinsics`), from a least-squares fit of ``u = fx·x/z + cx``, ``v = fy·y/z + cy`` to the first organised
  point cloud under ``pcd/`` (the clouds were made by the sensor driver from the same depth, so this recovers its
  calibration), or else :data:`OCID_DEFAULT_INTRINSICS`. :attr:`Dataset.camera_source` says which was used.

``plain`` (e.g. ``../shared/data/real_rgbd``)::

    DIR/camera.json            as above (or pass ``camera=``)
    DIR/NNNNNN-color.png       8-bit RGB
    DIR/NNNNNN-depth.png       16-bit depth in depth units; no labels

PNG files are read and written with OpenCV, which keeps 16 bits.
"""

from __future__ import annotations

import dataclasses
import json
import re
import warnings
from pathlib import Path

import cv2
import numpy as np

from eos_pomdp.camera import Intrinsics, as_intrinsics, validate_rgbd
from eos_pomdp.errors import InputError, OutputError
from eos_pomdp.io import atomic_path, atomic_write_text
from eos_pomdp.validate import read_json

LAYOUTS = ("project", "ocid", "plain")
"""Names of the layouts :func:`open_dataset` recognises (see the module docstring)."""

MM_PER_M = 1000.0
MAX_DEPTH_UNITS = np.iinfo(np.uint16).max

OCID_DEFAULT_INTRINSICS = Intrinsics(fx=525.0, fy=525.0, cx=319.5, cy=239.5, width=640, height=480)
"""The PrimeSense/Kinect VGA defaults of the ROS OpenNI driver (OCID was recorded with such a sensor). Used only when
no camera is given and no point cloud can be fitted; a fit to OCID's own clouds is preferred."""

_INTRINSICS_FIT_MAX_RMS_PX = 0.5  # a sensor-made organised cloud reprojects to its pixel grid within a fraction of a px
_INTRINSICS_FIT_MIN_POINTS = 100
_FRAME_NAME = re.compile(r"^\d{6}$")


class DatasetError(InputError):
    """A dataset folder is missing, of no known layout, or holds files that break its layout's rules."""


@dataclasses.dataclass(frozen=True)
class Frame:
    """One RGB-D image with its camera and (if the dataset has one) ground truth.

    ``name``: the frame's id within its dataset (``"000003"``, or for OCID a path such as
    ``"ARID20/table/top/seq01/result_…"``);
    ``rgb`` H×W×3 uint8; ``depth`` H×W float32 metres, 0 = missing; ``K`` intrinsics of this image;
    ``label`` H×W int32 instance ids (0 = background, objects 1..n) or None; ``spec`` the scene specification dict
    from ``scenes.json`` (project layout) or None.
    """

    name: str
    rgb: np.ndarray
    depth: np.ndarray
    K: Intrinsics
    label: np.ndarray | None
    spec: dict | None = None


@dataclasses.dataclass(frozen=True)
class _Entry:
    name: str
    rgb: Path
    depth: Path
    label: Path | None
    background_ids: tuple[int, ...]  # ids read as background; with more than (0,), the others are renumbered 1..n
    spec: dict | None


@dataclasses.dataclass(frozen=True)
class Dataset:
    """A sorted, read-only list of frames on disk; frames are loaded on access.

    ``root``: the folder; ``layout``: one of :data:`LAYOUTS`; ``K``: intrinsics of every frame;
    ``depth_scale``: metres per stored depth unit; ``camera_source``: where ``K`` came from.
    ``len(ds)``, ``ds[i]`` (a :class:`Frame`), ``iter(ds)`` in sorted-name order, ``ds.names``.
    """

    root: Path
    layout: str
    K: Intrinsics
    depth_scale: float
    camera_source: str
    entries: tuple[_Entry, ...]

    def __len__(self) -> int:
        return len(self.entries)

    def __iter__(self):
        return (self[i] for i in range(len(self)))

    def __getitem__(self, i: int) -> Frame:
        return self._load(self.entries[i])

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(e.name for e in self.entries)

    def check(self, *, labels: bool = False) -> "Dataset":
        """Raise :class:`DatasetError` for a frame whose files cannot be opened or whose images differ in size from
        one another or from the camera (``labels``: also for a frame without a label), reading only the image
        files' headers, so that a run finds a broken frame before it starts rather than when it comes to it."""
        from PIL import Image, UnidentifiedImageError

        for e in self.entries:
            if labels and e.label is None:
                raise DatasetError(f"frame {e.name} has no ground-truth label; the benchmark needs one")
            for what, path in (("colour image", e.rgb), ("depth", e.depth), ("label", e.label)):
                if path is None:
                    continue
                try:
                    with Image.open(path) as image:
                        size = image.size
                except (OSError, UnidentifiedImageError) as err:
                    raise DatasetError(f"frame {e.name}: cannot read its {what} {path} ({err})") from None
                if size != (self.K.width, self.K.height):
                    raise DatasetError(f"frame {e.name}: its {what} {path} is {size[0]}x{size[1]} but the camera "
                                       f"({self.camera_source}) is {self.K.width}x{self.K.height}")
        return self

    def _load(self, e: _Entry) -> Frame:
        rgb = cv2.imread(str(e.rgb), cv2.IMREAD_COLOR)
        if rgb is None:
            raise DatasetError(f"cannot read the colour image {e.rgb}")
        rgb = np.ascontiguousarray(rgb[:, :, ::-1])  # OpenCV reads BGR
        raw = _read_png(e.depth, "depth")
        if raw.dtype != np.uint16:
            raise DatasetError(f"{e.depth}: depth must be a 16-bit PNG, got {raw.dtype} with {raw.ndim} dimensions")
        depth = raw.astype(np.float32) * np.float32(self.depth_scale)
        label = None if e.label is None else _read_label(e.label, e.background_ids)
        for what, img in (("depth", depth), ("label", label)):
            if img is not None and img.shape != rgb.shape[:2]:
                raise DatasetError(f"frame {e.name}: {what} is {img.shape[::-1]} but rgb is {rgb.shape[1::-1]}")
        if (self.K.height, self.K.width) != rgb.shape[:2]:
            raise DatasetError(
                f"frame {e.name} is {rgb.shape[1]}x{rgb.shape[0]} but the camera ({self.camera_source}) is "
                f"{self.K.width}x{self.K.height}"
            )
        return Frame(e.name, rgb, depth, self.K, label, e.spec)


def open_dataset(path: str | Path, camera=None, *, limit: int | None = None) -> Dataset:
    """Open a dataset folder, detecting its layout (project, then plain, then OCID; see the module docstring).

    Args:
      path: the dataset folder (for OCID: the ``OCID-dataset`` folder or any folder below it, down to one sequence).
      camera: optional camera override: a camera JSON path (with ``depth_scale``, default 0.001), or an
        :class:`Intrinsics` / dict / (fx, fy, cx, cy, width, height) for millimetre depth.
      limit: keep only the first ``limit`` frames in sorted order.

    Raises:
      DatasetError: the folder does not exist, matches no layout (the message lists them), lacks a camera,
        or has inconsistent contents.
    """
    if not isinstance(path, (str, Path)):
        raise DatasetError(f"the dataset folder must be a path, got {type(path).__name__}")
    root = Path(path)
    if not root.is_dir():
        raise DatasetError(f"dataset folder {root} does not exist or is not a folder")
    if limit is not None and (isinstance(limit, (bool, np.bool_)) or not isinstance(limit, (int, np.integer))
                              or limit < 0):
        raise DatasetError(f"limit must be a whole number >= 0 or None, got {limit!r}")
    override = _camera_override(camera)
    if (root / "rgb").is_dir() and any(_FRAME_NAME.match(p.stem) for p in (root / "rgb").glob("*.png")):
        ds = _open_project(root, override)
    elif any(root.glob("*-color.png")):
        ds = _open_plain(root, override)
    elif sequences := _ocid_sequences(root):
        ds = _open_ocid(root, sequences, override)
    else:
        raise DatasetError(
            f"{root} matches no known dataset layout; expected one of: "
            "project (camera.json, rgb/NNNNNN.png, depth/NNNNNN.png, label/NNNNNN.png), "
            "plain (camera.json, NNNNNN-color.png, NNNNNN-depth.png), "
            "ocid (sequence folders .../seqNN with rgb/, depth/, label/)"
        )
    return dataclasses.replace(ds, entries=ds.entries[:limit])


class DatasetWriter:
    """Write frames in the ``project`` layout; a context manager (``close`` writes ``scenes.json``).

    ``DatasetWriter(out_dir, K)`` creates ``out_dir`` (it must not already hold a dataset) and writes
    ``camera.json`` at once; ``add(rgb, depth_m, label, spec)`` writes one frame and returns its name.
    Depth is stored in millimetres: ``round(depth_m · 1000)`` clipped to 0..65535, so 0 (missing) stays 0 and the
    round trip is exact to 0.5 mm; NaN/inf count as missing (the convention of :func:`validate_rgbd`).
    """

    def __init__(self, out_dir: str | Path, K):
        self.root = Path(out_dir)
        self.K = as_intrinsics(K)
        if (self.root / "camera.json").exists() or any((self.root / "rgb").glob("*.png")):
            raise DatasetError(f"{self.root} already holds a dataset; write to a new folder")
        for sub in ("rgb", "depth", "label"):
            (self.root / sub).mkdir(parents=True, exist_ok=True)
        self.K.save(self.root / "camera.json", depth_scale=1.0 / MM_PER_M)
        self._specs: list[str] = []
        self._closed = False

    def __enter__(self) -> "DatasetWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __len__(self) -> int:
        return len(self._specs)

    def add(self, rgb: np.ndarray, depth_m: np.ndarray, label: np.ndarray | None, spec: dict | None = None) -> str:
        """Write one frame: ``rgb`` H×W×3 uint8, ``depth_m`` H×W float metres (0 = missing), ``label`` H×W
        integer instance ids in 0..65535 (0 = background) or None, ``spec`` a JSON-serialisable dict or None.

        Raises InputError (or its subclasses from :func:`validate_rgbd`) for bad arrays and a spec JSON cannot hold.
        """
        if self._closed:
            raise DatasetError(f"DatasetWriter for {self.root} is closed")
        rgb, depth_m, _ = validate_rgbd(rgb, np.asarray(depth_m, dtype=np.float32), self.K)
        if label is not None:
            label = np.asarray(label)
            if label.shape != depth_m.shape or not np.issubdtype(label.dtype, np.integer):
                raise InputError(
                    f"label must be an H×W integer image of shape {depth_m.shape}, got {label.shape} {label.dtype}"
                )
            if label.size and (label.min() < 0 or label.max() > MAX_DEPTH_UNITS):
                raise InputError(
                    f"label ids must lie in 0..65535 to fit a 16-bit PNG, got {label.min()}..{label.max()}"
                )
        if spec is not None and not isinstance(spec, dict):
            raise InputError(f"spec must be a dict or None, got {type(spec).__name__}")
        try:
            spec_json = json.dumps(spec, default=_json_default)
        except (TypeError, ValueError) as e:
            raise InputError(f"scene spec is not JSON-serialisable: {e}") from None

        name = f"{len(self._specs):06d}"
        depth_mm = np.clip(np.rint(depth_m.astype(np.float64) * MM_PER_M), 0, MAX_DEPTH_UNITS).astype(np.uint16)
        _write_png(self.root / "rgb" / f"{name}.png", rgb[:, :, ::-1])
        _write_png(self.root / "depth" / f"{name}.png", depth_mm)
        if label is not None:
            _write_png(self.root / "label" / f"{name}.png", label.astype(np.uint16))
        self._specs.append(spec_json)
        return name

    def close(self) -> None:
        """Write ``scenes.json`` (one spec or null per frame). Idempotent."""
        if not self._closed:
            atomic_write_text(self.root / "scenes.json", "[\n" + ",\n".join(self._specs) + "\n]\n")
            self._closed = True


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"object of type {type(obj).__name__} is not JSON-serialisable")


def _write_png(path: Path, img: np.ndarray) -> None:
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), img):
            raise OutputError(f"could not write {path}")


def _read_png(path: Path, what: str) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise DatasetError(f"cannot read the {what} image {path}")
    return img


def _read_label(path: Path, background_ids: tuple[int, ...]) -> np.ndarray:
    raw = _read_png(path, "label")
    if raw.ndim != 2 or not np.issubdtype(raw.dtype, np.integer):
        raise DatasetError(f"{path}: a label image must be single-channel integer, got {raw.dtype} {raw.shape}")
    label = raw.astype(np.int32)
    if background_ids == (0,):
        return label
    ids = np.unique(label)
    objects = ids[~np.isin(ids, background_ids)]
    lookup = np.zeros(int(ids[-1]) + 1, np.int32)
    lookup[objects] = np.arange(1, objects.size + 1, dtype=np.int32)
    return lookup[label]


def _camera_override(camera) -> tuple[Intrinsics, float, str] | None:
    if camera is None:
        return None
    if isinstance(camera, (str, Path)):
        if not Path(camera).is_file():
            raise DatasetError(f"camera file {camera} does not exist")
        K, scale = Intrinsics.load(camera)
        return K, scale, f"camera file {camera}"
    return as_intrinsics(camera), 1.0 / MM_PER_M, "camera argument"


def _camera_of(root: Path, override) -> tuple[Intrinsics, float, str]:
    if override is not None:
        return override
    path = root / "camera.json"
    if not path.is_file():
        raise DatasetError(f"{root} has no camera.json; pass camera=<camera JSON or Intrinsics>")
    K, scale = Intrinsics.load(path)
    return K, scale, str(path)


def _open_project(root: Path, override) -> Dataset:
    K, scale, source = _camera_of(root, override)
    names = sorted(p.stem for p in (root / "rgb").glob("*.png"))
    if bad := [n for n in names if not _FRAME_NAME.match(n)]:
        raise DatasetError(f"{root / 'rgb'}: frame files must be named NNNNNN.png, found {bad[:3]}")
    specs: list = [None] * len(names)
    if (root / "scenes.json").is_file():
        specs = read_json(root / "scenes.json", "scene specifications")
        if not isinstance(specs, list) or len(specs) != len(names):
            got = f"{len(specs)}" if isinstance(specs, list) else f"a {type(specs).__name__}"
            raise DatasetError(f"{root / 'scenes.json'} must list one spec per frame ({len(names)}), got {got}")
    entries = []
    for name, spec in zip(names, specs):
        depth = root / "depth" / f"{name}.png"
        if not depth.is_file():
            raise DatasetError(f"frame {name} has rgb but no depth file {depth}")
        label = root / "label" / f"{name}.png"
        label = label if label.is_file() else None
        entries.append(_Entry(name, root / "rgb" / f"{name}.png", depth, label, (0,), spec))
    return Dataset(root, "project", K, scale, source, tuple(entries))


def _open_plain(root: Path, override) -> Dataset:
    K, scale, source = _camera_of(root, override)
    entries = []
    for color in sorted(root.glob("*-color.png")):
        stem = color.name[: -len("-color.png")]
        depth = root / f"{stem}-depth.png"
        if not depth.is_file():
            raise DatasetError(f"{color} has no depth image {depth.name}")
        entries.append(_Entry(stem, color, depth, None, (0,), None))
    return Dataset(root, "plain", K, scale, source, tuple(entries))


def _ocid_sequences(root: Path) -> list[Path]:
    candidates = [root, *(p.parent for p in root.rglob("rgb"))]
    return sorted({s for s in candidates if all((s / d).is_dir() for d in ("rgb", "depth", "label"))})


def _open_ocid(root: Path, sequences: list[Path], override) -> Dataset:
    entries = []
    for seq in sequences:
        # OCID's rule (UOIS, UCN, UncOS loaders): id 2 is the table top in sequences under a `table` folder.
        background = (0, 1, 2) if "table" in seq.resolve().parts else (0, 1)
        for rgb in sorted((seq / "rgb").glob("*.png")):
            depth, label = seq / "depth" / rgb.name, seq / "label" / rgb.name
            if not depth.is_file():
                raise DatasetError(f"OCID frame {rgb} has no depth image {depth}")
            name = (rgb.parent.parent.relative_to(root) / rgb.stem).as_posix()
            entries.append(_Entry(name, rgb, depth, label if label.is_file() else None, background, None))
    entries.sort(key=lambda e: e.name)
    if override is not None:
        K, scale, source = override
    else:
        K, source = _ocid_intrinsics(sequences)
        scale = 1.0 / MM_PER_M
    return Dataset(root, "ocid", K, scale, source, tuple(entries))


def _ocid_intrinsics(sequences: list[Path]) -> tuple[Intrinsics, str]:
    pcd = next((p for seq in sequences for p in sorted((seq / "pcd").glob("*.pcd"))), None)
    if pcd is None:
        return OCID_DEFAULT_INTRINSICS, "OCID_DEFAULT_INTRINSICS (no point cloud to fit)"
    height, width = _image_shape(pcd.parent.parent / "rgb" / f"{pcd.stem}.png")
    K, rms = fit_intrinsics_from_organized_cloud(_read_cloud(pcd), width, height)
    if K is None or rms > _INTRINSICS_FIT_MAX_RMS_PX:
        warnings.warn(f"could not fit intrinsics to {pcd} (rms {rms} px); using OCID_DEFAULT_INTRINSICS", stacklevel=4)
        return OCID_DEFAULT_INTRINSICS, f"OCID_DEFAULT_INTRINSICS (the fit to {pcd} failed)"
    return K, f"fitted to {pcd} (rms {rms:.3f} px)"


def _image_shape(path: Path) -> tuple[int, int]:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise DatasetError(f"cannot read {path}")
    return img.shape[:2]


def _read_cloud(path: Path) -> np.ndarray:
    import open3d as o3d  # heavy import, only needed for OCID without a camera file

    cloud = o3d.io.read_point_cloud(str(path), remove_nan_points=False, remove_infinite_points=False)
    return np.asarray(cloud.points)


def fit_intrinsics_from_organized_cloud(points: np.ndarray, width: int, height: int) -> tuple[Intrinsics | None, float]:
    """Recover pinhole intrinsics from an organised point cloud (row-major, ``height*width`` points, camera frame).

    Solves ``u = fx·x/z + cx`` and ``v = fy·y/z + cy`` by least squares over the finite points with z > 0.
    Returns ``(K, rms reprojection error in px)``, or ``(None, inf)`` when the cloud is not organised to this size
    or has too few valid points.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.shape != (width * height, 3):
        return None, float("inf")
    v, u = np.divmod(np.arange(width * height), width)
    z = points[:, 2]
    ok = np.isfinite(points).all(axis=1) & (z > 0)
    if ok.sum() < _INTRINSICS_FIT_MIN_POINTS:
        return None, float("inf")
    residuals, params = [], []
    for coord, pixel in ((points[ok, 0] / z[ok], u[ok]), (points[ok, 1] / z[ok], v[ok])):
        design = np.stack([coord, np.ones_like(coord)], axis=1)
        (f, c), *_ = np.linalg.lstsq(design, pixel.astype(np.float64), rcond=None)
        params.append((f, c))
        residuals.append(pixel - design @ np.array([f, c]))
    (fx, cx), (fy, cy) = params
    if not (fx > 0 and fy > 0):
        return None, float("inf")
    rms = float(np.sqrt(np.mean(np.concatenate(residuals) ** 2)))
    return Intrinsics(float(fx), float(fy), float(cx), float(cy), int(width), int(height)), rms
