"""A left-hand grasp prior from a right-hand one, by mirroring (``models/mirror.py``).

The usual way to reuse a right-hand grasp model for the left hand (as done with GrabNet): the
object is reflected (x -> -x in the world), the right-hand prior grasps the reflection, and
the grasp is reflected back. The reflection is exact, so for one object the left prior's
measures equal the right prior's on that object's mirror image; on the held-out objects, which
are not symmetric, they differ a little (``flexgrasp eval grasp-prior --hand left``, README
"The priors").
"""

from __future__ import annotations

import numpy as np
import torch

from flexgrasp.geometry.rotations import as_rotmat
from flexgrasp.models.mirror import MirroredHand, mirror_faces, mirror_points, mirror_rotmat
from flexgrasp.priors.base import Grasp, GraspPrior


class MirroredGraspPrior(GraspPrior):
    """Left-hand grasps: ``right`` (a right-hand :class:`GraspPrior`) seen in a mirror.

    ``prepare`` encodes the reflected object; ``decode`` reflects the approach rotation alpha
    (M A M), decodes the right hand's grasp of the reflection and reflects it back: the wrist
    frame M R M, the wrist position and vertices x -> -x, the finger rotations M R_j M. The
    result is a :class:`Grasp` of :attr:`hand`, the mirror image of the right hand model."""

    def __init__(self, right: GraspPrior):
        super().__init__()
        self.right = right
        self.hand = MirroredHand(right.hand)
        self.latent_dim = right.latent_dim

    def prepare(self, object_vertices: np.ndarray, object_faces: np.ndarray | None = None):
        faces = None if object_faces is None else mirror_faces(object_faces)
        return self.right.prepare(mirror_points(np.asarray(object_vertices)), faces)

    def decode(
        self,
        latent: torch.Tensor,
        alpha: torch.Tensor,
        prepared,
        vertex_ids: torch.Tensor | None = None,
        refine_iters: int | None = None,
    ) -> Grasp:
        g = self.right.decode(
            latent,
            mirror_rotmat(as_rotmat(alpha, 2)),
            prepared,
            vertex_ids=vertex_ids,
            refine_iters=refine_iters,
        )
        return Grasp(
            global_orient=mirror_rotmat(g.global_orient),
            transl=mirror_points(g.transl),
            vertices=mirror_points(g.vertices),
            hand_rotmat=mirror_rotmat(g.hand_rotmat),
        )
