"""How plausible a grasping human's posture is: balance, the free arm, tiptoes, lean, static
effort and the REBA ergonomics score (Hignett & McAtamney, Applied Ergonomics 31, 2000).

Every measure reads a posed body (vertices and joints in the world, z up, floor z = 0) through
the body model's :class:`~flexgrasp.models.base.Skeleton`, so it is the same for every backend.
The README ("Posture") gives each formula; in short:

- centre of mass: the segments' vertex centroids weighted by de Leva's (1996) mass shares;
- ``balance_margin_cm``: signed distance of the centre of mass, projected on the floor, to the
  convex hull of the floor-contact vertices (within 2 cm of the floor), positive inside;
  ``balanced``: margin >= -1 cm (a person shifts weight by a centimetre without stepping);
- ``free_arm_raised``: the free (left) wrist above its shoulder;
- ``on_toes``: every floor contact is a foot, and every foot on the floor has its heel more than
  2 cm up; ``needless_toes``: on toes although the object's centre is within the body's
  flat-footed reach (:attr:`PostureModel.flat_reach_m`);
- ``knee_flexion_deg``: the more bent knee's flexion (hip-knee against knee-ankle);
  ``needless_crouch``: that knee bent more than 30 deg beyond what the object's height needs
  (:func:`free_knee_flexion_deg`: 30 deg where the body reaches the object with straight
  legs and a 45 deg stoop, :attr:`PostureModel.stoop_reach_m`; more below that), i.e. past
  60 deg, REBA's deepest leg band, for an object at table height;
- ``free_arm_out``: the free upper arm abducted, pointing out to the side by more than 45 deg
  (REBA's abduction);
- ``free_hand_elevation_deg``: the free arm's shoulder -> wrist from straight down;
  ``free_arm_lifted``: above 45 deg with the free hand resting on nothing (no vertex of it
  within 2 cm of the legs, hips or trunk, of the floor, or of the furniture when the caller
  gives that distance): an elbow bent to hold the hand out in the air, which the upper arm's
  angles do not see;
- ``feet_apart_cm``: the horizontal distance between the feet's vertex centroids;
  ``wide_stance``: more than 2.5 hip widths (the hip joints' distance at rest: 56 cm for the
  mean adult), a straddle or a lunge where people reach with their feet about a shoulder
  width apart;
- ``lean_deg``: pelvis-to-neck from vertical;
- ``static_effort_nm``: sum of the gravity torques at the lumbar spine, hips, knees and
  shoulders (mass beyond the joint x horizontal lever arm x g), minus those of the same body
  standing in its rest pose;
- ``reba``: the REBA score from the joint angles (load, coupling and activity scores 0);
- ``plausible``: balanced, free arm neither raised, out nor lifted, no needless tiptoes, no
  needless crouch, no wide stance.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
import torch
from scipy.spatial import ConvexHull, QhullError, cKDTree

from flexgrasp.models.base import SEGMENTS, BodyModel, Skeleton

#: segment mass shares, the mean of de Leva's (1996) male and female tables (sum 1)
SEGMENT_MASS_SHARE = {
    "head": 0.068,
    "trunk": 0.430,
    "upperarm": 0.026,
    "forearm": 0.015,
    "hand": 0.006,
    "thigh": 0.145,
    "shank": 0.046,
    "foot": 0.013,
}
BODY_DENSITY_KG_M3 = 1000.0
GRAVITY_M_S2 = 9.81
CONTACT_BAND_M = 0.02  # a vertex this close to the floor touches it
BALANCE_TOLERANCE_CM = 1.0
HEEL_LIFT_M = 0.02  # a heel this far up is off the floor
UPRIGHT_DEG = 5.0  # REBA's "upright" trunk, and the least twist or side-bend that counts
BEND_DEG = 10.0
#: a knee may bend this much for any object (REBA's legs score rises at 30 deg); the crouch
#: that counts against plausibility is 30 deg beyond what the object needs
FREE_KNEE_FLEXION_DEG = 30.0
NEEDLESS_CROUCH_EXTRA_DEG = 30.0
#: below the stoop reach, each centimetre lower frees 3 deg more knee flexion (20 cm lower:
#: a full squat is free)
KNEE_FLEXION_DEG_PER_M = 300.0
STOOP_DEG = 45.0  # the trunk flexion of the stoop reach
ABDUCTED_DEG = 45.0  # REBA's abducted upper arm
#: a free hand this far (shoulder -> wrist from straight down) is held up, unless it rests
LIFTED_DEG = 45.0
#: a free-hand vertex this close to the body, the floor or the furniture rests the hand on it
REST_CONTACT_M = 0.02
#: feet further apart than this many hip widths are a straddle or a lunge
WIDE_STANCE_HIP_WIDTHS = 2.5
#: the segments a free hand may rest on (the hip, thigh, knee, belly)
_REST_SEGMENTS = ("trunk", "thigh.L", "thigh.R", "shank.L", "shank.R")

#: REBA Table A [neck 1-3][trunk 1-5][legs 1-4], Table B [lower arm 1-2][upper arm 1-6]
#: [wrist 1-3], Table C [score A 1-12][score B 1-12]
REBA_TABLE_A = np.array(
    [
        [[1, 2, 3, 4], [2, 3, 4, 5], [2, 4, 5, 6], [3, 5, 6, 7], [4, 6, 7, 8]],
        [[1, 2, 3, 4], [3, 4, 5, 6], [4, 5, 6, 7], [5, 6, 7, 8], [6, 7, 8, 9]],
        [[3, 3, 5, 6], [4, 5, 6, 7], [5, 6, 7, 8], [6, 7, 8, 9], [7, 7, 8, 9]],
    ]
)
REBA_TABLE_B = np.array(
    [
        [[1, 2, 2], [1, 2, 3], [3, 4, 5], [4, 5, 5], [6, 7, 8], [7, 8, 8]],
        [[1, 2, 3], [2, 3, 4], [4, 5, 5], [5, 6, 7], [7, 8, 8], [8, 9, 9]],
    ]
)
REBA_TABLE_C = np.array(
    [
        [1, 1, 1, 2, 3, 3, 4, 5, 6, 7, 7, 7],
        [1, 2, 2, 3, 4, 4, 5, 6, 6, 7, 7, 8],
        [2, 3, 3, 3, 4, 5, 6, 7, 7, 8, 8, 8],
        [3, 4, 4, 4, 5, 6, 7, 8, 8, 9, 9, 9],
        [4, 4, 4, 5, 6, 7, 8, 8, 9, 9, 9, 9],
        [6, 6, 6, 7, 8, 8, 9, 9, 10, 10, 10, 10],
        [7, 7, 7, 8, 9, 9, 9, 10, 10, 11, 11, 11],
        [8, 8, 8, 9, 10, 10, 10, 10, 10, 11, 11, 11],
        [9, 9, 9, 10, 10, 10, 11, 11, 11, 12, 12, 12],
        [10, 10, 10, 11, 11, 11, 11, 12, 12, 12, 12, 12],
        [11, 11, 11, 11, 12, 12, 12, 12, 12, 12, 12, 12],
        [12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 12],
    ]
)

_MODELS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()

#: the keys :func:`aggregate_posture` adds to a result's (and a benchmark run's) ``metrics``
POSTURE_METRIC_KEYS = (
    "plausible_pct",
    "top1_plausible_pct",
    "balanced_pct",
    "free_arm_raised_pct",
    "needless_toes_pct",
    "needless_crouch_pct",
    "free_arm_out_pct",
    "free_arm_lifted_pct",
    "wide_stance_pct",
    "feet_apart_cm",
    "knee_flexion_deg",
    "lean_deg",
    "static_effort_nm",
    "reba_mean",
)
#: the keys of a row of :func:`posture_measures`
POSTURE_KEYS = (
    "balanced",
    "balance_margin_cm",
    "free_arm_raised",
    "on_toes",
    "needless_toes",
    "knee_flexion_deg",
    "needless_crouch",
    "free_arm_out",
    "free_hand_elevation_deg",
    "free_arm_lifted",
    "feet_apart_cm",
    "wide_stance",
    "lean_deg",
    "static_effort_nm",
    "reba",
    "plausible",
)


# ------------------------------------------------------------------------------ REBA scores
def reba_trunk_score(flexion_deg: float, twisted_or_bent: bool) -> int:
    """Flexion > 0, extension < 0 (degrees from upright)."""
    a = abs(flexion_deg)
    if a < UPRIGHT_DEG:
        score = 1
    elif a <= 20:
        score = 2
    elif flexion_deg > 0 and a <= 60 or flexion_deg < 0:
        score = 3
    else:
        score = 4
    return score + int(twisted_or_bent)


def reba_neck_score(flexion_deg: float, twisted_or_bent: bool) -> int:
    """Flexion > 0 from the neutral neck, extension < 0."""
    score = 1 if 0 <= flexion_deg <= 20 or -UPRIGHT_DEG < flexion_deg < 0 else 2
    return score + int(twisted_or_bent)


def reba_legs_score(both_feet_bearing: bool, knee_flexion_deg: float) -> int:
    score = 1 if both_feet_bearing else 2
    if knee_flexion_deg > 60:
        score += 2
    elif knee_flexion_deg >= 30:
        score += 1
    return score


def reba_upper_arm_score(flexion_deg: float, abducted: bool) -> int:
    """Flexion > 0 (forward), extension < 0, degrees from hanging along the trunk."""
    if -20 <= flexion_deg <= 20:
        score = 1
    elif flexion_deg < -20 or flexion_deg <= 45:
        score = 2
    elif flexion_deg <= 90:
        score = 3
    else:
        score = 4
    return score + int(abducted)


def reba_lower_arm_score(elbow_flexion_deg: float) -> int:
    return 1 if 60 <= elbow_flexion_deg <= 100 else 2


def reba_wrist_score(deviation_deg: float) -> int:
    return 1 if deviation_deg <= 15 else 2


def reba_score(
    trunk: int,
    neck: int,
    legs: int,
    upper_arm: int,
    lower_arm: int,
    wrist: int,
    load: int = 0,
    coupling: int = 0,
    activity: int = 0,
) -> int:
    """REBA's tables A, B and C: the final score 1-15 (1 negligible, 2-3 low, 4-7 medium, 8-10
    high, 11-15 very high risk)."""
    a = REBA_TABLE_A[min(neck, 3) - 1, min(trunk, 5) - 1, min(legs, 4) - 1] + load
    b = REBA_TABLE_B[min(lower_arm, 2) - 1, min(upper_arm, 6) - 1, min(wrist, 3) - 1] + coupling
    return int(REBA_TABLE_C[min(a, 12) - 1, min(b, 12) - 1]) + activity


# ------------------------------------------------------------------------------ geometry
def free_knee_flexion_deg(object_height_m: float, stoop_reach_m: float) -> float:
    """The knee flexion (degrees) an object at this centre height asks for at most: 30 deg at
    or above the body's stoop reach, 3 deg more per centimetre below it."""
    below = max(0.0, stoop_reach_m - object_height_m)
    return FREE_KNEE_FLEXION_DEG + KNEE_FLEXION_DEG_PER_M * below


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cos = (_unit(a) * _unit(b)).sum(-1)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def segment_average(segment_of_vertex: np.ndarray | torch.Tensor) -> torch.Tensor:
    """(N,) segment of each vertex -> (S, N) the matrix whose product with vertices (B, N, 3)
    gives each segment's vertex centroid (B, S, 3) (a row of zeros for a segment with none)."""
    seg = torch.as_tensor(np.asarray(segment_of_vertex), dtype=torch.long)
    onehot = torch.nn.functional.one_hot(seg, len(SEGMENTS)).T.to(torch.float64)
    return onehot / onehot.sum(1, keepdim=True).clamp_min(1)


