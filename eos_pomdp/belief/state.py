"""The factored 3-D belief B = (C⁺, U⁺) as one immutable JAX pytree of bucketed capacity.

Objects live in one de-duplicated table (a mask that appears as confident, or in several hypotheses, is one
object, with one point cloud and one wholeness score). Regions point into that table: hypothesis j of region r is
the set of objects ``members[r, j, :]`` (-1 = padding). Padded slots are marked invalid, and the padded sizes are a
few buckets (:class:`~eos_pomdp.belief.config.BeliefConfig`), so one compiled function serves every scene and
step of a bucket.

Frames and units: ``points`` are metres in the table frame (z up, origin on the plane, see
:mod:`eos_pomdp.perception.table`); ``table_from_camera`` maps camera-frame points there; ``intrinsics`` are
(fx, fy, cx, cy) in pixels of the H×W mask images.
"""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path

import jax
import numpy as np

from eos_pomdp.belief.config import BeliefConfig, Capacity
from eos_pomdp.camera import Intrinsics
from eos_pomdp.errors import InputError

log = logging.getLogger(__name__)

#: The frame a belief describes (optional: ``None`` for a belief built without one).
FRAME_FIELDS = ("rgb", "depth")
#: Fields of image size. No scoring or reweighting math reads them, so the compiled operations receive the belief
#: without them (see :mod:`eos_pomdp.belief`); XLA would otherwise copy them into every belief it returns.
IMAGE_FIELDS = ("masks", "region_area") + FRAME_FIELDS


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class FactoredBelief:
    """A factored belief over 3-D segmentations. O objects, R regions, Hmax hypotheses, K parts: the belief's
    :attr:`capacity` (buckets up to ``config``'s limits); P = points_per_object, T = history (``config``);
    H×W = image size.

    Objects:
      ``points`` [O,P,3] float32, table frame, metres; ``point_valid`` [O,P] bool;
      ``masks`` [O,H,W] bool, full-resolution image masks at the current step (what a tracker follows);
      ``object_valid`` [O] bool; ``confident`` [O] bool (in C⁺, part of no region);
      ``wholeness`` [O] float32, current s = (prior_weight·p0 + score_sum)/(prior_weight + weight_sum);
      ``score_sum`` [O] float32 Σ_t w_t·s_t and ``weight_sum`` [O] float32 Σ_t w_t over all steps;
      ``score_history``/``weight_history`` [O,T] float32, the last T step scores and weights (ring buffer,
      slot t mod T; weight 0 = empty); ``step`` [] int32, steps recorded so far;
      ``perceived`` [O] float32, the probability that the latest segmentation looked at made an object of the
      object's mask (UncOS's marginal; NaN: not looked at since the object was added).
    Regions:
      ``region_valid`` [R] bool; ``region_area`` [R,H,W] bool;
      ``members`` [R,Hmax,K] int32 object indices, -1 = padding; ``hyp_valid`` [R,Hmax] bool;
      ``log_weight`` [R,Hmax] float32, log bootstrap/posterior weights, logsumexp = 0 over a valid region's
      valid hypotheses, -inf elsewhere.
    Camera: ``table_from_camera`` [4,4] float32; ``intrinsics`` [4] float32 (fx, fy, cx, cy).
    Static: ``config`` (capacities, λ, δ, p0, selection rule).
    Frame: ``rgb`` [H,W,3] uint8 and ``depth`` [H,W] float32 metres, the image the belief describes now (what the
    next update tracks from; ``None`` for a belief built without one).
    """

    points: jax.Array
    point_valid: jax.Array
    masks: jax.Array | None
    object_valid: jax.Array
    confident: jax.Array
    wholeness: jax.Array
    score_sum: jax.Array
    weight_sum: jax.Array
    score_history: jax.Array
    weight_history: jax.Array
    step: jax.Array
    perceived: jax.Array
    region_valid: jax.Array
    region_area: jax.Array | None
    members: jax.Array
    hyp_valid: jax.Array
    log_weight: jax.Array
    table_from_camera: jax.Array
    intrinsics: jax.Array
    config: BeliefConfig = dataclasses.field(metadata=dict(static=True))
    rgb: jax.Array | None = None
    depth: jax.Array | None = None

    def replace(self, **changes) -> "FactoredBelief":
        """A copy with some fields replaced (functional update)."""
        return dataclasses.replace(self, **changes)

    # -- image fields kept out of compiled calls ------------------------------------------------------------
    def without_images(self) -> "FactoredBelief":
        """The same belief with the image-sized fields set to None (what compiled operations receive)."""
        return self.replace(**{name: None for name in IMAGE_FIELDS})

    def with_images_of(self, other: "FactoredBelief") -> "FactoredBelief":
        """This belief with ``other``'s image-sized fields (put back after a compiled operation)."""
        return self.replace(**{name: getattr(other, name) for name in IMAGE_FIELDS})

    # -- host-side views -----------------------------------------------------------------------------------
    @property
    def image_shape(self) -> tuple[int, int]:
        return tuple(int(s) for s in self.masks.shape[-2:])

    def camera(self) -> Intrinsics:
        """The intrinsics of the mask images."""
        fx, fy, cx, cy = (float(v) for v in np.asarray(self.intrinsics))
        h, w = self.image_shape
        return Intrinsics(fx, fy, cx, cy, w, h)

    @property
    def camera_from_table(self) -> np.ndarray:
        """4×4 float64: table-frame points to the camera frame (the inverse of ``table_from_camera``)."""
        return np.linalg.inv(np.asarray(self.table_from_camera, np.float64))

    @property
    def capacity(self) -> Capacity:
        """The padded sizes (O, R, Hmax, K) of this belief's arrays (a stacked belief's leading axes aside)."""
        R, Hmax, K = (int(s) for s in self.members.shape[-3:])
        return Capacity(int(self.object_valid.shape[-1]), R, Hmax, K)

    @property
    def num_objects(self) -> int:
        return int(np.asarray(self.object_valid).sum())

    @property
    def num_regions(self) -> int:
        return int(np.asarray(self.region_valid).sum())

    def hypothesis_slots(self, r: int) -> list[tuple[int, list[int]]]:
        """Host-side: (slot j in ``hyp_valid[r]`` / ``log_weight[r]``, object indices) of every valid hypothesis of
        region ``r``."""
        members, valid = np.asarray(self.members)[r], np.asarray(self.hyp_valid)[r]
        return [(int(j), [int(i) for i in members[j] if i >= 0]) for j in np.flatnonzero(valid)]

    def region_hypotheses(self, r: int) -> list[list[int]]:
        """Host-side: object indices of every valid hypothesis of region ``r``."""
        return [objs for _, objs in self.hypothesis_slots(r)]

    def summary(self) -> str:
        """A readable multi-line description: objects, and per region its hypotheses with S, weight and κ."""
        from eos_pomdp.belief import hypothesis_scores, region_uncertainty

        S, kappa = np.asarray(hypothesis_scores(self)), np.asarray(region_uncertainty(self))
        c, cap = self.config, self.capacity
        conf = np.asarray(self.confident) & np.asarray(self.object_valid)
        whole = np.asarray(self.wholeness)
        npts = np.asarray(self.point_valid).sum(axis=1)
        lines = [
            f"FactoredBelief: {self.num_objects}/{cap.objects} objects ({int(conf.sum())} confident), "
            f"{self.num_regions}/{cap.regions} regions, step {int(self.step)}; "
            f"λ={c.lam} δ={c.delta} p0={c.p0} selection={c.selection}",
            "  confident: " + (", ".join(f"o{i}(s={whole[i]:.2f}, {npts[i]} pts)" for i in np.flatnonzero(conf)) or "-"),
        ]
        for r in np.flatnonzero(np.asarray(self.region_valid)):
            lines.append(f"  region {r}: κ={int(kappa[r])}")
            lw = np.asarray(self.log_weight)[r]
            for j, objs in self.hypothesis_slots(int(r)):
                parts = " ".join(f"o{i}(s={whole[i]:.2f})" for i in objs)
                lines.append(f"    h{j}: S={S[r, j]:+.3f} w={np.exp(lw[j]):.3f} |h|={len(objs)}  {parts}")
        return "\n".join(lines)

    # -- persistence ---------------------------------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        """Save as a compressed ``.npz``: every array field (the frame when it has one) plus the config as JSON."""
        if any(getattr(self, name) is None for name in IMAGE_FIELDS if name not in FRAME_FIELDS):
            raise InputError("this belief has no image fields (a compiled operation's view); save the full belief")
        arrays = {f.name: np.asarray(getattr(self, f.name)) for f in dataclasses.fields(self)
                  if f.name != "config" and getattr(self, f.name) is not None}
        np.savez_compressed(path, config=np.array(json.dumps(self.config.to_dict())), **arrays)

    @classmethod
    def load(cls, path: str | Path) -> "FactoredBelief":
        """A belief saved by :meth:`save`; one saved before ``perceived`` existed loads with NaN there (logged)."""
        import jax.numpy as jnp

        with np.load(path) as z:
            names = [f.name for f in dataclasses.fields(cls) if f.name != "config"]
            missing = [n for n in names + ["config"] if n not in z.files and n not in FRAME_FIELDS + ("perceived",)]
            if missing:
                raise InputError(f"{path} is not a saved FactoredBelief: missing {missing}")
            config = BeliefConfig.from_dict(json.loads(str(z["config"])))
            fields = {n: jnp.asarray(z[n]) for n in names if n in z.files}
        if "perceived" not in fields:  # saved before the field existed: no look counted yet
            log.warning("%s holds no FactoredBelief.perceived (saved by an earlier version): NaN for every object",
                        path)
            fields["perceived"] = jnp.full(fields["object_valid"].shape, jnp.nan, jnp.float32)
        belief = cls(**fields, config=config)
        _check_loaded(belief, path)
        return belief


