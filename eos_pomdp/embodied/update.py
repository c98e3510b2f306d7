"""The belief update after a push, as a chain of named steps (after Optax's ``chain``).

Every step is a pure function ``UpdateContext -> UpdateContext``: it reads what earlier steps left in the context
and returns a new context (frozen dataclass, ``.replace``). :func:`make_update` builds the chain from an
:class:`UpdateConfig`; ``chain(ctx)`` equals applying ``chain.steps`` one by one (a test checks it). The steps, in
order (paper Sec. "Belief update", plus what DESIGN.md's "Where the method is thin" asks):

1. ``track`` — every valid object's mask, confident ones too, from t−1 to t (:class:`~eos_pomdp.tracking.FlowTracker`);
2. ``register`` — η^{t−1} (the object's points) onto the points under its tracked mask (RANSAC + ICP, started
   from the tracker's motion): step score s^t = how well the depth at t confirms η^{t−1} moved by that motion
   (:func:`~eos_pomdp.tracking.seen_agreement`: of the points the camera could see, the share it sees where they
   should be; hidden points count for nothing, so a rigid object that turns a face away keeps s^t ≈ 1, while a
   "whole" whose parts moved apart puts points where the camera sees through), weight = the object's observed
   displacement (m; below ``min_displacement`` it is 0: a push that did not move an object tells nothing about
   it). On 15 benchmark episodes this separated ground-truth-pure objects (median s^t 1.00, 10th percentile 0.93)
   from masks holding two objects that moved apart (median 0.86) better than the registration's inlier fraction
   or the flow's (ROC AUC 0.82 against 0.77 and 0.76), which both drop with self-occlusion and flow failures;
3. ``split`` — an object whose flow one rigid motion does not explain was probably two: split its t−1 mask by
   motion, track the two parts, add them as objects and add the split as a hypothesis of its region, at prior odds
   ``split_odds`` against the reading it refines (a confident object opens a region ``[[whole], [part_a,
   part_b]]``); the parts get their own step scores, and the whole
   becomes the union of the parts at t (what its hypotheses claim is one object). The whole is first registered
   again from each part's motion (its own registration started from flow that one rigid motion did not explain)
   and moves by the best fit, so that a rigid whole is not split for its own poor registration.
   Two parts always fit at least as well as their whole, so a split is kept only when one part's own motion
   explains it clearly better (step score ``split_gain`` higher) than the whole's motion does; otherwise it would
   win by overfitting noisy flow;
4. ``join`` (beyond the paper; the counterpart of ``split``) — UncOS may cut one object into pieces of two units
   of the belief (two regions, a region and a confident object, or two confident objects), and then no reading
   makes it whole and no update joins them. Two touching objects of the most likely world at t−1 that lie in two
   units, moved as one rigid body (each ``comotion_min_move`` or more, :func:`_moved_as_one`) and together make a
   convex shape (:func:`convex_share` of their masks' union, before the push or after, ``join_convexity`` or more:
   separate objects pushed into each other move as one too, but seldom make one convex outline) may be one:
   their units become one region holding every pair of their readings side by side and, beside each pair that
   holds both pieces, the reading with the pieces as one object, at prior odds ``join_odds`` (UncOS never read
   them so: the joined object's ``perceived`` is 0). The joined object is both pieces' points moved by the better
   of their two motions, fused with the points under their tracked masks; ``coherence`` then charges the readings
   that keep the pieces apart ``comotion_cost``, and later pushes and looks decide;
5. ``wholeness`` — :func:`eos_pomdp.belief.update_wholeness` with the step scores and displacement weights;
6. ``fuse`` — η^t = T·η^{t−1} ∪ new points (new points only for an object that did not move rigidly), masks moved,
   region areas with them;
7. ``coherence`` (beyond the paper) — the same motion read as evidence between a region's hypotheses: the paper's
   score averages each object's rigidity, which barely moves a hypothesis against UncOS's weights. A hypothesis is
   as likely as its moved objects are rigid, log L(h) = ``rigid_gain``·Σ_o a_o·log s_o (a_o: the object's share of
   the hypothesis' pixels — the parts of a split cover what the whole covered); two of its touching objects that
   moved as one rigid body (each ``comotion_min_move`` or more, and their motions ``comotion_tolerance`` apart or
   less, or one's motion explains the other's points as well as the other's own motion does: the smaller part of
   one object often registers alone to a motion a centimetre or two off) cost it ``comotion_cost`` nats, since
   separate objects seldom move as one; two of its touching objects
   that moved apart (one ``comotion_min_move`` or more, their motions ``separation_gap`` and ``separation_share`` of
   the larger displacement apart) earn it ``separation_gain`` nats times the lower step score of the moved ones,
   once per hypothesis — the step score barely sees a box slide off its neighbour along their shared flat top, so
   the whole still registers well, and a later push that moves the two as one would undo the split. Fed to
   :func:`~eos_pomdp.belief.reweight`;
8. ``likelihood`` (``observation`` "likelihood" or "both") — every top world of the belief at t−1 simulates the
   executed push; the tempered robust likelihood of the observed depth reweights the hypotheses (Bayes);
9. ``perceive`` — UncOS on the frame at t (one call, shared by the next steps and by the loop's ``final_frame``
   answer);
10. ``refresh`` — a tracked mask drifts and frays over pushes (flow at boundaries, self-occlusion); each object's
    mask is replaced by the fresh UncOS mask (confident or of any hypothesis) that matches it best, when their IoU
    is at least ``refresh_iou`` (> 0.5: two disjoint objects never take the same fresh mask) or the fresh mask
    covers ``refresh_cover`` of it (a fragment that tracking kept of an object grows back to the whole), and it
    covers no more than ``refresh_overlap`` of another object that can be in the same world (a fresh mask that
    merges an object with its neighbour must not hand the neighbour's pixels to it) — pixels the two objects both
    hold do not count (two objects of one world overlap where a tracked mask drifted onto the other, and the fresh
    mask may settle whose they are). The belief keeps which pixels form one object; the image at t says where
    exactly they are;
11. ``merge`` — refreshed masks can make two hypotheses of a region say the same: a fragment that grew back to
    the whole object it was a fragment of reads the region as the other hypothesis does. Hypotheses whose objects
    match one to one with mask IoU ``merge_iou`` or more are one reading: their weights add up in the more probable
    one, and a region left with one reading is resolved (its objects become confident). Otherwise the region keeps
    the entropy of two names for one reading, and the planner goes on pushing it instead of a region in doubt;
12. ``fresh`` (beyond the paper) — UncOS on the frame at t takes a new look at every region a push moved, and it
    replaces the look counted before (the belief's ``perceived``: UncOS's marginal of each object, from the first
    frame's bootstrap weights on): p_o, the probability that the fresh segmentation makes an object of o's mask, is
    1 for a confident fresh mask matching it with IoU ``fresh_iou`` or more, else the summed weight of the fresh
    readings holding such a mask, and log L(h) = ``fresh_gain``·Σ_o a_o·(log q(p_o) − log q(p_o^{before})), q(p) =
    ``fresh_floor`` + (1 − ``fresh_floor``)·p (a_o: the object's share of the hypothesis' pixels). A reading UncOS
    gives on every frame — two colours of one object read as two objects — is counted once, as the first frame's
    weights, while one the push changed — two boxes pushed apart, now plainly two — moves the weights. A region
    whose objects all stood still is not reweighted (its image is the one already counted), its new look is kept;
13. ``coverage`` (beyond the paper) — the hypotheses of a region are alternative readings of the same pixels, but
    an update can leave one with less: a split whose parts tracked onto one of the two objects it held, a part that
    shrank. Such a reading predicts table where the camera sees an object: log L(h) = −``coverage_cost`` · (the
    share of the region's foreground at t — what any of its hypotheses covers and no object outside it holds — that
    h leaves uncovered, less ``coverage_tolerance``: the readings UncOS samples differ by a few boundary pixels);
14. ``forget`` — where tracking lost what the belief describes (an object of the most likely world moved, did not
    register rigidly — step score below ``lost_score`` — and matches no fresh mask, e.g. a stack that toppled; or
    its mask at t lies less than ``lost_foreground`` on foreground that no other object of that world claims: the
    object left it, e.g. the tracker held it still while the object moved, or its mask slid onto the neighbour that
    took its place; or it moved and the mean chromaticity under its mask changed by more than ``lost_colour``: the
    mask slid onto a neighbour of another colour, which a rigid object's own pixels do not do), the region holding
    it, or the confident object, is removed, and ``reveal`` puts the fresh segmentation there;
15. ``reveal`` — foreground at t that no tracked object explains is segmented (UncOS, from ``perceive``) and added
    (of a fresh region, the readings whose masks do not claim tracked objects); so is a confident UncOS object that
    no tracked object touches, however low it stands (a thin object below ``reveal_height`` leaves no unexplained
    foreground, and the first frame may have missed it).

``observation="rigidity"`` drops step 8; ``"likelihood"`` drops steps 5 and 7 (scores stay at p0: the weights
decide); ``"both"`` keeps all. Frames: belief points in the table frame; transforms camera frame at t−1 → t.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import cv2
import jax.numpy as jnp
import numpy as np
from scipy.optimize import linear_sum_assignment
from skimage.morphology import convex_hull_image

from eos_pomdp import belief as B
from eos_pomdp.camera import Intrinsics, backproject
from eos_pomdp.embodied.predict import WorldPrediction, hypothesis_log_likelihoods, predict_push
from eos_pomdp.errors import CapacityError, ConfigError, EmptySceneError, InputError
from eos_pomdp.perception.hierarchy import colour_features
from eos_pomdp.perception.hypotheses import SegmentationHypotheses
from eos_pomdp.perception.masks import areas, intersections, iou_matrix
from eos_pomdp.planner import PlannerConfig
from eos_pomdp.push import Push
from eos_pomdp.tracking import (FlowTracker, LikelihoodConfig, MotionSplitConfig, RegistrationConfig, TrackResult,
                                apply_transform, downsample_depth, flow_correspondences, fuse_points, register,
                                seen_agreement, split_mask_by_motion, world_log_likelihoods)

#: The observation models of the update (see :class:`UpdateConfig`).
OBSERVATIONS = ("rigidity", "likelihood", "both")


@dataclasses.dataclass(frozen=True)
class UpdateConfig:
    """Thresholds of the update chain (metres, pixels of the input image, fractions).

    ``observation``: "rigidity" (paper: wholeness from registration, plus the ``coherence`` step; the default: the
    40 recorded eos episodes of ``bench embodied --seed 0`` replayed push for push through each model gave ΔF_n
    +5.5 with rigidity, +3.0 with likelihood and +3.0 with both (paired, likelihood − rigidity −2.5 ± 1.6), and
    rigidity is the cheapest: it simulates nothing), "likelihood" (Bayesian reweighting from simulated depth), or
    "both". ``registration``: the rigid registration of η^{t−1}. ``seen_tolerance``: the step score's depth
    tolerance (m, :func:`~eos_pomdp.tracking.seen_agreement`). ``min_displacement``: an object whose flow
    correspondences moved less on average (m) is unmoved (step weight 0; 3 mm is above the sensor's noise at
    0.5–1 m). ``split_below``: an object that moved with a flow rigidity below this is split by motion
    (``motion``: the split's settings); ``split_odds``: the prior odds of a split against the reading it refines
    (a confident object opens a region with weights 1 : ``split_odds``; inside a region the split gets
    ``split_odds`` times its parent's weight): UncOS, looking many times, never read the object so. 0.3 (1.2 nats):
    replaying the recorded eos episodes of seed 3500, a box that tipped split into a large part and a 101-pixel
    fragment lost its false split (scene 41, +30), and of seeds 1500, 2500, 500 and 0 only one scene changed (a
    gain); 0.1 lost true splits (seed 3500 scene 16 −52, seed 1500 scene 27 −32); closed loop, ΔF_n +9.9 → +10.5,
    +8.2 → +8.2, +8.2 → +8.2, +12.4 → +12.4 and +4.8 → +6.0 on seeds 0, 500, 2500, 1500 and 3500;
    ``split_known_iou``: a split whose parts each match a tracked object this well is already in the belief;
    ``split_gain``: a split is kept when one moved part's step score under its own motion beats its score under
    the whole's motion by this much.
    ``fuse_voxel``: voxel size (m) of the fused point cloud. ``likelihood``: the robust depth model;
    ``likelihood_pool``: "median" or "min" pooling of the observed depth to the render size;
    ``likelihood_change``: a world predicts a change at a pixel where its push moves the rendered depth this much
    (m) against the same world settled without the push (see :meth:`WorldPrediction.expected_observation`).
    ``reveal_height``: a pixel is foreground when its point lies this high above the table (m);
    ``reveal_margin_px``: tracked masks are dilated by this before looking for unexplained foreground;
    ``reveal_min_area``: the smallest unexplained part (fraction of the image) worth segmenting;
    ``reveal_overlap``: an UncOS mask joins the belief when at most this fraction of it lies on tracked objects.
    ``rigid_gain``, ``comotion_min_move`` (m), ``comotion_tolerance`` (m), ``comotion_cost`` (nats),
    ``separation_gain`` (nats), ``separation_gap`` (m), ``separation_share``, ``comotion_cross``: the ``coherence``
    step (``rigid_gain``, ``comotion_cost`` and ``separation_gain`` 0 turn it off). ``comotion_cross`` (``None``:
    the motions' gap alone): two touching objects also moved as one when one's motion explains the other's points
    at t−1 with a step score at most this much below the other's own. 0: of the touching pairs that both moved 1 cm
    or more in the recorded eos episodes of seeds 1500 and 500, parts of one ground-truth object were found moving
    as one 85 % / 84 % of the time, against 68 % / 66 % by the gap alone; pairs of two objects 10 % / 60 % (5 % /
    40 %: seed 500's pushes move more pairs of boxes as one); in closed loop ΔF_n +9.2 → +9.9, +7.7 → +8.2, +7.6 →
    +8.2, +10.0 → +12.4 and +6.3 → +4.8 on seeds 0, 500, 2500, 1500 and 3500 (paired +0.6 ± 0.4, +0.5 ± 1.9,
    +0.6 ± 0.6, +2.4 ± 1.8, −1.5 ± 1.1). ``separation_gain`` 1: replaying the recorded eos
    episodes of ``bench embodied`` (this version's segmenter) gave ΔF_n +10.9 → +11.0 on seed 1500 (paired +0.1 ±
    0.1), +9.6 → +10.1 on seed 2500 (+0.5 ± 0.3), +7.0 → +8.4 on seed 0 (+1.3 ± 1.7) and no change on seed 500; a
    bonus per pair at a 1 cm gap alone lost 1.0 ± 0.6 on seed 1500 (registration noise between the parts of one
    turning object passes 1 cm, and counting pairs favours readings with more parts); ``comotion_cost`` 0 lost 3.7 ±
    2.2 there. ``rigid_gain`` 8: replaying 39
    recorded eos episodes (seed 500, same frames and pushes) through the update gave ΔF_n +3.1 at 8, +2.3 at 4,
    +3.1 at 16 and −0.9 with the step off.
    ``lost_score``: the ``forget`` step's threshold (``None``: nothing is forgotten); ``lost_foreground``: an
    object of the most likely world whose mask at t has less than this share on foreground (``reveal_height``
    above the table) that no other object of that world claims is lost too (``None``: off; 0.5: the seed-1500
    replay gave ΔF_n +7.7 against +6.4 without, paired +1.3 ± 0.9, with foreground alone).
    ``refresh_iou``: the IoU at which a fresh UncOS mask replaces a tracked one (``None``: masks are not refreshed);
    ``refresh_overlap``: the largest share of another object, one that can be in the same world, that the fresh
    mask may cover; ``refresh_cover``: a fresh mask that covers this share of an object may replace it whatever
    their IoU, and none may leave out more than the rest of the object's own foreground (its pixels above the
    table that no object of its worlds claims: a part of a merged reading is not that reading) (``None``: IoU
    only; 0.8: replaying the 40 recorded eos episodes of ``bench embodied --seed 1500`` gave ΔF_n +6.3 against
    +5.6 with IoU only, paired +0.8 ± 0.5 — 0.95 gave +6.3 — and the own-foreground rule +0.1 ± 0.2 more).
    ``lost_colour`` (``None``: off): the ``forget`` step's colour test, in the chromaticity units of
    :func:`~eos_pomdp.perception.hierarchy.colour_features`. 20: on the 40 recorded eos episodes of seed 1500, of 576
    moved objects it flags 8 of the 20 whose mask went over to another ground-truth object and 4 of the 556 that
    stayed; replayed push for push it gave ΔF_n +9.4 → +11.1 there (paired +1.7 ± 1.0), and on the held-out seeds
    0 / 500 / 2500 +0.4 ± 0.3 / −0.0 / +0.1 ± 0.1.
    ``coverage_cost`` (nats; 0 turns the step off) and ``coverage_tolerance``: the ``coverage`` step. 5 and 0.15:
    replaying the recorded eos episodes of this version (AMD EPYC) gave ΔF_n +9.4 → +9.4 on seed 1500, +6.8 → +6.8
    on seed 0, +6.6 → +6.6 on seed 500 and +6.5 → +7.8 on seed 2500 (paired +1.3 ± 1.0, no scene worse); with no
    tolerance seed 1500 lost 0.3 ± 0.3 (UncOS's two-part readings leave a seam of a few per cent uncovered).
    ``merge_iou`` (``None``: off): the ``merge`` step's IoU (0.9: in closed loop seed 500's ΔF_n +6.3 → +6.6, two
    scenes changed; no scene of seeds 0, 2500, 1500). ``join_odds`` (``None``: the ``join`` step is off) and
    ``join_convexity``: the ``join`` step. Without the convexity test, replaying the recorded eos episodes, seed
    1500 lost 5.1 ± 2.7 at odds 0.3 (separate objects pushed into each other move as one; 0.1 did not save seed
    2500's scene 9, −55, where three pushes moved such a pair together); of the 32 joins of seeds 1500 and 3500, 8
    joined one ground-truth object, and the union of each of those 8 left at most 1.0 % of its convex hull empty
    (:func:`convex_share`, before the push or after) against 1.6 % or more for the other 24. With 0.3 and 0.988,
    closed loop, paired against the version before: ΔF_n +10.5 → +10.6, +8.2 → +8.6, +8.2 → +9.4, +12.4 → +13.8
    and +6.3 → +8.4 on seeds 0, 500, 2500, 1500 and 3500. ``fresh_gain`` (nats; 0: off), ``fresh_iou`` and
    ``fresh_floor``: the ``fresh`` step (0.5, 0.7, 0.1: replaying the merge version's recorded eos episodes, ΔF_n
    +0.4 ± 0.4 / +1.8 ± 1.5 / +0.3 ± 0.3 / −0.0 on seeds 0 / 500 / 2500 / 1500, one scene worse; gain 1: +1.5 on
    seed 1500, −0.5 on seed 500; counting each look as new evidence instead of replacing the last, gain 1: −1.9 ±
    2.5 on seed 500).
    ``seed``: fusion subsampling and UncOS at t.
    """

    observation: str = "rigidity"
    registration: RegistrationConfig = RegistrationConfig(voxel_size=0.003, max_points=1500, icp_distance=0.008)
    seen_tolerance: float = 0.006
    min_displacement: float = 0.003
    split_below: float = 0.7
    split_odds: float = 0.3
    split_known_iou: float = 0.7
    split_gain: float = 0.1
    motion: MotionSplitConfig = MotionSplitConfig()
    fuse_voxel: float = 0.003
    likelihood: LikelihoodConfig = LikelihoodConfig()
    likelihood_pool: str = "median"
    likelihood_change: float = 0.01
    reveal_height: float = 0.01
    reveal_margin_px: int = 3
    reveal_min_area: float = 0.002
    reveal_overlap: float = 0.3
    rigid_gain: float = 8.0
    comotion_min_move: float = 0.01
    comotion_tolerance: float = 0.005
    comotion_cost: float = 1.0
    comotion_cross: float | None = 0.0
    separation_gain: float = 1.0
    separation_gap: float = 0.01
    separation_share: float = 0.5
    refresh_iou: float | None = 0.6
    refresh_overlap: float = 0.3
    refresh_cover: float | None = 0.8
    lost_score: float | None = 0.5
    lost_foreground: float | None = 0.5
    coverage_cost: float = 5.0
    coverage_tolerance: float = 0.15
    lost_colour: float | None = 20.0
    merge_iou: float | None = 0.9
    join_odds: float | None = 0.3
    join_convexity: float = 0.988
    fresh_gain: float = 0.5
    fresh_iou: float = 0.7
    fresh_floor: float = 0.1
    seed: int = 0

    def __post_init__(self):
        if self.observation not in OBSERVATIONS:
            raise ConfigError(f"UpdateConfig.observation must be one of {OBSERVATIONS}, got {self.observation!r}")
        if not self.split_odds > 0:
            raise ConfigError(f"UpdateConfig.split_odds must be > 0, got {self.split_odds}")
        if not -1 <= self.split_gain <= 1:
            raise ConfigError(f"UpdateConfig.split_gain must lie in [-1, 1] (-1 keeps every split), got "
                              f"{self.split_gain}")
        if not 0 <= self.split_below <= 1 or not 0 <= self.reveal_overlap <= 1 or not 0 <= self.refresh_overlap <= 1:
            raise ConfigError("UpdateConfig.split_below, reveal_overlap and refresh_overlap must lie in [0, 1]")
        for name in ("seen_tolerance", "min_displacement", "fuse_voxel", "reveal_height", "likelihood_change",
                     "comotion_tolerance"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"UpdateConfig.{name} must be > 0, got {getattr(self, name)}")
        if (self.rigid_gain < 0 or self.comotion_cost < 0 or self.comotion_min_move < 0 or self.coverage_cost < 0
                or self.separation_gain < 0):
            raise ConfigError("UpdateConfig.rigid_gain, comotion_cost, comotion_min_move, coverage_cost and "
                              "separation_gain must be >= 0")
        if not self.separation_gap > 0 or not 0 < self.separation_share <= 1:
            raise ConfigError(f"UpdateConfig.separation_gap must be > 0 and separation_share in (0, 1], got "
                              f"{self.separation_gap} and {self.separation_share}")
        if self.lost_score is not None and not 0 < self.lost_score <= 1:
            raise ConfigError(f"UpdateConfig.lost_score must lie in (0, 1] or be None, got {self.lost_score}")
        if self.refresh_iou is not None and not 0.5 < self.refresh_iou <= 1:
            raise ConfigError(f"UpdateConfig.refresh_iou must lie in (0.5, 1] or be None, got {self.refresh_iou}")
        if self.lost_colour is not None and not self.lost_colour > 0:
            raise ConfigError(f"UpdateConfig.lost_colour must be > 0 or None, got {self.lost_colour}")
        if self.lost_foreground is not None and not 0 < self.lost_foreground <= 1:
            raise ConfigError(f"UpdateConfig.lost_foreground must lie in (0, 1] or be None, got "
                              f"{self.lost_foreground}")
        if not self.fresh_gain >= 0 or not 0 < self.fresh_iou <= 1 or not 0 < self.fresh_floor <= 1:
            raise ConfigError(f"UpdateConfig.fresh_gain must be >= 0, fresh_iou and fresh_floor in (0, 1], got "
                              f"{self.fresh_gain}, {self.fresh_iou} and {self.fresh_floor}")
        if self.comotion_cross is not None and not 0 <= self.comotion_cross <= 1:
            raise ConfigError(f"UpdateConfig.comotion_cross must lie in [0, 1] or be None, got {self.comotion_cross}")
        if self.join_odds is not None and not self.join_odds > 0:
            raise ConfigError(f"UpdateConfig.join_odds must be > 0 or None, got {self.join_odds}")
        if not 0 <= self.join_convexity <= 1:
            raise ConfigError(f"UpdateConfig.join_convexity must lie in [0, 1], got {self.join_convexity}")
        if self.merge_iou is not None and not 0.5 < self.merge_iou <= 1:
            raise ConfigError(f"UpdateConfig.merge_iou must lie in (0.5, 1] or be None, got {self.merge_iou}")
        if self.refresh_cover is not None and not 0 < self.refresh_cover <= 1:
            raise ConfigError(f"UpdateConfig.refresh_cover must lie in (0, 1] or be None, got {self.refresh_cover}")
        if self.likelihood_pool not in ("median", "min"):
            raise ConfigError(f"UpdateConfig.likelihood_pool must be 'median' or 'min', got {self.likelihood_pool!r}")

    @property
    def uses_rigidity(self) -> bool:
        return self.observation in ("rigidity", "both")

    @property
    def uses_likelihood(self) -> bool:
        return self.observation in ("likelihood", "both")


@dataclasses.dataclass(frozen=True)
class UpdateContext:
    """What flows through the chain. O = the belief's object capacity.

    Inputs: ``belief`` (updated by the steps) and ``prior`` (the belief at t−1, read-only); ``prev_rgb``/
    ``prev_depth`` and ``rgb``/``depth`` (H×W×3 uint8, H×W float32 m) at t−1 and t; ``K``; ``push`` (table frame,
    the executed push; None: unknown, the likelihood step is skipped).
    Filled by the steps: ``track`` (the tracker's result over ``tracked`` — the object indices it tracked);
    ``transforms`` (O, 4, 4) camera-frame motion t−1 → t; ``scores`` (O,) step scores in [0, 1]; ``weights`` (O,)
    displacements (m, 0 = unmoved); ``splits``: (object, part_a, part_b) triples added; ``joins``: (piece_a, piece_b,
    joined object) triples added; ``wholeness`` and
    ``reweight``: the belief operations' diagnostics (``reweight`` of the last step that reweighted);
    ``coherence``: (R, Hmax) log-likelihoods of the motion evidence, or None; ``log_likelihood`` (R, Hmax) or
    None; ``fresh``: UncOS on the frame at t; ``foreground``: H×W bool, the pixels at t above the table;
    ``refreshed``: indices of objects whose mask a fresh one replaced; ``merged``: (region, kept, dropped)
    hypotheses merged; ``fresh_evidence``: (R, Hmax) log-likelihoods of the ``fresh`` step, or None;
    ``forgotten``: (objects, regions) removed by ``forget``; ``revealed``: indices of objects added from
    unexplained foreground."""

    belief: B.FactoredBelief
    prior: B.FactoredBelief
    prev_rgb: np.ndarray
    prev_depth: np.ndarray
    rgb: np.ndarray
    depth: np.ndarray
    K: Intrinsics
    push: Push | None = None
    tracked: np.ndarray | None = None
    track: TrackResult | None = None
    transforms: np.ndarray | None = None
    scores: np.ndarray | None = None
    weights: np.ndarray | None = None
    splits: tuple[tuple[int, int, int], ...] = ()
    joins: tuple[tuple[int, int, int], ...] = ()
    wholeness: B.WholenessInfo | None = None
    reweight: B.ReweightInfo | None = None
    coherence: np.ndarray | None = None
    log_likelihood: np.ndarray | None = None
    fresh: SegmentationHypotheses | None = None
    foreground: np.ndarray | None = None
    refreshed: tuple[int, ...] = ()
    merged: tuple[tuple[int, int, int], ...] = ()
    fresh_evidence: np.ndarray | None = None
    coverage: np.ndarray | None = None
    forgotten: tuple[tuple[int, ...], tuple[int, ...]] = ((), ())
    revealed: tuple[int, ...] = ()

    def replace(self, **changes) -> "UpdateContext":
        return dataclasses.replace(self, **changes)


@dataclasses.dataclass(frozen=True)
class UpdateStep:
    """One named step of the chain: ``fn(ctx) -> ctx``."""

    name: str
    fn: Callable[[UpdateContext], UpdateContext]

    def __call__(self, ctx: UpdateContext) -> UpdateContext:
        return self.fn(ctx)


@dataclasses.dataclass(frozen=True)
class UpdateChain:
    """Named steps applied in order; ``chain(ctx)`` is ``steps[-1](… steps[0](ctx))``. ``names`` lists them."""

    steps: tuple[UpdateStep, ...]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.steps)

    def __call__(self, ctx: UpdateContext) -> UpdateContext:
        for step in self.steps:
            ctx = step(ctx)
        return ctx


def chain(*steps: UpdateStep) -> UpdateChain:
    """Compose steps (names must be distinct, so each stays inspectable by name)."""
    names = [s.name for s in steps]
    if len(set(names)) != len(names):
        raise ConfigError(f"update steps need distinct names, got {names}")
    return UpdateChain(tuple(steps))


# -- helpers ----------------------------------------------------------------------------------------------------
def _camera_points(belief: B.FactoredBelief, i: int) -> np.ndarray:
    """Object i's points η (P'×3) in the camera frame of the belief (host copies, no per-object device op)."""
    pts = np.asarray(belief.points, np.float64)[i][np.asarray(belief.point_valid)[i]]
    return apply_transform(belief.camera_from_table, pts)


def _to_table(belief: B.FactoredBelief, points_camera: np.ndarray) -> np.ndarray:
    return apply_transform(np.asarray(belief.table_from_camera, np.float64), points_camera)


def _flow_displacement(mask, prev_depth, depth, K, flow) -> float:
    """Mean 3-D motion (m) of a mask's pixels through the optical flow, whatever rigid fit explains them."""
    _, src, dst = flow_correspondences(mask, prev_depth, depth, K, flow, max_points=600, seed=0)
    return float(np.linalg.norm(dst - src, axis=1).mean()) if len(src) else 0.0


def _score(prev_pts, next_pts, T, depth: np.ndarray, K: Intrinsics, config: UpdateConfig) -> tuple[np.ndarray, float]:
    """(refined transform, step score) of one object moved from ``T``: registered, then checked against the depth
    at t (module docstring, step 2)."""
    if len(prev_pts) < 3 or len(next_pts) < 3:
        return T, 0.0
    T = register(prev_pts, next_pts, init=T, config=config.registration).transform
    return T, seen_agreement(prev_pts, T, depth, K, config.seen_tolerance)


def _best_score(prev_pts, next_pts, starts, depth: np.ndarray, K: Intrinsics, config: UpdateConfig
                ) -> tuple[np.ndarray, float]:
    """The best (transform, step score) of :func:`_score` started from each of ``starts`` (4×4 motions; the first
    of equal scores)."""
    return max((_score(prev_pts, next_pts, T, depth, K, config) for T in starts), key=lambda fit: fit[1])


# -- the steps --------------------------------------------------------------------------------------------------
def track_layers(belief: B.FactoredBelief) -> list[np.ndarray]:
    """Object indices in layers of disjoint masks: layer 0 holds the confident objects and every region's
    hypothesis 0, layer j the objects of hypothesis j not in an earlier layer. Alternative hypotheses cover the
    same pixels, and a tracker gives each pixel to one object, so each layer is tracked on its own."""
    valid = np.asarray(belief.object_valid)
    layers = [list(np.flatnonzero(valid & np.asarray(belief.confident)))]
    seen = set(layers[0])
    for r in np.flatnonzero(np.asarray(belief.region_valid)):
        for j, objs in enumerate(belief.region_hypotheses(int(r))):
            while len(layers) <= j:
                layers.append([])
            new = [o for o in objs if o not in seen]
            layers[j] += new
            seen.update(new)
    rest = [o for o in np.flatnonzero(valid) if o not in seen]  # objects of no hypothesis (kept, tracked too)
    if rest:
        layers.append(rest)
    return [np.array(sorted(int(o) for o in layer), np.int64) for layer in layers if layer]


def _concat_tracks(results: list[TrackResult]) -> TrackResult:
    """One result over all layers: per-object fields concatenated, the flow (shared) from the first."""
    fields = {f.name: (results[0].flow if f.name == "flow" else np.concatenate([getattr(r, f.name) for r in results]))
              for f in dataclasses.fields(TrackResult)}
    return TrackResult(**fields)


def track_step(tracker=None) -> UpdateStep:
    """Track every valid object's mask from t−1 to t, confident ones too, layer by layer (:func:`track_layers`;
    ``tracker``: a :class:`~eos_pomdp.tracking.MaskTracker`)."""
    tracker = tracker or FlowTracker()

    def fn(ctx: UpdateContext) -> UpdateContext:
        masks = np.asarray(ctx.belief.masks)
        layers = track_layers(ctx.belief)
        if not layers:
            empty = np.zeros((0,) + masks.shape[1:], bool)
            return ctx.replace(tracked=np.zeros(0, np.int64), track=tracker.track(
                ctx.prev_rgb, ctx.prev_depth, ctx.rgb, ctx.depth, ctx.K, empty))
        results = [tracker.track(ctx.prev_rgb, ctx.prev_depth, ctx.rgb, ctx.depth, ctx.K, masks[layer])
                   for layer in layers]
        return ctx.replace(tracked=np.concatenate(layers), track=_concat_tracks(results))

    return UpdateStep("track", fn)


def register_step(config: UpdateConfig) -> UpdateStep:
    """Step scores, displacement weights and refined transforms of every tracked object."""

    def fn(ctx: UpdateContext) -> UpdateContext:
        O = ctx.belief.config.max_objects
        transforms, scores, weights = np.tile(np.eye(4), (O, 1, 1)), np.zeros(O), np.zeros(O)
        tr = ctx.track
        prev_masks = np.asarray(ctx.belief.masks)
        for k, i in enumerate(ctx.tracked):
            moved = _flow_displacement(prev_masks[i], ctx.prev_depth, ctx.depth, ctx.K, tr.flow)
            if moved < config.min_displacement and not tr.moved[k]:
                continue  # no information: score 0 with weight 0
            prev_pts = _camera_points(ctx.belief, i)
            next_pts = backproject(ctx.depth, ctx.K, tr.masks_next[k])
            transforms[i], scores[i] = _score(prev_pts, next_pts, tr.transforms[k], ctx.depth, ctx.K, config)
            weights[i] = max(moved, float(np.linalg.norm(apply_transform(transforms[i], prev_pts) - prev_pts,
                                                         axis=1).mean()) if len(prev_pts) else 0.0)
        return ctx.replace(transforms=transforms, scores=scores, weights=weights)

    return UpdateStep("register", fn)


def _add_split(belief: B.FactoredBelief, whole: int, parts: list[int], odds: float) -> B.FactoredBelief:
    """Add hypothesis 'whole → parts' beside every hypothesis holding ``whole``, ``odds`` times as probable as its
    parent (the evidence for the split is in the scores; the odds say that UncOS did not read it so); a confident
    ``whole`` opens a region ``[[whole], parts]`` with weights 1 : ``odds``. Raises :class:`CapacityError` when no
    hypothesis had room (the parts would be objects of no world)."""
    if bool(belief.confident[whole]):
        return B.add_region(belief, [[whole], parts], [1 / (1 + odds), odds / (1 + odds)])[0]
    proposed = False
    for r in np.flatnonzero(np.asarray(belief.region_valid)):
        for j, objs in belief.hypothesis_slots(int(r)):
            if whole in objs:
                w = odds * float(np.exp(belief.log_weight[r, j]))
                new = [o for o in objs if o != whole] + parts
                try:
                    belief = B.add_hypothesis(belief, int(r), new, min(max(w / (1 + w), 1e-6), 1 - 1e-6))
                    proposed = True
                except CapacityError:
                    pass  # the region is full: this split stays unproposed there
    if not proposed:
        raise CapacityError(f"no region holding object {whole} has room for its split")
    return belief


def _known(parts: np.ndarray, tracked: np.ndarray, iou: float) -> bool:
    """Whether every part (k×H×W) already is a tracked object (IoU >= ``iou`` with one of ``tracked`` N×H×W): the
    split is then already a hypothesis of the belief."""
    if not len(tracked):
        return False
    inter = np.einsum("khw,nhw->kn", parts.astype(np.float32), tracked.astype(np.float32))
    union = parts.sum((1, 2))[:, None] + tracked.sum((1, 2))[None] - inter
    return bool(((inter / np.maximum(union, 1)) >= iou).any(axis=1).all())


def split_step(config: UpdateConfig, tracker=None) -> UpdateStep:
    """Split objects that moved non-rigidly; add the parts (tracked to t, scored) and the split hypotheses."""
    tracker = tracker or FlowTracker()

    def fn(ctx: UpdateContext) -> UpdateContext:
        b, tr = ctx.belief, ctx.track
        prev_masks = np.asarray(ctx.prior.masks)
        scores, weights, transforms = ctx.scores.copy(), ctx.weights.copy(), ctx.transforms.copy()
        splits = []
        for k, i in enumerate(ctx.tracked):
            # The trigger is the flow's rigidity (the share of the object's correspondences one rigid motion
            # explains): the registration's inlier fraction also drops with self-occlusion of a rigid object.
            if weights[i] <= 0 or not tr.inlier_fraction[k] < config.split_below:  # NaN: the flow failed, no trigger
                continue
            split = split_mask_by_motion(prev_masks[i], ctx.prev_depth, ctx.depth, ctx.K, tr.flow, tr.transforms[k],
                                         config=config.motion)
            if split is None:
                continue
            parts_prev = np.stack([split.follows, split.rest])
            pt = tracker.track(ctx.prev_rgb, ctx.prev_depth, ctx.rgb, ctx.depth, ctx.K, parts_prev)
            next_pts = [backproject(ctx.depth, ctx.K, m) for m in pt.masks_next]
            if any(len(p) < config.motion.min_points for p in next_pts) or _known(pt.masks_next, tr.masks_next,
                                                                                  config.split_known_iou):
                continue
            parts = []  # (points at t−1, transform, step score, displacement) of each part; displacement 0: unmoved
            for m_prev, p_next, T in zip(parts_prev, next_pts, pt.transforms):
                moved = _flow_displacement(m_prev, ctx.prev_depth, ctx.depth, ctx.K, tr.flow)
                if moved < config.min_displacement:
                    parts.append((None, np.eye(4), 0.0, 0.0))
                    continue
                p_prev = backproject(ctx.prev_depth, ctx.K, m_prev)
                parts.append((p_prev, *_score(p_prev, p_next, T, ctx.depth, ctx.K, config), moved))
            moved_parts = [part for part in parts if part[3] > 0]
            # The whole's registration started from flow that one rigid motion did not explain; started from a
            # part's motion it may find a better one: the whole moved by the best of them.
            whole_prev, whole_next = _camera_points(b, int(i)), backproject(ctx.depth, ctx.K, tr.masks_next[k])
            if moved_parts:
                T, s = _best_score(whole_prev, whole_next, [T for _, T, _, _ in moved_parts], ctx.depth, ctx.K, config)
                if s > scores[i]:
                    transforms[i], scores[i] = T, s
            # Of each moved part: its step score under its own motion less that under the whole's.
            gains = [s - seen_agreement(p, transforms[i], ctx.depth, ctx.K, config.seen_tolerance)
                     for p, _, s, _ in moved_parts]
            # Two parts always fit at least as well as their whole: the split must explain some part clearly
            # better than the whole's motion does.
            if max(gains, default=0.0) < config.split_gain:
                continue
            try:
                added, idx = B.add_objects(b, [_to_table(b, p) for p in next_pts], pt.masks_next)
                b = _add_split(added, int(i), [int(j) for j in idx], config.split_odds)
            except CapacityError:
                continue  # no room: the parts are not added (objects of no world would only hide foreground)
            # The whole, as its hypotheses claim it, is both parts where they are now.
            pts, pvalid = B.subsample_points(_to_table(b, np.concatenate(next_pts)), b.config.points_per_object)
            b = B.replace_object(b, int(i), points=pts, point_valid=pvalid, mask=pt.masks_next.any(axis=0))
            for j, (_, T, s, moved) in zip(idx, parts):
                transforms[j], scores[j], weights[j] = T, s, moved
            splits.append((int(i), int(idx[0]), int(idx[1])))
        return ctx.replace(belief=b, scores=scores, weights=weights, transforms=transforms, splits=tuple(splits))

    return UpdateStep("split", fn)


def _unit_readings(belief: B.FactoredBelief, o: int) -> tuple[int | None, list[tuple[list[int], float]]] | None:
    """(region, [(objects, weight)]) of the unit of the belief that holds object ``o``: its region and the region's
    readings, or for a confident object (region None) the one reading ``[o]``; None when nothing holds it."""
    if bool(belief.confident[o]):
        return None, [([o], 1.0)]
    held = (np.asarray(belief.members) == o).any(axis=(1, 2)) & np.asarray(belief.region_valid)
    if not held.any():
        return None
    r = int(np.flatnonzero(held)[0])
    lw = np.asarray(belief.log_weight[r], np.float64)
    return r, [(objs, float(np.exp(lw[j]))) for j, objs in belief.hypothesis_slots(r)]


def joined_readings(first: list[tuple[list[int], float]], second: list[tuple[list[int], float]], a: int, b: int,
                    ab: int, odds: float, config: B.BeliefConfig) -> list[tuple[list[int], float]]:
    """The readings of two units joined into one region: every pair of their readings side by side (weights
    multiplied), and beside each pair that holds piece ``a`` and piece ``b`` the reading with both as one object
    ``ab``, ``odds`` times as probable. Readings of more than ``max_parts`` objects are left out, and the
    ``max_hypotheses`` most probable are kept."""
    out = []
    for objs_a, wa in first:
        for objs_b, wb in second:
            out.append((objs_a + objs_b, wa * wb))
            if a in objs_a and b in objs_b:
                out.append(([o for o in objs_a + objs_b if o not in (a, b)] + [ab], odds * wa * wb))
    out = [(objs, w) for objs, w in out if len(objs) <= config.max_parts]
    return sorted(out, key=lambda reading: -reading[1])[: config.max_hypotheses]


def convex_share(mask: np.ndarray, px: int = 1) -> float:
    """The share of a mask's convex hull that lies within ``px`` pixels of the mask: 1 for a convex shape, whatever a
    pixel of fraying along its edges and seams (a tracked mask's), less for two objects side by side (an L of three
    quarters of a box: 0.89); 0 for an empty mask."""
    if not mask.any():
        return 0.0
    hull = convex_hull_image(mask)
    near = cv2.dilate(mask.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * px + 1,) * 2)) > 0
    return float((hull & near).sum() / hull.sum())


def join_step(config: UpdateConfig) -> UpdateStep:
    """Join two units of the belief whose pieces a push moved as one (the module docstring, step 4): touching
    objects of the most likely world at t−1, each of another region or confident, that both moved
    ``comotion_min_move`` or more as one rigid body (:func:`_moved_as_one`) and whose masks' union is convex
    (:func:`convex_share` ``join_convexity`` or more, at t−1 or at t). Their object at t is both pieces' points
    moved by the better of their two motions (registered again), fused with the points under both tracked masks;
    the two units become one region of :func:`joined_readings` at ``join_odds``."""

    def fn(ctx: UpdateContext) -> UpdateContext:
        b = ctx.belief
        scores, weights, transforms = ctx.scores.copy(), ctx.weights.copy(), ctx.transforms.copy()
        row = {int(i): k for k, i in enumerate(ctx.tracked)}
        split = {whole for whole, _, _ in ctx.splits}  # at t already, and in a new reading of its own
        active = [int(o) for o in np.flatnonzero(np.asarray(B.most_likely(ctx.prior).active))
                  if o in row and o not in split and weights[o] >= config.comotion_min_move]
        if len(active) < 2:
            return ctx
        prior_masks = np.asarray(ctx.prior.masks)
        touching = _touching(prior_masks[active])
        joins = []
        for p, q in zip(*np.nonzero(np.triu(touching, 1))):
            pa, pb = active[p], active[q]
            units = _unit_readings(b, pa), _unit_readings(b, pb)
            if None in units or (units[0][0] is not None and units[0][0] == units[1][0]):
                continue  # one unit (its readings already say whether the two are one object), or a piece dropped
            (ra, first), (rb, second) = units
            mask = ctx.track.masks_next[row[pa]] | ctx.track.masks_next[row[pb]]
            before = prior_masks[pa] | prior_masks[pb]
            if (max(convex_share(mask), convex_share(before)) < config.join_convexity
                    or not _moved_as_one(ctx, config, pa, pb, _motion_gap(ctx, pa, pb))):
                continue
            prev = np.concatenate([_camera_points(b, pa), _camera_points(b, pb)])
            seen = backproject(ctx.depth, ctx.K, mask)
            T, s = _best_score(prev, seen, transforms[[pa, pb]], ctx.depth, ctx.K, config)
            fused = fuse_points(apply_transform(T, prev), seen, 4 * b.config.points_per_object, config.seed,
                                voxel_size=config.fuse_voxel)
            try:
                added, (ab,) = B.add_objects(b, [_to_table(b, fused)], mask[None])
                readings = joined_readings(first, second, pa, pb, int(ab), config.join_odds, b.config)
                if not any(int(ab) in objs for objs, _ in readings):
                    continue  # no room for the joined reading
                added, _ = B.join_regions(added, [r for r in (ra, rb) if r is not None], *zip(*readings))
            except CapacityError:
                continue
            # UncOS never made one object of the two pieces (it put them in two units): the look counted so far
            perceived = np.array(added.perceived)
            perceived[ab] = 0.0
            b = added.replace(perceived=jnp.asarray(perceived))
            transforms[ab], scores[ab], weights[ab] = T, s, max(weights[pa], weights[pb])
            joins.append((pa, pb, int(ab)))
        return ctx.replace(belief=b, scores=scores, weights=weights, transforms=transforms, joins=tuple(joins))

    return UpdateStep("join", fn)


def wholeness_step() -> UpdateStep:
    """Record the step scores with their displacement weights (the paper's weighted average)."""

    def fn(ctx: UpdateContext) -> UpdateContext:
        b, info = B.update_wholeness(ctx.belief, np.asarray(ctx.scores, np.float32), np.asarray(ctx.weights, np.float32))
        return ctx.replace(belief=b, wholeness=info)

    return UpdateStep("wholeness", fn)


def _touching(masks: np.ndarray, px: int = 2) -> np.ndarray:
    """(N, N) bool: masks within ``px`` pixels of each other (diagonal False)."""
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * px + 1,) * 2)
    grown = np.stack([cv2.dilate(m.astype(np.uint8), k) > 0 for m in masks]) if len(masks) else masks
    near = intersections(grown, masks) > 0
    near = near | near.T
    np.fill_diagonal(near, False)
    return near