#: the feet's segments (left, right)
FEET = (SEGMENTS.index("foot.L"), SEGMENTS.index("foot.R"))


def feet_apart_m(centres: torch.Tensor) -> torch.Tensor:
    """(B, S, 3) segment centres -> (B,) the horizontal distance (m) between the feet's."""
    return (centres[:, FEET[0], :2] - centres[:, FEET[1], :2]).norm(dim=-1)


def free_hand_ids(sk: Skeleton) -> np.ndarray:
    """The free (left) hand's vertex indices."""
    return np.flatnonzero(np.asarray(sk.segment_of_vertex) == SEGMENTS.index("hand.L"))


def centre_of_mass(centres: torch.Tensor, segment_mass: torch.Tensor) -> torch.Tensor:
    """(B, S, 3) segment centres, (S,) masses -> (B, 3)."""
    return (centres * segment_mass[:, None]).sum(1) / segment_mass.sum()


#: the joints whose gravity torques make the static effort
EFFORT_JOINTS = ("lumbar", "hip.L", "hip.R", "knee.L", "knee.R", "shoulder.L", "shoulder.R")
_UPPER = ["head", "trunk"] + [f"{p}.{s}" for p in ("upperarm", "forearm", "hand") for s in "LR"]
#: per effort joint: the segments beyond it (away from the floor for the spine and the legs,
#: the arm for a shoulder) and the share of their weight it carries
_BEYOND = {
    "lumbar": (_UPPER, 1.0),
    **{f"hip.{s}": (_UPPER, 0.5) for s in "LR"},
    **{f"knee.{s}": (_UPPER + [f"thigh.{s}"], 0.5) for s in "LR"},
    **{f"shoulder.{s}": ([f"upperarm.{s}", f"forearm.{s}", f"hand.{s}"], 1.0) for s in "LR"},
}


