"""One grasping problem (a scene, the models, the priors) and the differentiable evaluation
of a batch of candidate humans, shared by FLEX and the baseline search methods.

A candidate is (pose latent v, grasp latent w, approach rotation alpha, pelvis position
t_xy, yaw) and, only when the pose-ground prior is switched off, (pitch, roll). Its body:
pose = P(v); pelvis pitch and roll from the pose-ground prior; orientation Rz(yaw) Ry(roll)
Rx(pitch); right-hand fingers from the grasp; lowered so that its lowest vertex touches
z = 0. Its grasp: G(w, alpha, object) in the world.

The problem owns the search policy that the configuration implies, computed once: the loss
weights, whether the pose-ground prior sets pitch and roll, and which variables an ablation
freezes (paper Table 3). Every search method reads it from here.
"""

from __future__ import annotations

import functools
import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, fields

import numpy as np
import roma
import torch
from scipy.spatial import cKDTree

from flexgrasp.config import Config, GeometryConfig
from flexgrasp.geometry.rotations import as_rotmat, axis_rotation
from flexgrasp.geometry.sampling import farthest_point_sampling
from flexgrasp.geometry.sdf import ExactSDF, SDFGrid
from flexgrasp.geometry.vertex_major import PointGroups, take_rows, vertex_major
from flexgrasp.models import BodyModel, load_body_model
from flexgrasp.models.base import SEGMENTS
from flexgrasp.models.mirror import mirror_permutation, mirror_points, mirror_rotmat
from flexgrasp.openmp import warn_if_spinning
from flexgrasp.posture import (
    EFFORT_JOINTS,
    FEET,
    GRAVITY_M_S2,
    PostureModel,
    centre_of_mass,
    effort_weights,
    free_knee_flexion_deg,
    gravity_torques,
    segment_average,
)
from flexgrasp.priors import (
    Grasp,
    GraspPrior,
    PoseGroundPrior,
    PosePrior,
    ground_orientation,
    load_priors,
)
from flexgrasp.priors.mirror import MirroredGraspPrior
from flexgrasp.scene import Scene
from flexgrasp.search import posture_kernel
from flexgrasp.search.losses import (
    BALANCE_BAND_M,
    BALANCE_DIRECTIONS,
    BALANCE_MARGIN_M,
    FLAT_FEET_LIFT_M,
    balance_directions,
    balance_loss,
    crouch_loss,
    flat_feet_loss,
    free_arm_hang_loss,
    free_arm_loss,
    free_arm_out_loss,
    gaze_loss,
    hand_match_loss,
    obstacle_connectivity_loss,
    obstacle_intersection_loss,
    sphere_obstacle_loss,
    stance_loss,
    static_effort_loss,
)

LOSS_TERMS = (
    "hand_match",
    "obstacle_inter",
    "obstacle_conn",
    "gaze",
    "free_arm",
    "balance",
    "flat_feet",
    "effort",
    "free_arm_out",
    "crouch",
    "free_arm_hang",
    "stance",
    "grasp_obstacle",
    "obstacle_spheres",
)
#: the posture terms (not in the paper), in the fused kernel's order
POSTURE_TERMS = posture_kernel.TERMS
#: the posture terms each ablation switches off
_POSTURE_OFF = {
    "no_free_arm": ("free_arm", "free_arm_out", "free_arm_hang"),
    "no_free_arm_hang": ("free_arm_hang",),
    "no_balance": ("balance",),
    "no_flat_feet": ("flat_feet",),
    "no_effort": ("effort",),
    "no_crouch": ("crouch",),
    "no_stance": ("stance",),
    "no_posture": POSTURE_TERMS,
    "paper": POSTURE_TERMS,
}
#: head vertices the two-handed reach step reads (``GraspProblem.reach_head_ids``): spread
#: over anny's 4,682 head vertices, ~1.5 cm apart, finer than the boards' edges they graze
_REACH_HEAD_VERTICES = 1024
#: segments without obstacle spheres (``search.w_obstacle_spheres``): the arms reach in past
#: the boards to the grasps, and their spheres, within 3 mm of the skin, held two-handed
#: humans' hands 1-4 cm short of their grasps in low compartments; their vertices keep the
#: obstacle term (a board is seldom through an arm, often through a head or a foot)
_ARM_SEGMENTS = ("upperarm", "forearm", "hand")
#: the finishing steps (:mod:`.finishing`) each ablation leaves out
_FINISH_OFF = {"no_reach": ("reach",), "no_contact": ("contact",), "paper": ("reach", "contact")}
#: the candidate variables each ablation keeps at their starting values
FROZEN_BY_ABLATION: dict[str, tuple[str, ...]] = {
    "no_grasp_opt": ("alpha", "grasp_latent"),
    "no_pose_opt": ("pose_latent",),
}


@dataclass
class Models:
    """The body model and the three priors, loaded once and reused across scenes."""

    body: BodyModel
    pose_prior: PosePrior
    ground_prior: PoseGroundPrior
    grasp_prior: GraspPrior

    @classmethod
    def load(cls, cfg: Config) -> Models:
        """The models and priors the configuration names, on ``models.device``."""
        warn_if_spinning(torch.get_num_threads())
        body = load_body_model(cfg.models, cfg.body)
        pose, ground, grasp_prior = load_priors(cfg, body)
        # the body's vertex sets and skeleton serve every scene: built here, once, rather than
        # in the first scene's preparation (~0.35 s for anny)
        _ = body.vertex_sets, body.skeleton
        dev = cfg.models.device
        return cls(body, pose.to(dev), ground.to(dev), grasp_prior.to(dev))