def _pixel_shares(size: np.ndarray, objs) -> np.ndarray:
    """a_o: each of a hypothesis' objects' share of its pixels (``size``: every object's pixel count, at least 1;
    the parts of a split cover what the whole covered)."""
    return size[objs] / size[objs].sum()


def coherence_log_likelihoods(ctx: UpdateContext, config: UpdateConfig) -> np.ndarray:
    """(R, Hmax) log-likelihood of the observed motion under each hypothesis (the module docstring, step 7)."""
    b = ctx.belief
    R, Hm = np.asarray(b.hyp_valid).shape
    table = np.zeros((R, Hm))
    masks = np.asarray(b.masks)
    moved = ctx.weights > 0
    size = np.maximum(areas(masks), 1).astype(np.float64)
    for r in np.flatnonzero(np.asarray(b.region_valid)):
        for j, objs in b.hypothesis_slots(int(r)):
            objs = np.asarray(objs, np.int64)
            if not moved[objs].any():
                continue
            share = _pixel_shares(size, objs)
            log_s = np.log(np.clip(ctx.scores[objs], 1e-3, 1.0))
            ll = config.rigid_gain * float(np.sum(np.where(moved[objs], share * log_s, 0.0)))
            far = ctx.weights[objs] >= config.comotion_min_move
            apart = 0.0  # the lowest moved step score of the best touching pair that moved apart
            pairs = zip(*np.nonzero(np.triu(_touching(masks[objs]), 1))) if far.any() else ()
            for a, c in pairs:
                pair = objs[[a, c]]
                if not far[[a, c]].any():
                    continue
                gap = _motion_gap(ctx, int(pair[0]), int(pair[1]))
                if far[[a, c]].all() and _moved_as_one(ctx, config, int(pair[0]), int(pair[1]), gap):
                    ll -= config.comotion_cost
                elif gap >= max(config.separation_gap, config.separation_share * ctx.weights[pair].max()):
                    apart = max(apart, min(ctx.scores[o] for o in pair if moved[o]))
            ll += config.separation_gain * apart
            table[r, j] = ll
    return table


