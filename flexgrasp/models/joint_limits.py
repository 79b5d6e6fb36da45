"""Anatomical joint limits with a differentiable penalty and a clamp.

Limits are boxes on the axis-angle components of each joint, in the backend's joint frame.
For anny the frame is the bone's local frame at the reference (A-)pose ('local-bone'); we
measured what each axis does by rotating the bones of the right side (see
``tests/test_joint_limits.py``): x is flexion/extension (+x flexes the knee, elbow, spine,
neck, fingers and extends the hip), y is the twist along the bone, z is abduction/adduction
(+z abducts the right hip and adducts the right shoulder). The left side mirrors the right:
same x, negated y and z.

The ranges are this project's reading of published active ranges of motion for adults
(AAOS goniometry norms, Kapandji's "The Physiology of the Joints"); a range of motion that
spans several anny bones (spine, neck) is split evenly across them, and the twist bones
(``*02``) carry the segment's axial rotation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

# (x, y, z) ranges in degrees for the right side (or the midline).
_Range = tuple[tuple[float, float], tuple[float, float], tuple[float, float]]
_TIGHT = (-3.0, 3.0)

ANNY_RIGHT_LIMITS_DEG: dict[str, _Range] = {
    # legs: hip flexion 120, extension 25, abduction 45, adduction 25, rotation 40
    "upperleg01": ((-120.0, 25.0), (-40.0, 40.0), (-25.0, 45.0)),
    "upperleg02": (_TIGHT, (-20.0, 20.0), _TIGHT),
    "lowerleg01": ((0.0, 145.0), (-15.0, 15.0), _TIGHT),  # knee
    "lowerleg02": (_TIGHT, (-15.0, 15.0), _TIGHT),
    "foot": ((-20.0, 50.0), (-15.0, 15.0), (-20.0, 20.0)),  # dorsi 20, plantar 50
    # spine (5 bones): flexion 80, extension 30, lateral 35, rotation 45 in total
    **{f"spine0{i}": ((-6.0, 16.0), (-9.0, 9.0), (-7.0, 7.0)) for i in range(1, 6)},
    # neck + head (4 bones): flexion 50, extension 60, lateral 45, rotation 80 in total
    **{f"neck0{i}": ((-15.0, 12.5), (-20.0, 20.0), (-11.0, 11.0)) for i in range(1, 4)},
    "head": ((-15.0, 12.5), (-20.0, 20.0), (-11.0, 11.0)),
    # shoulder girdle: elevation/protraction of the clavicle, small deltoid bone
    "clavicle": ((-15.0, 15.0), (-10.0, 10.0), (-15.0, 15.0)),
    "shoulder01": ((-10.0, 10.0), (-10.0, 10.0), (-10.0, 10.0)),
    # gleno-humeral from the 45-degree A-pose: flexion 150, extension 50, rotation 80,
    # abduction (-z) 120 more, adduction (+z) 50 (to the side and across)
    "upperarm01": ((-50.0, 150.0), (-80.0, 80.0), (-120.0, 50.0)),
    "upperarm02": (_TIGHT, (-30.0, 30.0), _TIGHT),
    "lowerarm01": ((-15.0, 135.0), (-10.0, 10.0), (-5.0, 5.0)),  # elbow
    "lowerarm02": (_TIGHT, (-80.0, 80.0), _TIGHT),  # pronation / supination
    "wrist": ((-70.0, 70.0), (-10.0, 10.0), (-30.0, 30.0)),
    # thumb: CMC, MCP, IP
    "finger1-1": ((-30.0, 50.0), (-40.0, 40.0), (-40.0, 40.0)),
    "finger1-2": ((-10.0, 60.0), (-10.0, 10.0), (-15.0, 15.0)),
    "finger1-3": ((-15.0, 80.0), (-5.0, 5.0), (-5.0, 5.0)),
    # palm: ring and little metacarpals cup a little
    "metacarpal1": ((-5.0, 5.0), (-5.0, 5.0), (-5.0, 5.0)),
    "metacarpal2": ((-5.0, 5.0), (-5.0, 5.0), (-5.0, 5.0)),
    "metacarpal3": ((-5.0, 15.0), (-5.0, 5.0), (-5.0, 5.0)),
    "metacarpal4": ((-5.0, 20.0), (-5.0, 5.0), (-5.0, 5.0)),
    # fingers: MCP flexion 90 / hyperextension 20 / spread 20, PIP 110, DIP 80
    **{f"finger{d}-1": ((-20.0, 90.0), (-10.0, 10.0), (-20.0, 20.0)) for d in range(2, 6)},
    **{f"finger{d}-2": ((-5.0, 110.0), (-5.0, 5.0), (-5.0, 5.0)) for d in range(2, 6)},
    **{f"finger{d}-3": ((-5.0, 80.0), (-5.0, 5.0), (-5.0, 5.0)) for d in range(2, 6)},
}


def anny_limits_deg(bone: str) -> np.ndarray:
    """(3, 2) [lower, upper] degrees per axis for an anny bone label such as 'wrist.L'."""
    base, _, side = bone.partition(".")
    if base not in ANNY_RIGHT_LIMITS_DEG:
        raise KeyError(f"no joint limits for anny bone '{bone}'")
    lim = np.array(ANNY_RIGHT_LIMITS_DEG[base], dtype=np.float64)
    if side == "L":  # mirror: same x, negated y and z
        lim[1:] = -lim[1:, ::-1]
    return lim


@dataclass
class JointLimits:
    """Box limits on axis-angle components.

    lower, upper: (J, 3) radians, for the joints named in ``names`` (in pose order).
    """

    names: list[str]
    lower: torch.Tensor
    upper: torch.Tensor

    @classmethod
    def for_anny(cls, bones: list[str]) -> JointLimits:
        lim = np.deg2rad(np.stack([anny_limits_deg(b) for b in bones]))
        return cls(
            names=list(bones),
            lower=torch.tensor(lim[:, :, 0], dtype=torch.float32),
            upper=torch.tensor(lim[:, :, 1], dtype=torch.float32),
        )

    def mirrored(self, names: list[str]) -> JointLimits:
        """The limits of the mirror-image joints ``names`` (in this order): the same x
        range, the y and z ranges negated (``models/mirror.py``'s rule, as anny's left side)."""
        flip = self.lower.new_tensor([1.0, -1.0, -1.0])
        lo, hi = self.lower * flip, self.upper * flip
        return JointLimits(list(names), torch.minimum(lo, hi), torch.maximum(lo, hi))

    def to(self, device: torch.device | str) -> JointLimits:
        return JointLimits(self.names, self.lower.to(device), self.upper.to(device))

    def violation(self, pose: torch.Tensor) -> torch.Tensor:
        """(B, J, 3) radians by which each component lies outside its range (0 inside)."""
        lo, hi = self.lower.to(pose), self.upper.to(pose)
        return torch.relu(lo - pose) + torch.relu(pose - hi)

    def penalty(self, pose: torch.Tensor) -> torch.Tensor:
        """(B,) sum of squared violations (radians^2); differentiable, zero inside the limits."""
        return self.violation(pose).square().sum(dim=(-1, -2))

    def clamp(self, pose: torch.Tensor) -> torch.Tensor:
        """(B, J, 3) pose projected into the limits (straight-through gradient inside)."""
        return torch.maximum(torch.minimum(pose, self.upper.to(pose)), self.lower.to(pose))

    def within(self, pose: torch.Tensor, tol_rad: float = 1e-4) -> torch.Tensor:
        """(B,) True where every component is within its limits."""
        return (self.violation(pose) <= tol_rad).all(dim=-1).all(dim=-1)

    def sample(self, count: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """(count, J, 3) uniform samples inside the box."""
        u = torch.rand((count, *self.lower.shape), generator=generator)
        return self.lower + u * (self.upper - self.lower)