def effort_weights(segment_mass: torch.Tensor) -> torch.Tensor:
    """(S,) segment masses (kg) -> (7, S): the mass each :data:`EFFORT_JOINTS` joint carries
    of each segment."""
    w = torch.zeros(len(EFFORT_JOINTS), len(SEGMENTS), dtype=segment_mass.dtype)
    for i, joint in enumerate(EFFORT_JOINTS):
        parts, share = _BEYOND[joint]
        for part in parts:
            w[i, SEGMENTS.index(part)] = share
    return w.to(segment_mass.device) * segment_mass


def gravity_torques(
    centres: torch.Tensor,
    joints: torch.Tensor,
    weights: torch.Tensor,
    effort_joint_ids: list[int] | torch.Tensor,
) -> torch.Tensor:
    """(B, S, 3) segment centres, (B, J, 3) joints, (7, S) :func:`effort_weights`, the 7 joints'
    indices (7,) -> (B, 7) gravity torques (N m): the weight beyond each joint times its
    horizontal lever arm."""
    mass = weights.sum(1)  # (7,)
    com = (weights @ centres) / mass[:, None]  # (B, 7, 3)
    lever = (com - joints[:, effort_joint_ids])[..., :2].norm(dim=-1)
    return mass * GRAVITY_M_S2 * lever