def _motion_gap(ctx: UpdateContext, a: int, c: int) -> float:
    """Mean distance (m) between where the motions of objects ``a`` and ``c`` put their points (at t, camera frame):
    0 when one rigid motion moved both."""
    pts = np.concatenate([_camera_points(ctx.belief, a), _camera_points(ctx.belief, c)])
    if not len(pts):
        return np.inf
    relative = ctx.transforms[a] @ np.linalg.inv(ctx.transforms[c])
    return float(np.linalg.norm(apply_transform(relative, pts) - pts, axis=1).mean())


def _moved_as_one(ctx: UpdateContext, config: UpdateConfig, a: int, c: int, gap: float) -> bool:
    """Did one rigid motion move objects ``a`` and ``c``? Their motions put their points at most
    ``comotion_tolerance`` apart (``gap``, :func:`_motion_gap`), or one's motion explains the other's points at t−1
    as well as the other's own motion does, less ``comotion_cross`` (step scores: the smaller part of one object
    registers on its own to a motion a centimetre or two off, which its neighbour's motion corrects)."""
    if gap <= config.comotion_tolerance:
        return True
    if config.comotion_cross is None:
        return False
    before = np.asarray(ctx.prior.object_valid)
    for mover, other in ((a, c), (c, a)):
        if before[other] and ctx.scores[other] > 0:
            seen = seen_agreement(_camera_points(ctx.prior, other), ctx.transforms[mover], ctx.depth, ctx.K,
                                  config.seen_tolerance)
            if seen >= ctx.scores[other] - config.comotion_cross:
                return True
    return False