def _check_loaded(belief: FactoredBelief, path) -> None:
    """Raise :class:`InputError` unless a loaded belief's arrays fit together: the scoring traces on them (shapes
    and dtypes), its masks and frame are of one image size, and its valid hypotheses' log weights are finite."""
    from eos_pomdp.belief.scoring import most_likely_world

    try:
        jax.eval_shape(most_likely_world, belief.without_images())
    except (TypeError, ValueError) as err:
        raise InputError(f"{path}: its arrays do not fit together as a belief's ({err})") from None
    sizes = {name: tuple(np.shape(getattr(belief, name))[-2:]) for name in ("masks", "region_area")
             if getattr(belief, name) is not None}
    sizes |= {name: tuple(np.shape(getattr(belief, name))[:2]) for name in FRAME_FIELDS
              if getattr(belief, name) is not None}
    if len(set(sizes.values())) > 1:
        raise InputError(f"{path}: its image fields are of different sizes ({sizes})")
    members = np.asarray(belief.members)
    if ((members < -1) | (members >= belief.capacity.objects)).any():
        raise InputError(f"{path}: a hypothesis names an object outside the belief's {belief.capacity.objects}")
    weights = np.asarray(belief.log_weight)[np.asarray(belief.hyp_valid, bool)]
    if not np.isfinite(weights).all():
        raise InputError(f"{path}: a valid hypothesis' log weight is NaN or infinite")


def check_belief(value, where: str) -> FactoredBelief:
    """``value`` if it is a :class:`FactoredBelief`, else :class:`InputError` saying what ``where`` takes."""
    if not isinstance(value, FactoredBelief):
        raise InputError(f"{where} takes a FactoredBelief (eos.belief_from(segmentation, rgb, depth, K)), "
                         f"got {type(value).__name__}")
    return value


__all__ = ["FactoredBelief", "IMAGE_FIELDS", "FRAME_FIELDS", "check_belief"]