def support_margin_m(vertices: np.ndarray, com: np.ndarray, band_m: float = CONTACT_BAND_M):
    """(V, 3), (3,) -> signed distance (m) of the centre of mass, on the floor plane, to the
    convex hull of the vertices within ``band_m`` of the floor: positive inside."""
    contact = vertices[vertices[:, 2] <= band_m, :2]
    c = com[:2]
    if len(contact) == 0:
        return -np.inf
    try:
        hull = ConvexHull(contact)
    except QhullError:  # fewer than three contacts, or on a line: the nearest one decides
        return -float(np.linalg.norm(contact - c, axis=1).min())
    eq = hull.equations  # n.x + d <= 0 inside, unit n
    inside = -(eq[:, :2] @ c + eq[:, 2])
    if (inside >= 0).all():
        return float(inside.min())
    pts = contact[hull.vertices]
    a, e = pts, np.roll(pts, -1, axis=0) - pts
    t = np.clip(((c - a) * e).sum(1) / np.maximum((e * e).sum(1), 1e-18), 0, 1)
    return -float(np.linalg.norm(a + t[:, None] * e - c, axis=1).min())


@dataclass
class PostureModel:
    """A body prepared for the measures: its skeleton, segment masses (kg), flat-footed reach
    (m) and the static effort of its rest pose (N m)."""

    skeleton: Skeleton
    segment_mass_kg: np.ndarray  # (S,)
    flat_reach_m: float
    #: the lowest object centre reached with straight legs: the trunk flexed 45 deg at the
    #: hips, the arm hanging (0.60 m for the mean adult)
    stoop_reach_m: float = 0.0
    rest_effort_nm: float = 0.0
    #: the rest pose's neck flexion: REBA's neutral neck (the cervical joints lean forward)
    rest_neck_deg: float = 0.0
    #: the hip joints' distance at rest (m): the unit of the stance width
    hip_width_m: float = 0.0

    @classmethod
    def for_body(cls, body: BodyModel) -> PostureModel:
        """Measured once per body model (cached while the body lives)."""
        cached = _MODELS.get(body)
        if cached is None:
            cached = _MODELS[body] = cls._measure(body)
        return cached

    @classmethod
    def _measure(cls, body: BodyModel) -> PostureModel:
        sk = body.skeleton
        device = next(iter(body.buffers())).device
        with torch.no_grad():
            out = body(torch.zeros(1, body.num_body_joints, 3, device=device))
        v = out.vertices[0].cpu().double().numpy()
        j = out.joints[0].cpu().double().numpy()
        lift = -v[:, 2].min()
        v[:, 2] += lift
        j[:, 2] += lift
        f = np.asarray(body.faces)
        a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        volume = abs(float((a * np.cross(b, c)).sum()) / 6.0)
        mass = volume * BODY_DENSITY_KG_M3
        shares = np.array([SEGMENT_MASS_SHARE[s.split(".")[0]] for s in SEGMENTS])
        # the arm raised straight up, flat-footed: shoulder height plus the arm's segments
        chain = [j[sk.joints[n]] for n in ("shoulder.R", "elbow.R", "wrist.R", "hand.R")]
        arm = sum(np.linalg.norm(q - p) for p, q in zip(chain[:-1], chain[1:], strict=True))
        hips_z = float(np.mean([j[sk.joints[f"hip.{s}"], 2] for s in "LR"]))
        trunk = float(chain[0][2]) - hips_z
        stoop = hips_z + trunk * np.cos(np.radians(STOOP_DEG)) - arm
        model = cls(sk, shares * mass, float(chain[0][2] + arm), float(stoop))
        model.rest_effort_nm = float(model.effort(v[None], j[None])[0])
        model.rest_neck_deg = float(_body_frame(j[None], sk)[2][0])
        model.hip_width_m = float(np.linalg.norm(j[sk.joints["hip.L"]] - j[sk.joints["hip.R"]]))
        return model

    @property
    def mass_kg(self) -> float:
        return float(self.segment_mass_kg.sum())

    def centres_and_com(self, vertices: np.ndarray) -> tuple[torch.Tensor, np.ndarray]:
        """(K, V, 3) -> segment centres (K, S, 3) (float64 tensor) and centres of mass (K, 3)."""
        v = torch.as_tensor(np.asarray(vertices), dtype=torch.float64)
        centres = segment_average(self.skeleton.segment_of_vertex) @ v
        mass = torch.as_tensor(self.segment_mass_kg, dtype=torch.float64)
        return centres, centre_of_mass(centres, mass).numpy()

    def effort(self, vertices: np.ndarray, joints: np.ndarray) -> np.ndarray:
        """(K, V, 3), (K, J, 3) -> (K,) summed gravity torques (N m) at :data:`EFFORT_JOINTS`."""
        centres, _ = self.centres_and_com(vertices)
        weights = effort_weights(torch.as_tensor(self.segment_mass_kg, dtype=torch.float64))
        j = torch.as_tensor(np.asarray(joints), dtype=torch.float64)
        ids = [self.skeleton.joints[n] for n in EFFORT_JOINTS]
        return gravity_torques(centres, j, weights, ids).sum(1).numpy()