def coherence_step(config: UpdateConfig) -> UpdateStep:
    """Reweight the hypotheses by :func:`coherence_log_likelihoods` (after ``fuse``: objects' points at t)."""

    def fn(ctx: UpdateContext) -> UpdateContext:
        if not ctx.belief.num_regions or not (ctx.weights > 0).any():
            return ctx
        table = coherence_log_likelihoods(ctx, config)
        b, info = B.reweight(ctx.belief, table)
        return ctx.replace(belief=b, reweight=info, coherence=table)

    return UpdateStep("coherence", fn)


def fuse_step(config: UpdateConfig) -> UpdateStep:
    """η^t = T·η^{t−1} ∪ points under the tracked mask, and the tracked masks, for every tracked object."""

    def fn(ctx: UpdateContext) -> UpdateContext:
        b = ctx.belief
        P = b.config.points_per_object
        points, pvalid, masks = np.array(b.points), np.array(b.point_valid), np.array(b.masks)
        split = {whole for whole, _, _ in ctx.splits}  # already at t: the union of its parts (split step)
        for k, i in enumerate(ctx.tracked):
            if i in split:
                continue
            mask = ctx.track.masks_next[k]
            new = backproject(ctx.depth, ctx.K, mask)
            moved = apply_transform(ctx.transforms[i], _camera_points(b, i))
            rigid = ctx.weights[i] <= 0 or ctx.scores[i] >= config.split_below
            if rigid or len(new) < 4:
                fused = fuse_points(moved, new, 4 * P, config.seed, voxel_size=config.fuse_voxel)
            else:  # did not move as one body: its old points are not where T puts them
                fused = new
            points[i], pvalid[i] = B.subsample_points(_to_table(b, fused), P)
            masks[i] = mask
        return ctx.replace(belief=B.refresh_region_areas(
            b.replace(points=jnp.asarray(points), point_valid=jnp.asarray(pvalid), masks=jnp.asarray(masks))))

    return UpdateStep("fuse", fn)


