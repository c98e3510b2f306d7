"""A merge tree of RGB-D superpixels: the "image embedding" of the embedded, weight-free segmenter.

Stages (all vectorised over pixels; only the merge loop runs per region):

1. geometry: camera-frame points and surface normals (central differences of the back-projected depth);
2. over-segmentation: SLIC superpixels on lightness and chromaticity, normals and depth, restricted to the foreground,
   each cut into its 4-connected pieces (under a mask SLIC can leave one in pieces on two separate objects);
3. boundary evidence per pair of adjacent superpixels, each in [0, 1]:
   - depth *step* across the shared boundary (the distance of one side's boundary pixels from the other side's
     tangent plane, the plane of its superpixel, so oblique surfaces do not count),
   - normal *crease* between the two superpixels, full strength when concave (object against object or table),
     damped when convex (by default ignored: the edge of a box, and a convex fold is one body's, not a seam);
   - *colour* difference of the two superpixels' mean Lab colours, and the image *edge* (gradient magnitude)
     along their boundary;
   combined as a noisy-or ``1 - Π(1 - w_i e_i)``;
4. agglomeration: the adjacent pair with the weakest boundary (length-weighted mean strength of the superpixel
   boundaries between the two clusters) merges first; merges stop at ``max_merge``, so regions separated in 3-D
   stay separate trees.

A node of the tree lives from its height (the strength at which it formed) to its parent's height; that lifetime
is how stable the region is over thresholds, and becomes its score.
"""

from __future__ import annotations

import dataclasses
import heapq

import cv2
import numpy as np
from skimage.measure import label
from skimage.segmentation import slic

from eos_pomdp.camera import Intrinsics, pixel_grid_points
from eos_pomdp.errors import ConfigError

CHROMA_SCALE = 150.0
"""Chromaticity (0..1) to colour-feature units: a shift of 0.1 in r/(r+g+b) weighs like 15 units of lightness."""