def _body_frame(joints: np.ndarray, sk: Skeleton):
    """(K, J, 3) -> lateral (towards the left) and forward unit vectors (K, 3), both
    horizontal, from the hips; and the neck's signed flexion from the trunk (K,) degrees."""
    J = {k: joints[:, i] for k, i in sk.joints.items()}
    lateral = J["hip.L"] - J["hip.R"]
    lateral[:, 2] = 0
    lateral = _unit(lateral)
    forward = _unit(np.cross(lateral, np.array([0.0, 0.0, 1.0])))
    trunk, neck = _unit(J["neck"] - J["pelvis"]), _unit(J["head"] - J["neck"])
    sign = np.where((neck * np.cross(lateral, trunk)).sum(1) >= 0, 1.0, -1.0)
    return lateral, forward, sign * _angle_deg(neck, trunk)


def knee_flexion_deg(joints: np.ndarray, sk: Skeleton) -> np.ndarray:
    """(K, J, 3) -> (K, 2) flexion of the left and right knee, degrees (0: straight)."""
    J = {k: joints[:, i] for k, i in sk.joints.items()}
    return np.stack(
        [
            180 - _angle_deg(J[f"hip.{s}"] - J[f"knee.{s}"], J[f"ankle.{s}"] - J[f"knee.{s}"])
            for s in "LR"
        ],
        1,
    )