def likelihood_step(config: UpdateConfig, planner: PlannerConfig = PlannerConfig()) -> UpdateStep:
    """Reweight hypotheses by the likelihood of the observed depth under each world's simulated push outcome."""

    def fn(ctx: UpdateContext) -> UpdateContext:
        if ctx.push is None or not ctx.prior.num_regions:
            return ctx
        try:
            pred: WorldPrediction = predict_push(ctx.prior, ctx.push, planner, depth=ctx.prev_depth)
        except (EmptySceneError, InputError):  # nothing to simulate, or an object too thin to reconstruct
            return ctx
        h, w = pred.depth.shape[1:]
        observed, _ = downsample_depth(ctx.depth, ctx.K, (h, w), mode=config.likelihood_pool)
        previous, _ = downsample_depth(ctx.prev_depth, ctx.K, (h, w), mode=config.likelihood_pool)
        expected = pred.expected_observation(previous, config.likelihood_change)
        ll = world_log_likelihoods(observed, expected, config=config.likelihood)
        table = hypothesis_log_likelihoods(ctx.prior, pred, ll)
        b, info = B.reweight(ctx.belief, table)
        return ctx.replace(belief=b, reweight=info, log_likelihood=table)

    return UpdateStep("likelihood", fn)


def _foreground(ctx: UpdateContext, config: UpdateConfig) -> np.ndarray:
    """H×W bool: the pixels at t whose point lies more than ``reveal_height`` above the table (``ctx.foreground``
    when ``perceive`` has set it)."""
    if ctx.foreground is not None:
        return ctx.foreground
    fg = ctx.depth > 0
    fg[fg] = _to_table(ctx.belief, backproject(ctx.depth, ctx.K))[:, 2] > config.reveal_height  # same pixel order
    return fg