@dataclasses.dataclass(frozen=True)
class HierarchyConfig:
    """Thresholds of the merge tree. Lengths in metres, angles in degrees, colours in CIE-Lab units.

    ``superpixel_px``: mean superpixel area in pixels; ``compactness``: SLIC's colour/space trade-off;
    ``normal_weight`` / ``depth_weight``: scale of unit normals and of depth (per metre) in SLIC's feature space.
    ``step_tol`` / ``step_scale``: a point-to-plane step above ``step_tol`` starts to count, full at
    ``step_tol + step_scale``. ``crease_deg``: a normal angle this large is a full crease; ``convex_factor``
    damps convex creases. ``colour_scale``: mean-colour difference of a full colour boundary;
    ``edge_scale``: gradient magnitude (Lab units per pixel) of a full image edge.
    ``w_*``: weights of the four cues in the noisy-or. ``max_merge``: boundaries at least this strong never merge.
    ``normal_median_px``: median filter (3 or 5 px; 0 or 1 = none) of the depth that normals are computed from.
    ``root_margin``: a root lives until its weakest boundary to another root, at most ``max_merge + root_margin``.
    ``small_px``: regions of about this many pixels or fewer merge early (their boundary evidence is discounted).

    The defaults were chosen on a development set (``sim-dataset --seed 3000``, disjoint from the benchmark's seed
    1000) by the F_n of UncOS: a concave crease is the strongest cue that two surfaces belong to different objects
    (a stack, a taller box beside a shorter one), so it counts fully from 30°; colour counts less, since one rigid
    object often has two colours (a lid, a cap, a label) while two touching objects differ in shape.
    """

    superpixel_px: int = 25
    compactness: float = 8.0
    normal_weight: float = 12.0
    depth_weight: float = 400.0
    step_tol: float = 0.003
    step_scale: float = 0.010
    crease_deg: float = 30.0
    convex_factor: float = 0.0
    colour_scale: float = 30.0
    edge_scale: float = 25.0
    w_step: float = 1.0
    w_crease: float = 1.0
    w_colour: float = 0.4
    w_edge: float = 0.6
    max_merge: float = 0.85
    small_px: int = 100
    root_margin: float = 0.05
    normal_median_px: int = 0

    def __post_init__(self):
        for name in ("superpixel_px", "small_px", "compactness", "step_scale", "crease_deg", "colour_scale",
                     "edge_scale"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"HierarchyConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in ("convex_factor", "w_step", "w_crease", "w_colour", "w_edge"):
            if not 0 <= getattr(self, name) <= 1:
                raise ConfigError(f"HierarchyConfig.{name} must lie in [0, 1], got {getattr(self, name)}")
        if self.normal_median_px not in (0, 1, 3, 5):
            raise ConfigError(f"HierarchyConfig.normal_median_px must be 0, 1, 3 or 5, got {self.normal_median_px}")
        if not 0 < self.max_merge <= 1:
            raise ConfigError(f"HierarchyConfig.max_merge must lie in (0, 1], got {self.max_merge}")


@dataclasses.dataclass(frozen=True)
class RegionHierarchy:
    """The merge tree over the superpixels of one image.

    ``superpixels``: H×W int32, 0 outside the foreground, superpixel s has label s+1 and is leaf node s.
    Nodes ``0..S-1`` are leaves, ``S..N-1`` merges in order. ``parent`` (N,) int (-1 for roots), ``children``
    (N, 2) int (-1 for leaves), ``height`` (N,) strength at which the node formed (0 for leaves),
    ``area`` (N,) pixels. ``lifetime`` (N,): parent height minus own height; for a root, its weakest boundary to
    another root (1 when it touches none; at most ``max_merge + root_margin``) minus its height.
    ``leaves`` holds, per node, the sorted array of its superpixel ids. ``root_isolation`` (N,): for a root, the
    weakest boundary strength to any other root (1 when it touches none); 0 for non-roots.
    """

    superpixels: np.ndarray
    parent: np.ndarray
    children: np.ndarray
    height: np.ndarray
    area: np.ndarray
    lifetime: np.ndarray
    leaves: tuple[np.ndarray, ...]
    root_isolation: np.ndarray

    @property
    def num_superpixels(self) -> int:
        return int((self.children[:, 0] < 0).sum())

    @property
    def roots(self) -> np.ndarray:
        return np.flatnonzero(self.parent < 0)

    def path(self, leaf: int) -> list[int]:
        """Node ids from ``leaf`` up to its root."""
        out = [int(leaf)]
        while self.parent[out[-1]] >= 0:
            out.append(int(self.parent[out[-1]]))
        return out

    def mask(self, node: int, superpixels: np.ndarray | None = None) -> np.ndarray:
        """H×W bool mask of ``node`` over ``superpixels`` (default the tree's own label image)."""
        lut = np.zeros(self.num_superpixels + 1, bool)
        lut[self.leaves[node] + 1] = True
        return lut[self.superpixels if superpixels is None else superpixels]


def surface_normals(points: np.ndarray, valid: np.ndarray, step: int = 2) -> np.ndarray:
    """H×W×3 unit normals (camera frame, facing the camera) from an H×W×3 point grid by central differences over
    ``step`` pixels; zero where a neighbour is missing."""
    p = points
    dx = np.zeros_like(p)
    dy = np.zeros_like(p)
    dx[:, step:-step] = p[:, 2 * step:] - p[:, :-2 * step]
    dy[step:-step] = p[2 * step:] - p[:-2 * step]
    n = np.cross(dx, dy)
    ok = valid.copy()
    ok[:, step:-step] &= valid[:, 2 * step:] & valid[:, :-2 * step]
    ok[step:-step] &= valid[2 * step:] & valid[:-2 * step]
    ok[:, :step] = ok[:, -step:] = ok[:step] = ok[-step:] = False
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    n = np.where(ok[..., None] & (norm > 0), n / np.maximum(norm, 1e-12), 0.0)
    flip = (n * p).sum(-1) > 0  # face the camera
    n[flip] *= -1
    return n


def colour_features(rgb: np.ndarray) -> np.ndarray:
    """H×W×3 float32: CIE lightness L (0..100) and two chromaticity channels ``CHROMA_SCALE·c/(r+g+b+ε)``.
    Chromaticity does not change when shading scales a surface's brightness (Lab's a, b do), so a box's
    differently lit faces share it while two differently coloured objects do not."""
    rgb_f = rgb.astype(np.float32)
    light = cv2.cvtColor(rgb_f / 255.0, cv2.COLOR_RGB2LAB)[..., :1]
    chroma = CHROMA_SCALE * rgb_f[..., :2] / (rgb_f.sum(-1, keepdims=True) + 30.0)
    return np.concatenate([light, chroma], axis=-1)


def _gradients(lab: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gradient magnitudes (units per pixel) of lightness and of chromaticity (both channels together)."""
    mags = []
    for ch in (lab[..., :1], lab[..., 1:]):
        g = 0.0
        for c in range(ch.shape[-1]):
            x = cv2.GaussianBlur(np.ascontiguousarray(ch[..., c]), (3, 3), 0)
            g = g + (cv2.Sobel(x, cv2.CV_32F, 1, 0, ksize=3) ** 2 + cv2.Sobel(x, cv2.CV_32F, 0, 1, ksize=3) ** 2) / 64
        mags.append(np.sqrt(g))
    # A thin line across a boundary (a seam between touching objects: shadowed, or the table showing through) has
    # little gradient at its centre, where superpixel boundaries fall; black-hat and top-hat respond there.
    light = np.ascontiguousarray(lab[..., 0])
    disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
    valley = np.maximum(cv2.morphologyEx(light, cv2.MORPH_BLACKHAT, disk),
                        cv2.morphologyEx(light, cv2.MORPH_TOPHAT, disk))
    return np.maximum(mags[0], valley), mags[1]


def _pairs(sp: np.ndarray):
    """Flat pixel indices (a, b) of 4-neighbour pairs in different superpixels, both labelled."""
    h, w = sp.shape
    idx = np.arange(h * w).reshape(h, w)
    a = np.concatenate([idx[:, :-1].ravel(), idx[:-1].ravel()])
    b = np.concatenate([idx[:, 1:].ravel(), idx[1:].ravel()])
    la, lb = sp.ravel()[a], sp.ravel()[b]
    keep = (la != lb) & (la > 0) & (lb > 0)
    return a[keep], b[keep]


def _region_means(sp: np.ndarray, values: np.ndarray, n: int, weights: np.ndarray | None = None) -> np.ndarray:
    """(n, C) per-superpixel means of H×W×C ``values`` (superpixel s has label s+1)."""
    lab = sp.ravel()
    wts = np.ones(lab.shape) if weights is None else weights.ravel().astype(float)
    cnt = np.bincount(lab, wts, minlength=n + 1)[1:]
    vals = values.reshape(len(lab), -1)
    out = np.stack([np.bincount(lab, vals[:, c] * wts, minlength=n + 1)[1:] for c in range(vals.shape[1])], 1)
    return out / np.maximum(cnt, 1e-9)[:, None]


def boundary_cues(lab, points, normals, sp: np.ndarray, n: int, config: HierarchyConfig) -> dict[str, np.ndarray]:
    """Edges between adjacent superpixels from H×W×3 Lab colour, camera-frame points and normals and the superpixel
    labels ``sp`` (S = ``n``): ``ij`` (E, 2) superpixel ids, ``length`` (E,) boundary pixel pairs, and the four cues
    ``step``, ``crease``, ``colour``, ``edge`` (E,) in [0, 1] (see the module docstring)."""
    valid = points[..., 2] > 0
    grad_l, grad_ab = _gradients(lab)

    a, b = _pairs(sp)
    la, lb = sp.ravel()[a] - 1, sp.ravel()[b] - 1
    lo, hi = np.minimum(la, lb), np.maximum(la, lb)
    key = lo.astype(np.int64) * n + hi
    ukey, inv = np.unique(key, return_inverse=True)
    length = np.bincount(inv).astype(float)
    ij = np.stack([ukey // n, ukey % n], 1)

    has_n = (np.abs(normals).sum(-1) > 0)
    mean_n = _region_means(sp, normals, n, has_n)
    mean_n /= np.maximum(np.linalg.norm(mean_n, axis=1, keepdims=True), 1e-9)

    # The step between two boundary pixels is measured against each side's *superpixel* normal: a per-pixel normal
    # at a depth discontinuity straddles it, turns perpendicular to the jump and would hide it.
    P = points.reshape(-1, 3)
    diff = P[b] - P[a]
    off_plane = np.minimum(np.abs((diff * mean_n[la]).sum(1)), np.abs((diff * mean_n[lb]).sum(1)))
    step_px = np.clip((off_plane - config.step_tol) / config.step_scale, 0, 1)
    step_px[~(valid.ravel()[a] & valid.ravel()[b])] = 0.0  # no depth on one side: no evidence either way
    step = np.bincount(inv, step_px) / length
    edge_l = np.bincount(inv, np.maximum(grad_l.ravel()[a], grad_l.ravel()[b])) / length
    edge_ab = np.bincount(inv, np.maximum(grad_ab.ravel()[a], grad_ab.ravel()[b])) / length

    centre = _region_means(sp, points, n, valid)
    colour = _region_means(sp, lab, n)
    ni, nj = mean_n[ij[:, 0]], mean_n[ij[:, 1]]
    angle = np.degrees(np.arccos(np.clip((ni * nj).sum(1), -1, 1)))
    bend = np.clip(angle / config.crease_deg, 0, 1)
    convex = ((centre[ij[:, 0]] - centre[ij[:, 1]]) * (ni - nj)).sum(1) > 0
    crease = bend * np.where(convex, config.convex_factor, 1.0)
    # A change of surface orientation changes the shading (lightness) but not the hue: where the surface bends,
    # lightness differences are explained by the bend and count less.
    dlab = colour[ij[:, 0]] - colour[ij[:, 1]]
    dcol = np.sqrt((dlab[:, 0] * (1 - bend)) ** 2 + dlab[:, 1] ** 2 + dlab[:, 2] ** 2)
    dcol = np.clip(dcol / config.colour_scale, 0, 1)
    edge = np.clip(np.maximum(edge_l * (1 - bend), edge_ab) / config.edge_scale, 0, 1)

    return dict(ij=ij, length=length, step=step, crease=crease, colour=dcol, edge=edge)


def boundary_strengths(lab, points, normals, sp: np.ndarray, n: int, config: HierarchyConfig):
    """``(ij, length, strength)``: the edges of :func:`boundary_cues` and their cues' noisy-or, in [0, 1]."""
    cues = boundary_cues(lab, points, normals, sp, n, config)
    strength = 1 - ((1 - config.w_step * cues["step"]) * (1 - config.w_crease * cues["crease"])
                    * (1 - config.w_colour * cues["colour"]) * (1 - config.w_edge * cues["edge"]))
    return cues["ij"], cues["length"], strength


def superpixels(lab, normals, depth, foreground: np.ndarray, config: HierarchyConfig) -> np.ndarray:
    """SLIC over the foreground on Lab colour, normals and depth: H×W int32 labels, 0 outside, 1..S inside."""
    if foreground.sum() < 4:
        return np.zeros(foreground.shape, np.int32)
    feats = np.dstack([lab, normals * config.normal_weight, depth[..., None] * config.depth_weight])
    n_seg = max(2, int(foreground.sum() / config.superpixel_px))
    sp = slic(feats, n_segments=n_seg, compactness=config.compactness, mask=foreground, channel_axis=-1,
              convert2lab=False, start_label=1, enforce_connectivity=True)
    # SLIC's connectivity is not kept under a mask: a superpixel can hold pieces of two objects with table between
    # them, and would join their trees. Each 4-connected piece (the adjacency the merge tree uses) is a superpixel.
    return label(sp, background=0, connectivity=1).astype(np.int32)


def build_hierarchy(rgb: np.ndarray, depth: np.ndarray, K: Intrinsics, foreground: np.ndarray,
                    config: HierarchyConfig = HierarchyConfig()) -> RegionHierarchy:
    """Over-segment the foreground and merge it into a tree (see the module docstring).

    Args: ``rgb`` H×W×3 uint8, ``depth`` H×W float32 metres, ``K`` their intrinsics, ``foreground`` H×W bool.
    """
    points = pixel_grid_points(depth, K)
    smooth = depth
    if config.normal_median_px > 1:  # normals from a median-filtered depth: sensor noise makes false creases
        smooth = np.where(depth > 0, cv2.medianBlur(depth.astype(np.float32), config.normal_median_px), 0)
    normals = surface_normals(pixel_grid_points(smooth, K), (depth > 0) & (smooth > 0))
    lab = colour_features(rgb)
    sp = superpixels(lab, normals, depth, foreground, config)
    n = int(sp.max())
    area_sp = np.bincount(sp.ravel(), minlength=n + 1)[1:].astype(float)
    if n >= 2:
        ij, length, strength = boundary_strengths(lab, points, normals, sp, n, config)
    else:
        ij, length, strength = np.zeros((0, 2), int), np.zeros(0), np.zeros(0)
    return _agglomerate(sp, n, area_sp, ij, length, strength, config)


def _agglomerate(sp, n, area_sp, ij, length, strength, config: HierarchyConfig) -> RegionHierarchy:
    """Average-linkage merging over the region adjacency graph, weakest boundary first; the boundary of a small
    region counts less (by ``1 - exp(-area / small_px)`` of the smaller side), so fragments join their
    surroundings before whole regions meet."""
    max_merge, small = config.max_merge, float(config.small_px)
    area = list(area_sp)
    key = lambda sw, ln, a, b: (sw / ln) * (1.0 - np.exp(-min(area[a], area[b]) / small))  # noqa: E731
    # neighbour tables: node -> {neighbour: [sum strength*length, sum length]}
    nbr: dict[int, dict[int, list[float]]] = {i: {} for i in range(n)}
    for (i, j), ln, s in zip(ij.tolist(), length.tolist(), strength.tolist()):
        nbr[i][j] = [s * ln, ln]
        nbr[j][i] = nbr[i][j]
    heap = [(key(s, 1.0, i, j), i, j) for (i, j), s in zip(ij.tolist(), strength.tolist())]
    heapq.heapify(heap)
    parent = [-1] * n
    children = [(-1, -1)] * n
    height = [0.0] * n
    leaves = [np.array([i]) for i in range(n)]
    alive = set(range(n))
    while heap:
        s, i, j = heapq.heappop(heap)
        if s >= max_merge:
            break
        if i not in alive or j not in alive:
            continue
        c = len(parent)
        parent.append(-1)
        children.append((i, j))
        height.append(max(s, height[i], height[j]))
        area.append(area[i] + area[j])
        leaves.append(np.sort(np.concatenate([leaves[i], leaves[j]])))
        parent[i] = parent[j] = c
        alive -= {i, j}
        merged: dict[int, list[float]] = {}
        for old in (i, j):
            for x, (sw, ln) in nbr.pop(old).items():
                if x in (i, j):
                    continue
                del nbr[x][old]
                acc = merged.setdefault(x, [0.0, 0.0])
                acc[0] += sw
                acc[1] += ln
        nbr[c] = merged
        for x, acc in merged.items():
            nbr[x][c] = acc
            heapq.heappush(heap, (key(acc[0], acc[1], c, x), min(c, x), max(c, x)))
        alive.add(c)
    parent_a = np.array(parent, int)
    height_a = np.array(height)
    isolation = np.zeros(len(parent))
    for r in alive:
        isolation[r] = min((acc[0] / acc[1] for acc in nbr[r].values()), default=1.0)
    # A root lives until it would merge with its nearest neighbouring tree (1 when it touches none), capped so that
    # a group that formed late (across strong boundaries) is not scored as stable as a whole object.
    end = np.minimum(isolation, max_merge + config.root_margin)
    life = np.where(parent_a >= 0, height_a[np.maximum(parent_a, 0)], end) - height_a
    return RegionHierarchy(sp, parent_a, np.array(children, int).reshape(-1, 2), height_a,
                           np.array(area), np.maximum(life, 0.0), tuple(leaves), isolation)


__all__ = ["HierarchyConfig", "RegionHierarchy", "build_hierarchy", "boundary_cues", "boundary_strengths",
           "surface_normals"]