def free_arm_abduction_deg(joints: np.ndarray, sk: Skeleton) -> np.ndarray:
    """(K, J, 3) -> (K,) how far (degrees) the free (left) upper arm points out to the left:
    the arcsine of its direction's component along the body's lateral axis (REBA's
    abduction; 0 hanging or reaching forward, 90 straight out sideways)."""
    lateral, _, _ = _body_frame(joints, sk)
    arm = _unit(joints[:, sk.joints["elbow.L"]] - joints[:, sk.joints["shoulder.L"]])
    return np.degrees(np.arcsin(np.clip((arm * lateral).sum(1), -1, 1)))


def free_hand_elevation_deg(joints: np.ndarray, sk: Skeleton) -> np.ndarray:
    """(K, J, 3) -> (K,) the free (left) arm's shoulder -> wrist from straight down, degrees
    (0 hanging, 90 held out horizontally, 180 straight up)."""
    arm = _unit(joints[:, sk.joints["wrist.L"]] - joints[:, sk.joints["shoulder.L"]])
    return np.degrees(np.arccos(np.clip(-arm[:, 2], -1, 1)))


def free_hand_rests(
    vertices: np.ndarray, sk: Skeleton, furniture_m: np.ndarray | None = None
) -> np.ndarray:
    """(K, V, 3) posed bodies (floor z = 0) -> (K,) whether the free (left) hand rests on
    something: a vertex of it within :data:`REST_CONTACT_M` of the legs, hips or trunk, or of
    the floor; or furniture_m (K,), the hand's distance to the furniture, within it."""
    seg = np.asarray(sk.segment_of_vertex)
    hand = free_hand_ids(sk)
    rest = np.flatnonzero(np.isin(seg, [SEGMENTS.index(s) for s in _REST_SEGMENTS]))
    out = np.zeros(len(vertices), bool)
    for k, v in enumerate(vertices):
        h = v[hand]
        if h[:, 2].min() <= REST_CONTACT_M or (
            furniture_m is not None and furniture_m[k] <= REST_CONTACT_M
        ):
            out[k] = True
            continue
        body = v[rest]  # only the part in the box about the hand can touch it
        lo, hi = h.min(0) - REST_CONTACT_M, h.max(0) + REST_CONTACT_M
        body = body[((body >= lo) & (body <= hi)).all(1)]
        if len(body):
            gap = cKDTree(body).query(h, distance_upper_bound=REST_CONTACT_M)[0]
            out[k] = bool(np.isfinite(gap).any())
    return out