def _unexplained(ctx: UpdateContext, config: UpdateConfig) -> np.ndarray:
    """H×W bool: foreground at t (points above the table) that no dilated tracked mask covers."""
    b = ctx.belief
    H, W = ctx.depth.shape
    fg = _foreground(ctx, config)
    known = np.asarray(b.masks)[np.asarray(b.object_valid)].any(axis=0)
    r = config.reveal_margin_px
    if r:
        known = cv2.dilate(known.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1,) * 2)) > 0
    left = (fg & ~known).astype(np.uint8)
    left = cv2.morphologyEx(left, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(left, connectivity=8)
    big = np.flatnonzero(stats[:, cv2.CC_STAT_AREA] >= config.reveal_min_area * H * W)
    return np.isin(labels, big[big > 0])


def perceive_step(config: UpdateConfig, segment: Callable[..., SegmentationHypotheses]) -> UpdateStep:
    """UncOS on the frame at t: ``segment(rgb, depth, K, seed=)`` → ``ctx.fresh``; its foreground (points above the
    table) → ``ctx.foreground``."""

    def fn(ctx: UpdateContext) -> UpdateContext:
        return ctx.replace(fresh=segment(ctx.rgb, ctx.depth, ctx.K, seed=config.seed),
                           foreground=_foreground(ctx, config))

    return UpdateStep("perceive", fn)


def _fresh_masks(seg: SegmentationHypotheses) -> np.ndarray:
    """Every mask of a segmentation result (confident ones and those of every hypothesis), N×H×W bool."""
    masks = list(seg.confident) + [m for region in seg.regions for h in region.hypotheses for m in h.masks]
    return np.stack(masks).astype(bool) if masks else np.zeros((0,) + tuple(seg.shape), bool)


def copresent(belief: B.FactoredBelief, objects: np.ndarray) -> np.ndarray:
    """(N, N) bool over ``objects``: the two can be objects of one world — either is confident, they lie in
    different regions, or one hypothesis holds both (diagonal False)."""
    confident = np.asarray(belief.confident)[objects]
    region = np.full(len(objects), -1)
    together = np.zeros((len(objects), len(objects)), bool)
    where = {int(o): k for k, o in enumerate(objects)}
    for r in np.flatnonzero(np.asarray(belief.region_valid)):
        for objs in belief.region_hypotheses(int(r)):
            idx = [where[o] for o in objs if o in where]
            region[idx] = r
            together[np.ix_(idx, idx)] = True
    out = confident[:, None] | confident[None] | (region[:, None] != region[None]) | together
    np.fill_diagonal(out, False)
    return out


def refresh_step(config: UpdateConfig) -> UpdateStep:
    """Replace each valid object's mask by the fresh mask (``ctx.fresh``) it overlaps with IoU >= ``refresh_iou``
    or that covers ``refresh_cover`` of it, the best such one by IoU that covers at most ``refresh_overlap`` of any
    object that can be in its world (of the pixels that object does not share with this one)."""

    def fn(ctx: UpdateContext) -> UpdateContext:
        fresh = _fresh_masks(ctx.fresh)
        b = ctx.belief
        objects = np.flatnonzero(np.asarray(b.object_valid))
        if not len(fresh) or not len(objects):
            return ctx
        masks = np.array(b.masks)
        mine = masks[objects]
        size = np.maximum(areas(mine), 1)[:, None]
        iou = iou_matrix(mine, fresh)
        # share of each object (rows) that each fresh mask (columns) covers; a fresh mask that takes over too much
        # of an object that can share a world with object k is not object k
        covered = intersections(mine, fresh) / size
        neighbour = copresent(b, objects)
        # ... counting only the neighbour's pixels that object k does not hold too: where two objects of one world
        # overlap, one tracked mask drifted onto the other, and the fresh mask may settle whose the pixels are
        taken = np.broadcast_to(covered[None], (len(objects),) + covered.shape).copy()  # [k, neighbour, fresh]
        k, n = np.nonzero(neighbour & (intersections(mine, mine) > 0))
        if len(k):
            taken[k, n] -= intersections(mine[k] & mine[n], fresh) / size[n]
        takes = (neighbour[:, :, None] & (taken > config.refresh_overlap)).any(axis=1)
        ok = iou >= config.refresh_iou
        if config.refresh_cover is not None:
            # an object's own foreground: its pixels above the table that no object of its worlds claims; a fresh
            # mask that leaves out more of it than 1 − refresh_cover is a part of the object, not the object
            flat = mine.reshape(len(objects), -1).astype(np.float32)
            claimed = (neighbour.astype(np.float32) @ flat > 0).reshape(mine.shape)
            own = mine & _foreground(ctx, config)[None] & ~claimed
            dropped = (areas(own)[:, None] - intersections(own, fresh)) / size
            ok = (ok | (covered >= config.refresh_cover)) & (dropped <= 1 - config.refresh_cover)
        iou = np.where(takes | ~ok, -1.0, iou)
        best = iou.argmax(axis=1)
        take = iou[np.arange(len(objects)), best] >= 0
        masks[objects[take]] = fresh[best[take]]
        return ctx.replace(belief=B.refresh_region_areas(b.replace(masks=jnp.asarray(masks))),
                           refreshed=tuple(int(i) for i in objects[take]))

    return UpdateStep("refresh", fn)


def same_reading(masks: np.ndarray, a: list[int], b: list[int], iou: float) -> bool:
    """Hypotheses ``a`` and ``b`` (object indices into ``masks``) read their pixels alike: as many objects, matched
    one to one (:func:`scipy.optimize.linear_sum_assignment`) with mask IoU ``iou`` or more."""
    if len(a) != len(b):
        return False
    m = iou_matrix(masks[a], masks[b])
    rows, cols = linear_sum_assignment(-m)
    return bool((m[rows, cols] >= iou).all())


def merge_step(config: UpdateConfig) -> UpdateStep:
    """Merge the hypotheses of a region that read it alike (:func:`same_reading`) into the more probable one."""

    def fn(ctx: UpdateContext) -> UpdateContext:
        b = ctx.belief
        masks = np.asarray(b.masks)
        merged = []
        for r in np.flatnonzero(np.asarray(b.region_valid)):
            r = int(r)
            while bool(b.region_valid[r]):
                lw = np.asarray(b.log_weight[r])
                hyps = b.hypothesis_slots(r)
                pair = next(((i, j) for k, (i, hi) in enumerate(hyps) for j, hj in hyps[k + 1:]
                             if same_reading(masks, hi, hj, config.merge_iou)), None)
                if pair is None:
                    break
                keep, drop = pair if lw[pair[0]] >= lw[pair[1]] else pair[::-1]
                b = B.merge_hypotheses(b, r, keep, drop)
                merged.append((r, keep, drop))
        return ctx.replace(belief=b, merged=tuple(merged))

    return UpdateStep("merge", fn)


def fresh_object_probabilities(masks: np.ndarray, seg: SegmentationHypotheses, iou: float) -> np.ndarray:
    """(N,) for each of ``masks`` (N×H×W), the probability that segmentation ``seg`` makes an object of it: 1 where a
    confident mask of ``seg`` matches it with IoU ``iou`` or more, else the largest over ``seg``'s regions of the
    summed (normalised) weight of the readings that hold a matching mask; 0 where nothing matches."""
    p = np.zeros(len(masks))
    readings = [h.masks for region in seg.regions for h in region.hypotheses]
    if not len(masks) or not (len(seg.confident) or readings):
        return p
    match = iou_matrix(masks, np.concatenate([seg.confident.reshape(-1, *masks.shape[1:])] + readings)) >= iou
    n = len(seg.confident)
    p[match[:, :n].any(axis=1)] = 1.0
    for region in seg.regions:
        w = region.weights / region.weights.sum()
        held = []
        for h in region.hypotheses:
            held.append(match[:, n:n + h.num_objects].any(axis=1))
            n += h.num_objects
        p = np.maximum(p, np.stack(held, axis=1) @ w)
    return p


def _fresh_probabilities(ctx: UpdateContext, config: UpdateConfig) -> np.ndarray:
    """(O,) :func:`fresh_object_probabilities` of the belief's valid objects under ``ctx.fresh`` (NaN for empty
    slots)."""
    b = ctx.belief
    valid = np.flatnonzero(np.asarray(b.object_valid))
    p = np.full(b.config.max_objects, np.nan)
    p[valid] = fresh_object_probabilities(np.asarray(b.masks)[valid], ctx.fresh, config.fresh_iou)
    return p


def fresh_log_likelihoods(ctx: UpdateContext, config: UpdateConfig, p: np.ndarray | None = None) -> np.ndarray:
    """(R, Hmax) log-likelihood of UncOS's new look at the frame at t, against the look counted before, under each
    hypothesis of a region a push moved (the module docstring, step 12). ``p``: :func:`_fresh_probabilities`, if
    already computed."""
    b = ctx.belief
    R, Hm = np.asarray(b.hyp_valid).shape
    table = np.zeros((R, Hm))
    p = _fresh_probabilities(ctx, config) if p is None else p
    before = np.asarray(b.perceived, np.float64)
    before = np.where(np.isnan(before), p, before)  # an object no look has counted yet: nothing changed
    q = lambda x: np.log(config.fresh_floor + (1.0 - config.fresh_floor) * np.nan_to_num(x))  # noqa: E731
    log_ratio = q(p) - q(before)
    size = np.maximum(areas(np.asarray(b.masks)), 1).astype(np.float64)
    moved = ctx.weights > 0
    for r in np.flatnonzero(np.asarray(b.region_valid)):
        slots = b.hypothesis_slots(int(r))
        if not any(moved[objs].any() for _, objs in slots):
            continue
        for j, objs in slots:
            table[r, j] = config.fresh_gain * float(np.sum(_pixel_shares(size, objs) * log_ratio[objs]))
    return table


def fresh_step(config: UpdateConfig) -> UpdateStep:
    """Reweight the hypotheses of moved regions by :func:`fresh_log_likelihoods` (after ``refresh``: masks at t) and
    keep the new look as every object's ``perceived``."""

    def fn(ctx: UpdateContext) -> UpdateContext:
        if ctx.fresh is None:
            return ctx
        b, info, table = ctx.belief, ctx.reweight, None
        p = _fresh_probabilities(ctx, config)
        if b.num_regions and ctx.weights is not None and (ctx.weights > 0).any():
            table = fresh_log_likelihoods(ctx, config, p)
            b, info = B.reweight(b, table)
        b = b.replace(perceived=jnp.asarray(p, jnp.float32))
        return ctx.replace(belief=b, reweight=info, fresh_evidence=table)

    return UpdateStep("fresh", fn)


def coverage_log_likelihoods(ctx: UpdateContext, config: UpdateConfig) -> np.ndarray:
    """(R, Hmax) log-likelihood of the foreground at t under each hypothesis (the module docstring, step 13):
    −``coverage_cost`` times the share of its region's foreground (what any of the region's hypotheses covers and no
    object outside the region holds) that the hypothesis' objects leave uncovered, beyond ``coverage_tolerance``."""
    b = ctx.belief
    table = np.zeros(np.asarray(b.hyp_valid).shape)
    masks = np.asarray(b.masks) & _foreground(ctx, config)[None]
    valid = np.asarray(b.object_valid)
    for r in np.flatnonzero(np.asarray(b.region_valid)):
        cols, hyps = np.flatnonzero(np.asarray(b.hyp_valid[r])), b.region_hypotheses(int(r))
        outside = masks[valid & ~np.isin(np.arange(len(valid)), sum(hyps, []))].any(axis=0)
        cover = np.stack([masks[objs].any(axis=0) for objs in hyps]) & ~outside
        whole = cover.any(axis=0).sum()
        if len(cols) > 1 and whole:
            missing = 1.0 - cover.sum(axis=(1, 2)) / whole
            table[r, cols] = -config.coverage_cost * np.maximum(missing - config.coverage_tolerance, 0.0)
    return table


def coverage_step(config: UpdateConfig) -> UpdateStep:
    """Reweight the hypotheses by :func:`coverage_log_likelihoods` (after ``refresh``: the masks at t)."""

    def fn(ctx: UpdateContext) -> UpdateContext:
        if not ctx.belief.num_regions:
            return ctx
        table = coverage_log_likelihoods(ctx, config)
        b, info = B.reweight(ctx.belief, table)
        return ctx.replace(belief=b, reweight=info, coverage=table)

    return UpdateStep("coverage", fn)


def _colour_change(ctx: UpdateContext) -> np.ndarray:
    """(O,) how far (chromaticity units, :func:`~eos_pomdp.perception.hierarchy.colour_features`) the mean colour under
    each moved object's mask at t lies from that under its mask at t−1; 0 for unmoved or empty masks."""
    before, after = np.asarray(ctx.prior.masks), np.asarray(ctx.belief.masks)
    out = np.zeros(len(after))
    moved = np.flatnonzero((ctx.weights > 0) & (areas(before) > 0) & (areas(after) > 0))
    if len(moved):
        was, now = colour_features(ctx.prev_rgb)[..., 1:], colour_features(ctx.rgb)[..., 1:]
        for i in moved:
            out[i] = np.linalg.norm(was[before[i]].mean(axis=0) - now[after[i]].mean(axis=0))
    return out


def forget_step(config: UpdateConfig) -> UpdateStep:
    """Remove what tracking lost (the module docstring, step 14): the regions holding a lost object of the
    most likely world, and lost confident objects."""

    def fn(ctx: UpdateContext) -> UpdateContext:
        b = ctx.belief
        active = np.asarray(B.most_likely(b).active)
        exempt = set(ctx.refreshed) | {whole for whole, _, _ in ctx.splits}
        gone = (ctx.weights > 0) & (ctx.scores < config.lost_score)
        if config.lost_foreground is not None:
            # the share of each mask on foreground that no other object of the most likely world claims (an
            # object of that world claims its own pixels: once is alone)
            masks = np.asarray(b.masks)
            alone = _foreground(ctx, config) & (masks[active].sum(axis=0) <= 1)
            held = intersections(masks, alone[None])[:, 0] / np.maximum(areas(masks), 1)
            gone |= held < config.lost_foreground
        if config.lost_colour is not None:
            gone |= _colour_change(ctx) > config.lost_colour
        lost = [int(o) for o in np.flatnonzero(active & gone) if int(o) not in exempt]
        if not lost:
            return ctx
        confident = np.asarray(b.confident)
        objects = tuple(o for o in lost if confident[o])
        members = np.asarray(b.members)
        regions = tuple(int(r) for r in np.flatnonzero(np.asarray(b.region_valid)) if np.isin(lost, members[r]).any())
        return ctx.replace(belief=B.remove(b, objects=objects, regions=regions), forgotten=(objects, regions))

    return UpdateStep("forget", fn)


def reveal_step(config: UpdateConfig) -> UpdateStep:
    """Add what UncOS at t (``ctx.fresh``) finds on foreground no tracked object explains: confident masks as
    confident objects, its regions as new regions; and its confident masks that touch no tracked object. A region
    keeps the readings whose every mask fits (touches that foreground and lies at most ``reveal_overlap`` on
    tracked objects), their weights renormalised; a region left with one reading adds its objects as confident.
    (Seed 0 scene 6 of a planner variant: a push scattered a region of three objects, ``forget`` dropped it, and
    UncOS's fresh region there had two readings that also claimed a tracked neighbour, which used to reject the
    whole region, so the three objects left the answer.)"""

    def fn(ctx: UpdateContext) -> UpdateContext:
        area = _unexplained(ctx, config)
        seg = ctx.fresh
        b = ctx.belief
        known = np.asarray(b.masks)[np.asarray(b.object_valid)].any(axis=0)

        def fits(m):
            n = m.sum()
            return n and (m & area).any() and (m & known).sum() <= config.reveal_overlap * n

        conf = [m for m in seg.confident if fits(m) or (m.any() and not (m & known).any())]
        if not conf and not area.any():
            return ctx
        added = []
        try:
            if conf:
                b, idx = B.add_objects(b, [_to_table(b, backproject(ctx.depth, ctx.K, m)) for m in conf], np.stack(conf),
                                       confident=True)
                added += [int(j) for j in idx]
            for region in seg.regions:  # the readings consistent with the tracked objects; one left: confident
                kept = [h for h in region.hypotheses if all(fits(m) for m in h.masks)]
                hyps = []
                for h in kept:
                    b, idx = B.add_objects(b, [_to_table(b, backproject(ctx.depth, ctx.K, m)) for m in h.masks],
                                           np.asarray(h.masks, bool), confident=len(kept) == 1)
                    hyps.append([int(j) for j in idx])
                    added += hyps[-1]
                if len(kept) > 1:
                    b, _ = B.add_region(b, hyps, [h.weight for h in kept])
        except CapacityError:
            pass  # the belief is full: what is left stays unexplained
        return ctx.replace(belief=b, revealed=tuple(added))

    return UpdateStep("reveal", fn)


def make_update(config: UpdateConfig = UpdateConfig(), *, segment: Callable[..., SegmentationHypotheses],
                tracker=None, planner: PlannerConfig = PlannerConfig()) -> UpdateChain:
    """The update chain for ``config.observation`` (see the module docstring). ``segment``: UncOS (or any callable
    ``(rgb, depth, K, seed=) -> SegmentationHypotheses``) for revealed foreground; ``tracker``: the mask tracker
    (default :class:`FlowTracker`); ``planner``: the world models of the likelihood (the planner's config)."""
    tracker = tracker or FlowTracker()
    steps = [track_step(tracker), register_step(config), split_step(config, tracker)]
    if config.join_odds is not None:
        steps.append(join_step(config))
    if config.uses_rigidity:
        steps.append(wholeness_step())
    steps.append(fuse_step(config))
    if config.uses_rigidity and (config.rigid_gain > 0 or config.comotion_cost > 0):
        steps.append(coherence_step(config))
    if config.uses_likelihood:
        steps.append(likelihood_step(config, planner))
    steps.append(perceive_step(config, segment))
    if config.refresh_iou is not None:
        steps.append(refresh_step(config))
    if config.merge_iou is not None:
        steps.append(merge_step(config))
    if config.fresh_gain > 0:
        steps.append(fresh_step(config))
    if config.coverage_cost > 0:
        steps.append(coverage_step(config))
    if config.lost_score is not None:
        steps.append(forget_step(config))
    steps.append(reveal_step(config))
    return chain(*steps)


__all__ = ["OBSERVATIONS", "UpdateConfig", "UpdateContext", "UpdateStep", "UpdateChain", "chain", "make_update",
           "track_layers", "track_step", "register_step", "split_step", "joined_readings", "join_step",
           "wholeness_step", "coherence_step", "coherence_log_likelihoods", "fuse_step", "likelihood_step",
           "perceive_step", "copresent", "refresh_step", "same_reading", "merge_step", "fresh_object_probabilities",
           "fresh_log_likelihoods", "fresh_step", "coverage_log_likelihoods", "coverage_step", "forget_step",
           "reveal_step"]