@dataclass
class Candidates:
    """Search variables of B candidates (radians, metres).

    pose_latent (B, Dv); grasp_latent (B, Dw); alpha (B, 3) axis-angle; transl_xy (B, 2);
    yaw (B,); pitch_roll (B, 2), used only without the pose-ground prior.
    """

    pose_latent: torch.Tensor
    grasp_latent: torch.Tensor
    alpha: torch.Tensor
    transl_xy: torch.Tensor
    yaw: torch.Tensor
    pitch_roll: torch.Tensor

    def __len__(self) -> int:
        return self.pose_latent.shape[0]

    def index(self, idx) -> Candidates:
        return Candidates(**{f.name: getattr(self, f.name)[idx] for f in fields(self)})

    def detach(self) -> Candidates:
        return Candidates(**{f.name: getattr(self, f.name).detach() for f in fields(self)})

    @staticmethod
    def cat(parts: list[Candidates]) -> Candidates:
        return Candidates(
            **{f.name: torch.cat([getattr(p, f.name) for p in parts]) for f in fields(Candidates)}
        )


@dataclass
class Finish:
    """What the finishing steps (:mod:`.finishing`) change in the kept humans: offsets (B, Ja,
    3) axis-angle (radians) added to the decoded pose's arm joints
    (``GraspProblem.reach_joints``: ``BodyModel.right_arm_joints``, and the left arm's with
    two hands), and the finger rotations (B, Jh, 3, 3) of the body and of
    the grasp's hand. The pose-ground prior still reads the decoded pose."""

    arm_offset: torch.Tensor | None = None
    fingers: torch.Tensor | None = None
    #: two hands: the left hand's finger rotations (B, Jh, 3, 3), in the mirror-image joints
    left_fingers: torch.Tensor | None = None


@dataclass
class Evaluation:
    """Losses (B,) per term and in total, with what they were computed from."""

    total: torch.Tensor
    terms: dict[str, torch.Tensor]
    body_pose: torch.Tensor  # (B, Jb, 3)
    global_orient: torch.Tensor  # (B, 3, 3)
    transl: torch.Tensor  # (B, 3)
    hand_rotmat: torch.Tensor  # (B, Jh, 3, 3) the fingers
    grasp_orient: torch.Tensor  # (B, 3, 3) wrist of the grasp prior's hand
    grasp_transl: torch.Tensor  # (B, 3)
    grasp_vertices: torch.Tensor  # (B, Vh, 3) the grasp prior's hand (Vh: the search subset)
    vertices: torch.Tensor | None = None  # (B, V, 3) all body vertices, on full evaluations
    joints: torch.Tensor | None = None  # (B, J, 3) world joints, on full evaluations
    #: the left hand's grasp (two-handed problems): fingers (B, Jh, 3, 3) in the mirror-image
    #: joints (``BodyModel.left_hand_pose``), wrist (B, 3, 3), (B, 3), its hand's vertices
    left_hand_rotmat: torch.Tensor | None = None
    left_grasp_orient: torch.Tensor | None = None
    left_grasp_transl: torch.Tensor | None = None
    left_grasp_vertices: torch.Tensor | None = None
    #: (B, T) the terms in :data:`LOSS_TERMS` order (what ``total`` weights)
    term_matrix: torch.Tensor | None = None

    # axis-angle only when read (results, exports): the conversion's ~70 operations
    # were a fixed cost of every search step
    @functools.cached_property
    def hand_pose(self) -> torch.Tensor:
        """(B, Jh, 3) the fingers, axis-angle (radians)."""
        return roma.rotmat_to_rotvec(self.hand_rotmat)

    @functools.cached_property
    def left_hand_pose(self) -> torch.Tensor | None:
        """(B, Jh, 3) the left hand's fingers, axis-angle, or None (one hand)."""
        r = self.left_hand_rotmat
        return None if r is None else roma.rotmat_to_rotvec(r)


@dataclass
class _Rows:
    """What the losses read of a batch of B bodies, gathered at once from their vertex-major
    vertices (:func:`take_rows`); (B, n, 3) in metres unless noted."""

    centres: torch.Tensor  # (B, segments, 3) segment centroids
    hand: torch.Tensor  # (B, H, 3) the right-hand vertices matched to the grasp
    head: torch.Tensor  # (B, 2, 3) the back and the front of the head (gaze)
    floor: torch.Tensor  # (B, P, 3) the vertices that may touch the floor
    height: torch.Tensor  # (B, V) every vertex's height
    feet: torch.Tensor  # (V,) bool: the vertex is on a foot
    heels: list[torch.Tensor] | None  # left, right (B, h, 3), where the flat-feet term reads them
    spheres: torch.Tensor | None  # (S, B, 3) vertex-major: the inner spheres' centres
    left_hand: torch.Tensor | None  # (B, H, 3) two-handed problems: the body's left hand

    def detached(self) -> _Rows:
        def cut(v):
            if isinstance(v, list):
                return [t.detach() for t in v]
            return None if v is None else v.detach()

        return _Rows(**{f.name: cut(getattr(self, f.name)) for f in fields(self)})