def _reba_rows(joints: np.ndarray, sk: Skeleton, feet_bearing: np.ndarray, rest_neck_deg: float):
    """(K, J, 3) joints -> per sample the REBA score and its parts."""
    J = {k: joints[:, i] for k, i in sk.joints.items()}
    up = np.array([0.0, 0.0, 1.0])
    lateral, forward, neck_flex = _body_frame(joints, sk)
    trunk = J["neck"] - J["pelvis"]
    trunk_forward = _unit(np.cross(lateral, _unit(trunk)))  # the chest's way, bent with it
    t_angle = _angle_deg(trunk, up[None])
    t_flex = np.where((trunk * forward).sum(1) >= 0, t_angle, -t_angle)
    t_side = np.degrees(np.arcsin(np.clip(np.abs((_unit(trunk) * lateral).sum(1)), 0, 1)))
    shoulders = J["shoulder.L"] - J["shoulder.R"]
    t_twist = _angle_deg(shoulders[:, :2], lateral[:, :2])
    neck = J["head"] - J["neck"]
    n_flex = neck_flex - rest_neck_deg
    n_side = np.degrees(np.arcsin(np.clip(np.abs((_unit(neck) * lateral).sum(1)), 0, 1)))
    knee = knee_flexion_deg(joints, sk).max(1)
    rows = []
    for k in range(len(joints)):
        trunk_s = reba_trunk_score(t_flex[k], t_side[k] > BEND_DEG or t_twist[k] > BEND_DEG)
        neck_s = reba_neck_score(n_flex[k], n_side[k] > BEND_DEG)
        legs_s = reba_legs_score(bool(feet_bearing[k].all()), knee[k])
        best_b = 0
        for s, outward in (("L", 1.0), ("R", -1.0)):
            arm = J[f"elbow.{s}"][k] - J[f"shoulder.{s}"][k]
            down = -_unit(trunk[k])
            elevation = float(_angle_deg(arm, down))
            flex = elevation if arm @ trunk_forward[k] >= -1e-9 else -elevation
            out_deg = np.degrees(np.arcsin(np.clip(outward * (_unit(arm) @ lateral[k]), -1, 1)))
            ua = reba_upper_arm_score(flex, out_deg > 45.0 - 1e-9 and elevation > 20)
            elbow = 180 - float(
                _angle_deg(
                    J[f"shoulder.{s}"][k] - J[f"elbow.{s}"][k],
                    J[f"wrist.{s}"][k] - J[f"elbow.{s}"][k],
                )
            )
            wrist = float(
                _angle_deg(
                    J[f"wrist.{s}"][k] - J[f"elbow.{s}"][k], J[f"hand.{s}"][k] - J[f"wrist.{s}"][k]
                )
            )
            la, wr = reba_lower_arm_score(elbow), reba_wrist_score(wrist)
            b = REBA_TABLE_B[la - 1, min(ua, 6) - 1, wr - 1]
            if b > best_b:
                best_b, worst = b, (ua, la, wr)
        rows.append(
            {
                "reba": reba_score(trunk_s, neck_s, legs_s, *worst),
                "reba_parts": {
                    "trunk": trunk_s,
                    "neck": neck_s,
                    "legs": legs_s,
                    "upper_arm": worst[0],
                    "lower_arm": worst[1],
                    "wrist": worst[2],
                },
                "trunk_flexion_deg": float(t_flex[k]),
            }
        )
    return rows


def posture_measures(
    vertices: np.ndarray,
    joints: np.ndarray,
    model: PostureModel,
    object_height_m: float,
    free_arm: bool = True,
    free_hand_furniture_m: np.ndarray | None = None,
) -> list[dict]:
    """One row of :data:`POSTURE_KEYS` (and REBA's parts) per posed sample: vertices (K, V, 3),
    joints (K, J, 3) in the world (floor z = 0); object_height_m: the object's centre height;
    free_arm: False for two-handed grasps (no arm is free: its measures are never raised);
    free_hand_furniture_m (K,): the free hand's distance to the furniture (m), where known
    (a hand resting on it is not held up)."""
    sk = model.skeleton
    vertices, joints = np.asarray(vertices, np.float64), np.asarray(joints, np.float64)
    centres, com = model.centres_and_com(vertices)
    feet_apart = feet_apart_m(centres).numpy()
    effort = model.effort(vertices, joints) - model.rest_effort_nm
    seg = sk.segment_of_vertex
    feet = {s: seg == SEGMENTS.index(f"foot.{s}") for s in "LR"}
    free_knee = free_knee_flexion_deg(object_height_m, model.stoop_reach_m)
    abduction = free_arm_abduction_deg(joints, sk)
    elevation = free_hand_elevation_deg(joints, sk)
    rests = free_hand_rests(vertices, sk, free_hand_furniture_m)
    rows_geo, bearing = [], []
    for k in range(len(vertices)):
        v = vertices[k]
        touching = v[:, 2] <= CONTACT_BAND_M
        foot_down = np.array([touching[feet[s]].any() for s in "LR"])
        only_feet = not (touching & ~(feet["L"] | feet["R"])).any()
        heels_up = all(
            v[sk.heels[s], 2].min() > HEEL_LIFT_M for s, d in zip("LR", foot_down, strict=True) if d
        )
        on_toes = bool(foot_down.any() and only_feet and heels_up)
        margin = support_margin_m(v, com[k]) * 100
        left_up = joints[k, sk.joints["wrist.L"], 2] > joints[k, sk.joints["shoulder.L"], 2]
        trunk = joints[k, sk.joints["neck"]] - joints[k, sk.joints["pelvis"]]
        knee = float(knee_flexion_deg(joints[k : k + 1], sk).max())
        rows_geo.append(
            {
                "balanced": bool(margin >= -BALANCE_TOLERANCE_CM),
                "balance_margin_cm": float(max(margin, -1e3)),
                "free_arm_raised": bool(left_up and free_arm),
                "on_toes": on_toes,
                "needless_toes": bool(on_toes and object_height_m <= model.flat_reach_m),
                "knee_flexion_deg": knee,
                "needless_crouch": bool(knee > free_knee + NEEDLESS_CROUCH_EXTRA_DEG),
                "free_arm_out": bool(abduction[k] > ABDUCTED_DEG and free_arm),
                "free_hand_elevation_deg": float(elevation[k]),
                "free_arm_lifted": bool(elevation[k] > LIFTED_DEG and not rests[k] and free_arm),
                "feet_apart_cm": float(feet_apart[k] * 100),
                "wide_stance": bool(feet_apart[k] > WIDE_STANCE_HIP_WIDTHS * model.hip_width_m),
                "lean_deg": float(_angle_deg(trunk, np.array([0.0, 0.0, 1.0]))),
                "static_effort_nm": float(effort[k]),
            }
        )
        bearing.append(foot_down)
    bearing = np.array(bearing).reshape(len(vertices), 2)
    reba = _reba_rows(joints, sk, bearing, model.rest_neck_deg)
    rows = []
    for geo, rb in zip(rows_geo, reba, strict=True):
        row = {**geo, **rb}
        faults = (
            "free_arm_raised",
            "free_arm_out",
            "free_arm_lifted",
            "needless_toes",
            "needless_crouch",
            "wide_stance",
        )
        row["plausible"] = bool(row["balanced"] and not any(row[f] for f in faults))
        rows.append(row)
    return rows


def aggregate_posture(rows: list[dict]) -> dict[str, float]:
    """Means over the samples (best first): the shares in percent, ``top1_plausible_pct`` of the
    first (best) sample, the rest in their units."""
    if not rows:
        return {}

    def mean(key: str) -> float:  # rows of older results may lack the newer measures
        values = [r[key] for r in rows if key in r]
        return float(np.mean(values)) if values else float("nan")

    pct = lambda key: 100.0 * mean(key)  # noqa: E731
    return {
        "plausible_pct": pct("plausible"),
        "top1_plausible_pct": 100.0 * float(rows[0]["plausible"]),
        "balanced_pct": pct("balanced"),
        "free_arm_raised_pct": pct("free_arm_raised"),
        "needless_toes_pct": pct("needless_toes"),
        "needless_crouch_pct": pct("needless_crouch"),
        "free_arm_out_pct": pct("free_arm_out"),
        "free_arm_lifted_pct": pct("free_arm_lifted"),
        "wide_stance_pct": pct("wide_stance"),
        "feet_apart_cm": mean("feet_apart_cm"),
        "knee_flexion_deg": mean("knee_flexion_deg"),
        "lean_deg": mean("lean_deg"),
        "static_effort_nm": mean("static_effort_nm"),
        "reba_mean": mean("reba"),
    }