class GraspProblem:
    """A scene prepared for the search: the object encoded for the grasp prior, the
    obstacles as a signed-distance grid, and the body vertex subsets the losses read.

    Vertex subsets (body vertex ids): the subsampled graph (connectivity, obstacle, ground),
    ``search.hand_match_vertices`` right-hand vertices (hand matching; the wrist region is
    always in), the soles and the two gaze points. The obstacle intersection and the ground
    contact are computed on their union, not on all vertices: the paper's sum over all
    vertices costs 10x more for the same gradient directions; the metrics use all vertices.
    """

    def __init__(
        self, scene: Scene, models: Models, cfg: Config, obstacle_exact: ExactSDF | None = None
    ):
        self.scene, self.models, self.cfg = scene, models, cfg
        self.body = models.body
        self.pose_prior, self.ground_prior = models.pose_prior, models.ground_prior
        self.grasp_prior = models.grasp_prior
        s, g = cfg.search, cfg.geometry
        #: both hands grasp (``search.hand=both``): a second grasp, the left hand's, decoded
        #: from its own latent and approach by the mirrored prior, and matched by the body's
        #: left hand; no free arm
        self.two_handed = s.hand == "both"
        #: grasps per candidate: each has a grasp latent and an approach rotation
        self.hands = 2 if self.two_handed else 1
        w_obstacle = 0.0 if s.ablation == "no_obstacle" else s.w_obstacle
        #: weight per loss term
        self.weights = {
            "hand_match": s.w_hand_match,
            "obstacle_inter": w_obstacle,
            "obstacle_conn": w_obstacle,
            "gaze": s.w_gaze,
            "free_arm": s.w_free_arm,
            "balance": s.w_balance,
            "flat_feet": s.w_flat_feet,
            "effort": s.w_effort,
            "free_arm_out": s.w_free_arm_out,
            "crouch": s.w_crouch,
            "free_arm_hang": s.w_free_arm_hang,
            "stance": s.w_stance,
            # the grasps' own hands out of the obstacles: two-handed problems, and one-handed
            # ones with search.one_hand_grasp_obstacle (off with the obstacle term)
            "grasp_obstacle": (
                s.w_grasp_obstacle
                if (self.two_handed or s.one_hand_grasp_obstacle) and w_obstacle
                else 0.0
            ),
            # boards through the body's spheres (models/inner_spheres.py): two-handed only
            "obstacle_spheres": s.w_obstacle_spheres if self.two_handed and w_obstacle else 0.0,
        }
        for term in _POSTURE_OFF.get(s.ablation, ()):
            self.weights[term] = 0.0
        if self.two_handed:  # both arms hold the object
            for term in _POSTURE_OFF["no_free_arm"]:
                self.weights[term] = 0.0
        #: pitch and roll from the pose-ground prior (else searched as candidate variables)
        self.use_ground_prior = s.ablation != "no_pose_ground"
        #: candidate variables held at their starting values
        self.frozen = FROZEN_BY_ABLATION.get(s.ablation, ())
        off = _FINISH_OFF.get(s.ablation, ())
        #: Adam steps of the finishing (:mod:`.finishing`): the right arm (both arms: their
        #: own number) onto the grasp, the fingers onto the object (0: none)
        reach_steps = s.two_hand_reach_steps if self.two_handed else s.reach_steps
        self.reach_steps = 0 if "reach" in off else reach_steps
        self.contact_steps = 0 if "contact" in off else s.contact_steps
        #: the body-pose joints the reach step moves: the right arm, and with two hands the
        #: left arm too (the right's mirror partners) and, with ``two_hand_reach_head``, the
        #: neck and head
        self.reach_joints = list(self.body.right_arm_joints)
        reach_head = self.two_handed and s.two_hand_reach_head
        if self.two_handed:
            partner = mirror_permutation(list(self.body.body_joint_names))
            self.reach_joints += [int(partner[j]) for j in self.body.right_arm_joints]
        if reach_head:
            self.reach_joints += list(self.body.neck_joints)
        #: the search's last iterations that read every body vertex (two hands only)
        self.full_body_iters = s.two_hand_full_body_iters if self.two_handed else 0
        #: the pruning stops at this many times ``search.keep`` (``search.two_hand_final_pool``
        #: or ``search.one_hand_final_pool``)
        self.final_pool = s.two_hand_final_pool if self.two_handed else s.one_hand_final_pool
        self.device = torch.device(cfg.models.device)
        obj = scene.object_mesh
        self.object_center = torch.tensor(scene.object_center, dtype=torch.float32)
        self.left_grasp_prior = self.left_object_code = None
        if self.two_handed:
            self.left_grasp_prior = MirroredGraspPrior(self.grasp_prior)
            #: the left grasp's hand (the mirror image of the right hand model)
            self.left_hand_model = self.left_grasp_prior.hand
        # the object's code is built on a thread beside the obstacles' grid: each leaves a
        # core idle at times (numpy, scipy), and both release the GIL in Warp and edt
        object_v, object_f = np.asarray(obj.vertices, dtype=np.float32), np.asarray(obj.faces)
        with ThreadPoolExecutor(1, thread_name_prefix="flexgrasp-object") as pool:
            codes = [pool.submit(self.grasp_prior.prepare, object_v, object_f)]
            if self.two_handed:
                codes.append(pool.submit(self.left_grasp_prior.prepare, object_v, object_f))
            # and the object's exact surface for the contact step, there rather than after
            # the search (~50 ms: its hierarchy and the check of its pseudo-normal's sides)
            surface = pool.submit(lambda: self.object_exact.bvh) if self.contact_steps else None
            self._prepare_obstacles(scene, g, obstacle_exact)
            self.object_code = codes[0].result()
            if self.two_handed:
                self.left_object_code = codes[1].result()
            if surface is not None:
                surface.result()
        self._vertex_subsets(s.hand_match_vertices, s.wrist_weight, reach_head)

    def _prepare_obstacles(
        self, scene: Scene, g: GeometryConfig, obstacle_exact: ExactSDF | None
    ) -> None:
        """The obstacles' exact field (metrics, refinement) and its grid around the region a
        body can reach from the object (:class:`SDFGrid`), pockets filled, floor solid."""
        self.obstacle_exact = obstacle_exact
        if self.obstacle_exact is None and scene.obstacles:
            self.obstacle_exact = ExactSDF(scene.obstacles, margin_m=g.obstacle_margin_m)
        self.obstacle_grid = None
        #: volume (m^3) of the free pockets inside furniture made solid (SDFGrid.fill_enclosed)
        self.enclosed_m3 = 0.0
        if self.obstacle_exact is not None:
            c = scene.object_center
            reach = np.array([[c[0] - 2.0, c[1] - 2.0, 0.0], [c[0] + 2.0, c[1] + 2.0, 2.6]])
            lo, hi = self.obstacle_exact.bounds
            bounds = np.stack([np.maximum(lo, reach[0]), np.minimum(hi, reach[1])])
            if (bounds[1] > bounds[0]).all():
                self.obstacle_grid = SDFGrid.from_exact(
                    self.obstacle_exact,
                    voxel_m=g.sdf_voxel_m,
                    padding_m=g.sdf_padding_m,
                    bounds=bounds,
                    max_voxels=g.sdf_max_voxels,
                ).to(self.device)
                self.obstacle_grid.refine_m = g.sdf_refine_m
                if g.fill_enclosed:
                    self.enclosed_m3 = self.obstacle_grid.fill_enclosed(
                        keep_points=scene.object_center[None]
                    )
                if g.solid_floor:
                    self.obstacle_grid.solid_floor()

    def _vertex_subsets(self, hand_count: int, wrist_weight: float, reach_head: bool) -> None:
        vs = self.body.vertex_sets
        with torch.no_grad():
            zero = torch.zeros(1, self.body.num_body_joints, 3, device=self.device)
            rest_out = self.body(zero)
            rest = rest_out.vertices[0].cpu().numpy()
            rest_joints = rest_out.joints[0].cpu().numpy()
        n_hand = len(vs.right_hand)
        if hand_count <= 0 or hand_count >= n_hand:
            hand_pos = np.arange(n_hand)
        else:
            others = np.setdiff1d(np.arange(n_hand), vs.wrist)
            extra = max(hand_count - len(vs.wrist), 0)  # the wrist is always matched
            pick = (
                others[farthest_point_sampling(rest[vs.right_hand[others]], extra)]
                if extra
                else others[:0]
            )
            hand_pos = np.union1d(vs.wrist, pick)
        self.hand_body_ids = vs.right_hand[hand_pos]
        self.hand_model_ids = torch.as_tensor(vs.hand_vertex_ids[hand_pos], device=self.device)
        w = np.where(np.isin(hand_pos, vs.wrist), wrist_weight, 1.0)
        self.hand_weights = torch.as_tensor(w, dtype=torch.float32, device=self.device)
        left = []
        if self.two_handed:
            # the body's left hand: the mirror images of its right-hand vertices (the rest mesh
            # is symmetric about x = 0 to 0.3 mm), matched to the same vertices of the
            # mirrored hand
            self.mirror_vertex = cKDTree(rest).query(mirror_points(rest))[1]
            left = [self.mirror_vertex[self.hand_body_ids]]
        coarse = vs.subsampled.vertex_ids
        # the soles decide the floor contact of standing bodies; 64 of them spread over both
        # feet are as low as all of them to a millimetre
        soles = vs.soles[farthest_point_sampling(rest[vs.soles], 64)]
        sk = self.body.skeleton
        # the heels only where the flat-feet term reads them (without it the subset, and so
        # every result, is the paper's FLEX's)
        heels = []
        if self.weights["flat_feet"] > 0:  # 8 spread over each heel are as low as all of them
            heels = [h[farthest_point_sampling(rest[h], 8)] for h in (sk.heels["L"], sk.heels["R"])]
        # the spheres inside the body, centred between two vertices each (only where the
        # sphere term reads them)
        pairs, radii = np.zeros((0, 2), dtype=np.int64), np.zeros(0)
        if self.weights["obstacle_spheres"] > 0:
            spheres = self.body.inner_spheres
            arms = [SEGMENTS.index(f"{p}.{s}") for p in _ARM_SEGMENTS for s in "LR"]
            on_body = ~np.isin(sk.segment_of_vertex[spheres.pairs[:, 0]], arms)
            pairs, radii = spheres.pairs[on_body], spheres.radii[on_body]
        ids = np.unique(
            np.concatenate(
                [
                    coarse,
                    self.hand_body_ids,
                    *left,
                    soles,
                    [vs.head_back, vs.head_front],
                    *heels,
                    pairs.ravel(),
                ]
            )
        )
        self.search_ids = torch.as_tensor(ids, device=self.device)
        #: the spheres' vertex pairs (S, 2): body vertex ids, their positions in the search
        #: subset, and radii (S,) m
        self.sphere_pairs_full = torch.as_tensor(pairs, device=self.device)
        self.sphere_pairs_search = torch.as_tensor(
            np.searchsorted(ids, pairs), device=self.device, dtype=torch.long
        )
        self.sphere_radii = torch.as_tensor(radii, dtype=torch.float32, device=self.device)
        #: head vertices the reach step keeps out of the obstacles besides the search's subset
        #: (which has 61 on the head: a head grazing a board was a patch between them)
        head = []
        if reach_head:
            head = np.setdiff1d(np.flatnonzero(sk.segment_of_vertex == SEGMENTS.index("head")), ids)
            head = head[farthest_point_sampling(rest[head], min(_REACH_HEAD_VERTICES, len(head)))]
        self.reach_head_ids = torch.as_tensor(head, device=self.device, dtype=torch.long)
        where = {int(v): i for i, v in enumerate(ids)}
        self.pos_coarse = torch.as_tensor([where[int(v)] for v in coarse], device=self.device)
        self.pos_hand = torch.as_tensor(
            [where[int(v)] for v in self.hand_body_ids], device=self.device
        )
        self.pos_hand_left = torch.as_tensor(
            [where[int(v)] for v in left[0]] if left else [], device=self.device, dtype=torch.long
        )
        self.pos_head = (where[int(vs.head_back)], where[int(vs.head_front)])
        self.coarse_edges = vs.subsampled.edges
        # posture terms: segments and masses, the free arm's joints, heels, the flat-footed reach
        posture = PostureModel.for_body(self.body)
        self.segment_mass = torch.as_tensor(
            posture.segment_mass_kg, dtype=torch.float32, device=self.device
        )
        self.effort_weights = effort_weights(self.segment_mass)
        # joint indices as tensors, made once: a list index is converted at every step
        self.effort_joints = torch.as_tensor(
            [sk.joints[n] for n in EFFORT_JOINTS], device=self.device
        )
        self.leg_joints = torch.as_tensor(
            [[sk.joints[f"{n}.{s}"] for s in "LR"] for n in ("hip", "knee", "ankle")],
            device=self.device,
        )  # (3, 2): hips, knees, ankles; left, right
        self.segments_full = torch.as_tensor(sk.segment_of_vertex, device=self.device)
        # full -> each vertex's segment and its weight in the segment's centroid (all
        # vertices, or the search's subset)
        self.centroid_groups = {}
        for full, segment_of in ((True, sk.segment_of_vertex), (False, sk.segment_of_vertex[ids])):
            weight, segment = segment_average(segment_of).float().max(0)
            self.centroid_groups[full] = PointGroups(
                segment.to(self.device), weight.to(self.device), len(SEGMENTS)
            )
        # what may touch the floor: feet, shins and knees, and the seat (the trunk below the
        # hips); not the thighs, arms and head
        legs = [SEGMENTS.index(f"{p}.{s}") for p in ("foot", "shank") for s in "LR"]
        hips_z = rest_joints[[sk.joints[f"hip.{s}"] for s in "LR"], 2].max()
        seg_ids = sk.segment_of_vertex[ids]
        seat = (seg_ids == SEGMENTS.index("trunk")) & (rest[ids, 2] < hips_z)
        self.floor_candidates = torch.as_tensor(
            np.flatnonzero(np.isin(seg_ids, legs) | seat), device=self.device
        )
        self.feet_full = torch.isin(self.segments_full, torch.as_tensor(FEET, device=self.device))
        self.feet_search = self.feet_full[self.search_ids]
        self.heels_full = [torch.as_tensor(h, device=self.device) for h in sk.heels.values()]
        self.heels_search = [
            torch.as_tensor([where[int(v)] for v in h], device=self.device, dtype=torch.long)
            for h in (heels or [[], []])
        ]
        # tiptoes cost only where standing flat-footed reaches the object
        self.flat_feet_reach = float(self.scene.object_center[2]) <= posture.flat_reach_m
        # the free arm's length at rest scales its drop to the body (a child's arm is shorter)
        chain = rest_joints[[sk.joints[n] for n in ("shoulder.L", "elbow.L", "wrist.L")]]
        arm_m = float(np.linalg.norm(np.diff(chain, axis=0), axis=1).sum())
        self.free_arm_drop_m = self.cfg.search.free_arm_drop * arm_m
        # feet apart by more than this many of the body's hip widths cost
        self.max_stance_m = self.cfg.search.stance_hip_widths * posture.hip_width_m
        # knees bend freely only as far as the object's height asks for
        height = float(self.scene.object_center[2])
        self.free_knee_rad = math.radians(free_knee_flexion_deg(height, posture.stoop_reach_m))
        # the rest body's hips (left, right) on the floor plane: where a candidate starts, and
        # which way its right side points at yaw 0 (the hand-choice measures)
        self.rest_hips_xy = rest_joints[[sk.joints[f"hip.{s}"] for s in "LR"], :2].astype(
            np.float64
        )
        self._horizontal = torch.tensor([1.0, 1.0, 0.0])

    # ---------------------------------------------------------------- candidates
    @property
    def pose_dim(self) -> int:
        return self.pose_prior.latent_dim

    @property
    def grasp_dim(self) -> int:
        return self.grasp_prior.latent_dim

    @functools.cached_property
    def reach_moved_rows(self) -> torch.Tensor:
        """(M,) the positions in :attr:`search_ids` of the vertices the reach joints move (the
        others keep their place, bit for bit, whatever the reach does): where two random
        turns of those joints from the rest pose move them, the hand's rows
        (:attr:`pos_hand`) always among them. The Gauss-Newton reach's Jacobian has rows only
        there."""
        gen = torch.Generator().manual_seed(0)
        n = len(self.body.body_joint_names)
        rest = torch.zeros(1, n, 3, device=self.device)
        moved = torch.zeros(len(self.search_ids), dtype=torch.bool, device=self.device)
        with torch.no_grad():
            still = self.body(rest, vertex_ids=self.search_ids).vertices[0]
            for _ in range(2):
                pose = rest.clone()
                turn = torch.rand(len(self.reach_joints), 3, generator=gen) - 0.5
                pose[0, self.reach_joints] = turn.to(pose)
                verts = self.body(pose, vertex_ids=self.search_ids).vertices[0]
                moved |= (verts != still).any(-1)
        moved[self.pos_hand] = True
        return torch.nonzero(moved).squeeze(1)

    @functools.cached_property
    def object_exact(self) -> ExactSDF:
        """The object's own surface (no margin), exact; its sides from the pseudo-normal where
        it is one closed body (``sign="auto"``): the contact step's, built once per problem
        (two hands close on it)."""
        return ExactSDF([self.scene.object_mesh], margin_m=0.0, sign="auto")

    def obstacle_sd(self, points: torch.Tensor) -> torch.Tensor:
        """(..., 3) -> signed distance (...) to the thickened obstacles (+1 m without any)."""
        if self.obstacle_grid is None:
            return points.new_ones(points.shape[:-1])
        return self.obstacle_grid(points)

    @functools.cached_property
    def _row_sets(self) -> dict[bool, dict[str, torch.Tensor]]:
        """full -> {name: body rows (n,)} that :meth:`_take_rows` gathers: of the search's
        vertex subset (False) or of all vertices (True)."""
        vs, dev = self.body.vertex_sets, self.device

        def ids(values) -> torch.Tensor:
            return torch.as_tensor(np.asarray(values), dtype=torch.long, device=dev).reshape(-1)

        search = {
            "hand": self.pos_hand,
            "head": ids(self.pos_head),
            "floor": self.floor_candidates,
        }
        full = {"hand": ids(vs.right_hand), "head": ids([vs.head_back, vs.head_front])}
        for rows, heels in ((search, self.heels_search), (full, self.heels_full)):
            if all(len(h) for h in heels):
                rows |= {"heel_l": heels[0], "heel_r": heels[1]}
        if len(self.sphere_radii):
            search |= {f"sphere_{k}": self.sphere_pairs_search[:, k] for k in (0, 1)}
            full |= {f"sphere_{k}": self.sphere_pairs_full[:, k] for k in (0, 1)}
        if self.two_handed:
            search["left_hand"] = self.pos_hand_left
            full["left_hand"] = ids(self.mirror_vertex[vs.right_hand])
        return {False: search, True: full}

    @functools.cached_property
    def hand_weights_full(self) -> torch.Tensor:
        """(H,) the weights of every right-hand vertex in hand matching (the wrist's
        ``search.wrist_weight``)."""
        vs = self.body.vertex_sets
        weights = torch.ones(len(vs.right_hand), device=self.device)
        weights[torch.as_tensor(vs.wrist)] = self.cfg.search.wrist_weight
        return weights

    @functools.cached_property
    def _coarse_full(self) -> torch.Tensor:
        ids = self.body.vertex_sets.subsampled.vertex_ids
        return torch.as_tensor(np.asarray(ids), dtype=torch.long, device=self.device)

    def _coarse_ids(self, full: bool) -> torch.Tensor:
        """The subsampled graph's vertices among all vertices or the search's subset."""
        return self._coarse_full if full else self.pos_coarse

    def _take_rows(self, verts: torch.Tensor, full: bool) -> _Rows:
        """The rows the losses read of vertex-major bodies ``verts`` (V, B, 3): all
        vertices (``full``) or the search's subset."""
        sets = self._row_sets[full]
        centres, taken = take_rows(verts, self.centroid_groups[full], list(sets.values()))
        got = dict(zip(sets, taken, strict=True))
        bv = {name: rows.transpose(0, 1) for name, rows in got.items()}
        spheres = None
        if "sphere_0" in got:
            spheres = 0.5 * (got["sphere_0"] + got["sphere_1"])
        return _Rows(
            centres=centres.transpose(0, 1),
            hand=bv["hand"],
            head=bv["head"],
            floor=verts.transpose(0, 1) if full else bv["floor"],
            height=verts[..., 2].T,
            feet=self.feet_full if full else self.feet_search,
            heels=[bv["heel_l"], bv["heel_r"]] if "heel_l" in bv else None,
            spheres=spheres,
            left_hand=bv.get("left_hand"),
        )

    def freeze(self, c: Candidates, start: Candidates) -> Candidates:
        """``c`` with the variables the ablation freezes replaced by their ``start`` values."""
        for name in self.frozen:
            setattr(c, name, getattr(start, name))
        return c

    def _posture_terms(self, rows: _Rows, joints: torch.Tensor) -> dict[str, torch.Tensor]:
        """The posture terms of bodies (their gathered :class:`_Rows`; world joints). A term
        weighted 0 is still measured, without gradient: it cannot disturb the others."""
        if not any(self.weights[t] > 0 for t in POSTURE_TERMS):
            with torch.no_grad():
                return self._posture_terms_of(rows.detached(), joints.detach())
        terms = self._posture_terms_of(rows, joints)
        return {t: v if self.weights[t] > 0 else v.detach() for t, v in terms.items()}

    @functools.cached_property
    def _posture_constants(self) -> posture_kernel.PostureConstants:
        """What the fused posture kernel reads besides the bodies (:mod:`.posture_kernel`)."""
        sk = self.body.skeleton
        return posture_kernel.PostureConstants(
            self.segment_mass,
            self.effort_weights,
            arm_joints=[sk.joints[n] for n in ("shoulder.L", "elbow.L", "wrist.L")],
            hip_joints=[sk.joints[f"hip.{s}"] for s in "LR"],
            leg_joints=self.leg_joints,
            effort_joints=self.effort_joints,
            feet_segments=FEET,
            directions=balance_directions(BALANCE_DIRECTIONS),
            drop_m=self.free_arm_drop_m,
            sin_max_out=float(np.sin(math.radians(self.cfg.search.free_arm_out_deg))),
            max_hang_rad=math.radians(self.cfg.search.free_arm_hang_deg),
            free_knee_rad=self.free_knee_rad,
            max_stance_m=self.max_stance_m,
            band_m=BALANCE_BAND_M,
            margin_m=BALANCE_MARGIN_M,
            lift_m=FLAT_FEET_LIFT_M,
            gravity=GRAVITY_M_S2,
        )

    def _feet_only(self, rows: _Rows) -> torch.Tensor:
        """(B,) bool: only feet touch the floor (the flat-feet term applies)."""
        touching = rows.height.detach() <= 0.02
        return ~(touching & ~rows.feet).any(1)

    def _posture_terms_of(self, rows: _Rows, joints: torch.Tensor) -> dict[str, torch.Tensor]:
        flat_feet = self.flat_feet_reach and rows.heels is not None
        fused = posture_kernel.posture_terms_fused(
            self._posture_constants,
            rows.centres.transpose(0, 1),
            joints,
            rows.floor.transpose(0, 1),
            [h.transpose(0, 1) for h in rows.heels] if flat_feet else None,
            self._feet_only(rows) if flat_feet else None,
        )
        if fused is not None:  # the CPU with Warp: one kernel each way
            return dict(zip(posture_kernel.TERMS, fused.unbind(1), strict=True))
        return self._posture_terms_reference(rows, joints)

    def _posture_terms_reference(
        self, rows: _Rows, joints: torch.Tensor
    ) -> dict[str, torch.Tensor]:
        """The posture terms by the torch functions of :mod:`.losses` (the fused kernel's
        reference; CUDA tensors)."""
        sk = self.body.skeleton
        centres = rows.centres
        com = centre_of_mass(centres, self.segment_mass)
        flat = joints.new_zeros(len(joints))
        if self.flat_feet_reach and rows.heels is not None:
            heel_z = torch.stack([h[..., 2].amin(1) for h in rows.heels], 1)
            flat = flat_feet_loss(heel_z, self._feet_only(rows))
        torques = gravity_torques(centres, joints, self.effort_weights, self.effort_joints)
        j = {n: joints[:, sk.joints[n]] for n in ("shoulder.L", "elbow.L", "wrist.L")}
        hips = [sk.joints[f"hip.{s}"] for s in "LR"]
        lateral = joints[:, hips[0]] - joints[:, hips[1]]  # hips, right to left
        lateral = torch.nn.functional.normalize(lateral * self._horizontal.to(lateral), dim=-1)
        max_out = math.radians(self.cfg.search.free_arm_out_deg)
        max_hang = math.radians(self.cfg.search.free_arm_hang_deg)
        return {
            "free_arm": free_arm_loss(j["wrist.L"], j["shoulder.L"], self.free_arm_drop_m),
            "free_arm_out": free_arm_out_loss(j["shoulder.L"], j["elbow.L"], lateral, max_out),
            "free_arm_hang": free_arm_hang_loss(j["shoulder.L"], j["wrist.L"], max_hang),
            "crouch": crouch_loss(*(joints[:, ids] for ids in self.leg_joints), self.free_knee_rad),
            "stance": stance_loss(centres[:, FEET[0]], centres[:, FEET[1]], self.max_stance_m),
            "balance": balance_loss(rows.floor, com),
            "flat_feet": flat,
            "effort": static_effort_loss(torques),
        }

    @staticmethod
    def left_approach(
        alpha_right: torch.Tensor, residual: torch.Tensor, yaw: torch.Tensor
    ) -> torch.Tensor:
        """The left grasp's approach rotation (B, 3, 3) for the mirrored prior: the right
        grasp's mirror image about the vertical plane through the object that is parallel to
        the body's sagittal plane (at yaw 0 the body faces -y and that plane is x = const),
        turned by ``residual`` (B, 3) axis-angle in the object's frame.

        The mirrored prior grasps with approach A as M R[M A M](M o) (M: x -> -x), the right
        prior as R[A](o) = A R0(A^T o). For an object symmetric about that plane, S =
        Rz(yaw) M Rz(-yaw), the left approach Rz(2 yaw) M A_r M gives exactly S R[A_r](o):
        the two hands hold it symmetrically, as people hold a box or a basin."""
        mirrored = mirror_rotmat(as_rotmat(alpha_right, 2))
        return axis_rotation(2 * yaw, 2) @ mirrored @ as_rotmat(residual, 2)

    # ---------------------------------------------------------------- evaluation
    def evaluate(
        self,
        c: Candidates,
        refine_iters: int | None = 0,
        full: bool = False,
        finish: Finish | None = None,
    ) -> Evaluation:
        """Losses of the candidates, weighted by :attr:`weights`; differentiable w.r.t. every
        candidate tensor.

        refine_iters: RefineNet passes of the grasp prior (None: the prior's own number).
        full: pose all body vertices and all hand vertices (final results), else the search
        subsets.
        finish: the finishing steps' changes (:class:`Finish`), applied after the pose-ground
        prior; the grasp's hand takes the finished fingers at the grasp prior's wrist.
        """
        pose = self.pose_prior.decode(c.pose_latent)
        if self.use_ground_prior:
            ground = self.ground_prior(pose)
            pitch, roll = ground.pitch, ground.roll
        else:
            pitch, roll = c.pitch_roll[:, 0], c.pitch_roll[:, 1]
        orient = ground_orientation(pitch, roll, c.yaw)
        dw = self.grasp_dim  # the right hand's latent and approach come first
        grasp = self.grasp_prior.decode(
            c.grasp_latent[:, :dw],
            c.alpha[:, :3],
            self.object_code,
            vertex_ids=None if full else self.hand_model_ids,
            refine_iters=refine_iters,
        )
        fingers = grasp.hand_rotmat
        left = left_fingers = None
        if self.two_handed:
            left = self.left_grasp_prior.decode(
                c.grasp_latent[:, dw:],
                self.left_approach(c.alpha[:, :3], c.alpha[:, 3:], c.yaw),
                self.left_object_code,
                vertex_ids=None if full else self.hand_model_ids,
                refine_iters=refine_iters,
            )
            left_fingers = left.hand_rotmat
            if finish is not None and finish.left_fingers is not None:
                left_fingers = finish.left_fingers
                ids = None if full else self.hand_model_ids
                at_wrist = self.left_hand_model(
                    left_fingers, left.global_orient, left.transl, vertex_ids=ids
                )
                left = Grasp(
                    left.global_orient, left.transl, at_wrist.vertices, hand_rotmat=left_fingers
                )
        if finish is not None and finish.arm_offset is not None:
            pose = pose.clone()
            pose[:, self.reach_joints] += finish.arm_offset
        if finish is not None and finish.fingers is not None:
            fingers = finish.fingers
            hand = self.body.make_hand_model()
            ids = None if full else self.hand_model_ids
            at_wrist = hand(fingers, grasp.global_orient, grasp.transl, vertex_ids=ids)
            grasp = Grasp(grasp.global_orient, grasp.transl, at_wrist.vertices, hand_rotmat=fingers)
        out = self.body(
            pose,
            global_orient=orient,
            right_hand_pose=fingers,
            vertex_ids=None if full else self.search_ids,
            left_hand_pose=left_fingers,
        )
        # vertex-major (V, B, 3), the skinning GEMM's layout: its rows gather fast
        verts = vertex_major(out.vertices)
        # the lowest vertex touches the floor (paper section 4.4)
        lift = -verts[..., 2].amin(0)
        transl = torch.cat([c.transl_xy, lift[:, None]], 1)
        verts = verts + transl
        rows = self._take_rows(verts, full)
        if full:
            vs = self.body.vertex_sets
            grasp_hand = grasp.vertices[:, vs.hand_vertex_ids]
            weights_h = self.hand_weights_full
            if left is not None:
                left_pair = (rows.left_hand, left.vertices[:, vs.hand_vertex_ids])
        else:
            grasp_hand, weights_h = grasp.vertices, self.hand_weights
            if left is not None:
                left_pair = (rows.left_hand, left.vertices)
        sd_vertex_major = self.obstacle_sd(verts)  # (V, B)
        sd_all = sd_vertex_major.T
        sd_coarse = sd_vertex_major.index_select(0, self._coarse_ids(full)).T
        spheres = verts.new_zeros(verts.shape[1])
        if rows.spheres is not None:
            spheres = sphere_obstacle_loss(self.obstacle_sd(rows.spheres).T, self.sphere_radii)
        joints = out.joints + transl[:, None]
        posture = self._posture_terms(rows, joints)
        hand_match = hand_match_loss(rows.hand, grasp_hand, weights_h)
        grasp_obstacle = torch.zeros_like(hand_match)
        if left is not None:  # both hands on their grasps, each weighted as the paper's one
            hand_match = hand_match + hand_match_loss(*left_pair, weights_h)
        if self.weights["grasp_obstacle"] > 0:
            hands = grasp.vertices
            if left is not None:
                hands = torch.cat([hands, left.vertices], 1)
            grasp_obstacle = obstacle_intersection_loss(self.obstacle_sd(hands))
        back, front = rows.head[:, 0], rows.head[:, 1]
        terms = {
            "hand_match": hand_match,
            "obstacle_inter": obstacle_intersection_loss(sd_all),
            "obstacle_conn": obstacle_connectivity_loss(sd_coarse, self.coarse_edges),
            "gaze": gaze_loss(back, front, self.object_center.to(verts)),
            **posture,
            "grasp_obstacle": grasp_obstacle,
            "obstacle_spheres": spheres,
        }
        # one weighted sum, (B, T) @ (T,): two autograd nodes where term by term took 28
        stacked = torch.stack([terms[k] for k in LOSS_TERMS], 1)
        total = stacked @ stacked.new_tensor([self.weights[k] for k in LOSS_TERMS])
        return Evaluation(
            total=total,
            terms=terms,
            term_matrix=stacked,
            body_pose=pose,
            global_orient=orient,
            transl=transl,
            hand_rotmat=grasp.hand_rotmat,
            grasp_orient=grasp.global_orient,
            grasp_transl=grasp.transl,
            grasp_vertices=grasp.vertices,
            vertices=verts.transpose(0, 1).contiguous() if full else None,
            joints=joints if full else None,
            left_hand_rotmat=None if left is None else left.hand_rotmat,
            left_grasp_orient=None if left is None else left.global_orient,
            left_grasp_transl=None if left is None else left.transl,
            left_grasp_vertices=None if left is None else left.vertices,
        )
