"""The embedded default humans: the anny body and its right-hand part model (Apache-2.0).

Both are thin differentiable layers over anny's kinematics with the shape baked once at
construction: a forward pass is forward kinematics over the bones plus linear blend
skinning of only the requested vertices, which is what makes 500 bodies per iteration
affordable on a CPU.

anny builds a ~1.4 GB cache on its first construction (1-2 min); set ``ANNY_CACHE_DIR`` to
keep it somewhere else. Later constructions take about a second.
"""

from __future__ import annotations

import functools
import warnings

import numpy as np
import torch

from flexgrasp.config import MEAN_ADULT_PHENOTYPE
from flexgrasp.geometry.rotations import as_rotmat
from flexgrasp.geometry.warp_kernels import csr_matmul, quiet_warp, tree_transforms
from flexgrasp.models.base import (
    SEGMENTS,
    BodyModel,
    BodyVertexSets,
    HandModel,
    ModelOutput,
    Rig,
    Skeleton,
)
from flexgrasp.models.joint_limits import JointLimits
from flexgrasp.models.mirror import MIRROR, mirror_name
from flexgrasp.models.vertex_sets import (
    head_gaze_points,
    heel_vertices,
    lowest_vertices,
    segments_of_vertices,
    subsample_mesh,
    wrist_region,
)

_SIDE_BODY = [
    "upperleg01",
    "upperleg02",
    "lowerleg01",
    "lowerleg02",
    "foot",
    "clavicle",
    "shoulder01",
    "upperarm01",
    "upperarm02",
    "lowerarm01",
    "lowerarm02",
    "wrist",
]
_MID_BODY = [
    "spine05",
    "spine04",
    "spine03",
    "spine02",
    "spine01",
    "neck01",
    "neck02",
    "neck03",
    "head",
]

#: anny bones driven by ``body_pose`` (the pose prior's domain), in order
ANNY_BODY_JOINTS: list[str] = (
    _MID_BODY + [f"{b}.L" for b in _SIDE_BODY] + [f"{b}.R" for b in _SIDE_BODY]
)
#: right-hand finger bones, shared 1:1 by the body and the hand model
ANNY_HAND_JOINTS: list[str] = [
    "finger1-1.R",
    "finger1-2.R",
    "finger1-3.R",
    "metacarpal1.R",
    "finger2-1.R",
    "finger2-2.R",
    "finger2-3.R",
    "metacarpal2.R",
    "finger3-1.R",
    "finger3-2.R",
    "finger3-3.R",
    "metacarpal3.R",
    "finger4-1.R",
    "finger4-2.R",
    "finger4-3.R",
    "metacarpal4.R",
    "finger5-1.R",
    "finger5-2.R",
    "finger5-3.R",
]
# a list, not a set: the order of the weight sums must not depend on PYTHONHASHSEED
_HAND_BONES = [*ANNY_HAND_JOINTS, "wrist.R"]


@functools.lru_cache(maxsize=4)
def _load_anny(rig: str, topology: str):
    quiet_warp()  # anny skins with Warp, whose banner and module loads would go to stdout
    import anny  # after quiet_warp: importing anny starts Warp

    return anny.Anny(rig=rig, topology=topology, pose_parameterization="local-bone").to(
        dtype=torch.float32
    )


class _SkinningMatrix:
    """The skinning GEMM's constant matrix G (K, 4 bones): each vertex has at most four
    bones, so G is ~97 % zeros. On the CPU G and G^T are kept as CSR: the product and its
    gradient cost ~4x less than dense at 500 bodies x 944 vertices (4.4 against 16 ms,
    forward and backward), and less at any count: 1 / 8 / 32 bodies 0.73 / 1.1 / 4.1 M
    against 13 / 5.8 / 18 M instructions (one thread), 0.67 / 0.18 / 0.47 against 3.7 / 2.4
    / 2.5 ms (two). Dense below 32 bodies, as before session 28, cost the finishing steps
    (16 bodies) ~2 G instructions an instance."""

    def __init__(self, dense: torch.Tensor):
        self.dense = dense
        self.sparse = self.sparse_t = None
        if dense.device.type == "cpu":
            with warnings.catch_warnings():  # "sparse CSR support is in beta"
                warnings.simplefilter("ignore", UserWarning)
                self.sparse = dense.to_sparse_csr()
                self.sparse_t = dense.t().contiguous().to_sparse_csr()
            # the same matrices as the arrays of warp_kernels.csr_matmul
            self.parts, self.parts_t = (_csr_parts(m) for m in (self.sparse, self.sparse_t))

    def __len__(self) -> int:
        return len(self.dense)

    def matmul(self, t: torch.Tensor) -> torch.Tensor:
        """G (K, C) @ t (C, N) -> (K, N), differentiable w.r.t. ``t``."""
        if self.sparse is None or t.dtype != self.dense.dtype:
            return self.dense @ t
        return _SparseProduct.apply(t, self)


def _csr_parts(m: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A CSR tensor's row starts and columns (int32) and values, contiguous."""
    return (
        m.crow_indices().to(torch.int32).contiguous(),
        m.col_indices().to(torch.int32).contiguous(),
        m.values().contiguous(),
    )


def _sparse_times(sparse: torch.Tensor, parts, dense: torch.Tensor) -> torch.Tensor:
    """sparse @ dense: one C++ loop over the rows where Warp is usable (bitwise torch's
    product, ~4x fewer instructions), else torch's."""
    out = csr_matmul(*parts, dense)
    return sparse @ dense if out is None else out


class _SparseProduct(torch.autograd.Function):
    @staticmethod
    def forward(ctx, t, g: _SkinningMatrix):
        ctx.g = g
        return _sparse_times(g.sparse, g.parts, t)

    @staticmethod
    def backward(ctx, grad):
        return _sparse_times(ctx.g.sparse_t, ctx.g.parts_t, grad.contiguous()), None


class _AnnyLayer(torch.nn.Module):
    """Baked-shape anny: kinematics + dense-weight skinning of a vertex subset."""

    def __init__(self, rig: str, topology: str, phenotype: dict[str, float]):
        super().__init__()
        model = _load_anny(rig, topology)
        unknown = set(phenotype) - set(model.phenotype_labels)
        if unknown:
            raise ValueError(
                f"unknown anny phenotype keys {sorted(unknown)}; known: {model.phenotype_labels}"
            )
        for key, val in phenotype.items():
            if not 0.0 <= float(val) <= 1.0:
                raise ValueError(f"anny phenotype '{key}' must lie in [0, 1], got {val}")
        with torch.no_grad():
            rest = model(phenotype_kwargs={k: float(v) for k, v in phenotype.items()})
        self.bone_labels: list[str] = list(model.bone_labels)
        self.bone_parents = [int(p) for p in model.bone_parents]
        self.register_buffer("rest_vertices", rest["rest_vertices"][0].clone())
        self.register_buffer("rest_bone_poses", rest["rest_bone_poses"][0].clone())
        self.register_buffer("reference_orientations", model.reference_bone_orientations.clone())
        n_v, n_b = self.rest_vertices.shape[0], len(self.bone_labels)
        dense = torch.zeros(n_v, n_b)
        dense.scatter_add_(1, model.vertex_bone_indices.long(), model.vertex_bone_weights.float())
        self.register_buffer("skin_weights", dense)  # (V, bones), rows sum to 1
        self.faces = model.get_triangular_faces().cpu().numpy().astype(np.int64)
        self.base_mesh_vertex_indices = model.base_mesh_vertex_indices.cpu().numpy()
        self._bake_kinematics()
        self._gather_cache: dict[tuple[int, ...], torch.Tensor] = {}
        self._root_index = torch.zeros(1, dtype=torch.long)
        self._skin_cache: dict[tuple[int, ...] | None, tuple[torch.Tensor, _SkinningMatrix]] = {}

    def _apply(self, fn, *args, **kwargs):  # a move to another device empties the caches
        self._gather_cache.clear()
        self._skin_cache.clear()
        return super()._apply(fn, *args, **kwargs)

    def bone_index(self, names: list[str]) -> torch.Tensor:
        return torch.tensor([self.bone_labels.index(n) for n in names], dtype=torch.long)

    def _bake_kinematics(self) -> None:
        """Per-bone constants of anny's 'local-bone' chain W_c = W_p K_c D_c (root W_0 = D_0),
        K_c = Q_p^-1 Q_c from the reference poses Q (see anny.utils.kinematics)."""
        R = self.rest_bone_poses[:, :3, :3].double()
        h = self.rest_bone_poses[:, :3, 3].double()
        U = self.reference_orientations.double()
        parent = torch.tensor([max(p, 0) for p in self.bone_parents])
        A = U @ R.transpose(1, 2)
        A[0] = torch.eye(3, dtype=A.dtype)
        q_off = (A[parent] @ (h - h[parent])[..., None])[..., 0]
        k_rot = U[parent].transpose(1, 2) @ U
        k_t = (U[parent].transpose(1, 2) @ q_off[..., None])[..., 0]
        k_rot[0], k_t[0] = torch.eye(3, dtype=A.dtype), 0.0
        self.register_buffer("_k_rot", k_rot.float(), persistent=False)
        self.register_buffer("_k_t", k_t.float(), persistent=False)
        # anny lists parents before their children (the fused kernel's order)
        assert all(self.bone_parents[b] < b for b in range(1, len(parent)))
        self.register_buffer("_parent_index", parent.to(torch.int32), persistent=False)
        # depth levels: bones of a level only have parents in earlier levels. The chain is
        # computed in level order (each level a contiguous slice), so the per-level constants
        # are sliced once here and each level reads its parents with one index_select.
        depth = [0] * len(parent)
        for b in range(1, len(parent)):
            depth[b] = depth[self.bone_parents[b]] + 1
        levels = [[b for b in range(len(depth)) if depth[b] == d] for d in range(max(depth) + 1)]
        order = [b for level in levels for b in level]
        self.register_buffer("_level_order", torch.tensor(order), persistent=False)
        self.register_buffer("_level_inverse", torch.argsort(torch.tensor(order)), persistent=False)
        bounds = np.cumsum([0] + [len(level) for level in levels])
        self._level_slices = [
            slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)
        ]
        for d, level in enumerate(levels[1:], start=1):
            idx = torch.tensor(level)
            prev = levels[d - 1]
            self.register_buffer(f"_k_rot_{d}", self._k_rot[idx].clone(), persistent=False)
            self.register_buffer(f"_k_t_{d}", self._k_t[idx][:, :, None].clone(), persistent=False)
            self.register_buffer(
                f"_parent_pos_{d}",
                torch.tensor([prev.index(int(parent[b])) for b in level]),
                persistent=False,
            )

    def kinematics(self, rot: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """rot: (B, bones, 3, 3) local rotations -> posed bone rotations (B, bones, 3, 3) and
        heads (B, bones, 3), model frame. One Warp kernel over the chain on the CPU, else one
        batched product per depth level."""
        fused = tree_transforms(rot, self._parent_index, self._k_rot, self._k_t)
        if fused is not None:
            return fused
        return self._kinematics_level_order(rot.index_select(1, self._level_order))

    def _kinematics_level_order(self, rot_lv: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """As :meth:`kinematics`, with ``rot_lv`` and nothing else in level order."""
        dt = rot_lv.dtype
        rs = [rot_lv[:, self._level_slices[0]]]
        ts = [rot_lv.new_zeros(rot_lv.shape[0], rs[0].shape[1], 3)]
        for d in range(1, len(self._level_slices)):
            parent_pos = getattr(self, f"_parent_pos_{d}")
            pr = rs[-1].index_select(1, parent_pos)
            pt = ts[-1].index_select(1, parent_pos)
            k_rot, k_t = getattr(self, f"_k_rot_{d}").to(dt), getattr(self, f"_k_t_{d}").to(dt)
            rs.append(pr @ (k_rot @ rot_lv[:, self._level_slices[d]]))
            ts.append((pr @ k_t).squeeze(-1) + pt)
        inverse = self._level_inverse
        return torch.cat(rs, 1).index_select(1, inverse), torch.cat(ts, 1).index_select(1, inverse)

    def _local_rotations(self, rotations, batch: int) -> torch.Tensor:
        """(B, bones, 3, 3) local rotations: the given ones, identity for the rest; one
        concatenation and one gather (assigning into an identity stack costs an index_put per
        group and a slow accumulating scatter on the way back)."""
        dev, dt = self.rest_vertices.device, self.rest_vertices.dtype
        n_b = len(self.bone_labels)
        groups = [(idx.to(dev), r.to(dt)) for idx, r in (rotations or {}).items()]
        given = (
            torch.cat([idx for idx, _ in groups]) if groups else torch.zeros(0, dtype=torch.long)
        )
        key = tuple(given.tolist())
        cached = self._gather_cache.get(key)
        if cached is None:
            # source slot of every bone: a given rotation, or the identity
            slot = torch.full((n_b,), len(given), dtype=torch.long)
            slot[given] = torch.arange(len(given))
            cached = self._gather_cache[key] = slot.to(dev)
        eye = torch.eye(3, device=dev, dtype=dt).expand(batch, 1, 3, 3)
        stack = torch.cat([*(r for _, r in groups), eye], 1)
        return stack.index_select(1, cached)

    def pose(
        self,
        rotations: dict[torch.Tensor, torch.Tensor] | None,
        batch: int,
        vertex_ids=None,
        world=None,
        placement: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """rotations: {bone indices (n,) -> (B, n, 3, 3)}. Returns vertices (B, K, 3), posed
        bone rotations (B, bones, 3, 3) and bone heads (B, bones, 3), in the model frame (root
        at the origin), or in the world when ``world(rotations, heads)`` or, known before
        the chain, ``placement`` gives the rigid placement (R (B, 3, 3), t (B, 3)): x -> R x +
        t. The placement moves the bones before skinning (the skin weights sum to one), which
        saves a pass over the vertices. ``placement``'s R enters the chain at the root, whose
        head is the origin: every bone's rotation becomes R W_b and its head R h_b, one 3x3
        product per body instead of one per bone (100 bones, 500 bodies: ~2.5 ms a step)."""
        if placement is not None:
            rotations = dict(rotations or {})
            root = [k for k in rotations if bool((k == 0).any())]
            if root:  # the root is driven: R before its own rotation
                idx = root[0]
                at = int(torch.nonzero(idx == 0)[0, 0])
                r = rotations[idx].clone()
                r[:, at] = placement[0].to(r) @ r[:, at]
                rotations[idx] = r
            else:
                root_idx = self._root_index.to(placement[0].device)
                rotations[root_idx] = placement[0][:, None].to(self.rest_vertices.dtype)
        pr, pt = self.kinematics(self._local_rotations(rotations, batch))
        if placement is not None:
            pt = pt + placement[1].to(pt)[:, None]
        elif world is not None:
            R, t = world(pr, pt)
            pr = R[:, None] @ pr
            pt = pt @ R.transpose(1, 2) + t[:, None]
        used, g = self._skinning_matrix(vertex_ids)
        # the posed frames [W_c | t_c] of the bones that move these vertices: G holds each
        # vertex in its bones' rest frames, so the rest poses' inverse is in the constant
        top = torch.cat([pr.index_select(1, used), pt.index_select(1, used)[..., None]], -1)
        t = top.permute(1, 3, 0, 2).reshape(4 * len(used), batch * 3)
        verts = g.matmul(t).reshape(len(g), batch, 3).transpose(0, 1)
        return verts, pr, pt

    def _skinning_matrix(self, vertex_ids) -> tuple[torch.Tensor, _SkinningMatrix]:
        """The bones that move the vertices ``vertex_ids`` (all: None) and the matrix G of
        :meth:`pose`'s skinning GEMM; constant per vertex subset, so cached."""
        dev = self.rest_vertices.device
        ids = None if vertex_ids is None else torch.as_tensor(vertex_ids, dtype=torch.long)
        key = None if ids is None else tuple(ids.reshape(-1).tolist())
        hit = self._skin_cache.get(key)
        if hit is not None:
            return hit
        weights, rest = self.skin_weights, self.rest_vertices
        if ids is not None:
            ids = ids.to(dev)
            weights, rest = weights[ids], rest[ids]
        used = torch.nonzero(weights.sum(0) > 0).squeeze(1)
        # v_k = sum_j w_kj W_j P_j^-1 [r_k; 1] = G_k . T with G[k, (j, c)] = w_kj [l_kj; 1]_c,
        # l_kj = P_j^-1 r_k the vertex in bone j's rest frame and T the posed frames [W_j |
        # t_j]: one GEMM (K, 4 bones) @ (4 bones, B * 3) whose output is the vertices
        # themselves (blending the (B, K, 3, 4) transforms first moved ~12x more memory; the
        # rest poses' inverse taken here saves two 3x3 products per bone and body)
        rest_r = self.rest_bone_poses[used, :3, :3].double()
        rest_t = self.rest_bone_poses[used, :3, 3].double()
        local = torch.einsum("uji,kuj->kui", rest_r, rest.double()[:, None] - rest_t[None])
        local_h = torch.cat([local, torch.ones_like(local[..., :1])], -1).to(rest.dtype)
        g = (weights[:, used, None] * local_h).reshape(len(rest), 4 * len(used))
        if len(self._skin_cache) > 16:  # a few subsets are in use at a time
            self._skin_cache.clear()
        self._skin_cache[key] = (used, _SkinningMatrix(g))
        return self._skin_cache[key]


class AnnyHand(HandModel):
    """anny right-hand part model: 1,609 vertices, an exact subset of the body mesh.

    ``global_orient``/``transl`` are the world orientation of the wrist bone's frame and the
    world position of the wrist joint.
    """

    def __init__(self, phenotype: dict[str, float] | None = None):
        super().__init__()
        phenotype = dict(MEAN_ADULT_PHENOTYPE if phenotype is None else phenotype)
        self.layer = _AnnyLayer("anny-hand.R", "hand.R", phenotype)
        self.joint_names = list(ANNY_HAND_JOINTS)
        self.register_buffer(
            "_finger_idx", self.layer.bone_index(self.joint_names), persistent=False
        )
        self._wrist = self.layer.bone_labels.index("wrist.R")
        self.limits = JointLimits.for_anny(self.joint_names)

    @property
    def faces(self) -> np.ndarray:
        return self.layer.faces

    @property
    def num_vertices(self) -> int:
        return self.layer.rest_vertices.shape[0]

    def forward(self, hand_pose, global_orient, transl, vertex_ids=None) -> ModelOutput:
        batch = hand_pose.shape[0]
        if hand_pose.shape[1:] not in ((self.num_joints, 3), (self.num_joints, 3, 3)):
            raise ValueError(
                f"hand_pose must be (B, {self.num_joints}, 3) or (B, {self.num_joints}, 3, 3), "
                f"got {tuple(hand_pose.shape)}"
            )
        rot = {self._finger_idx: as_rotmat(hand_pose, 3)}

        def wrist_in_world(pr, pt):  # the wrist bone's frame goes to (global_orient, transl)
            M = as_rotmat(global_orient, 2).to(pr) @ pr[:, self._wrist].transpose(1, 2)
            return M, transl.to(pt) - (M @ pt[:, self._wrist, :, None])[..., 0]

        verts, frames, joints = self.layer.pose(rot, batch, vertex_ids, world=wrist_in_world)
        return ModelOutput(vertices=verts, joints=joints, joint_frames=frames)


class AnnyBody(BodyModel):
    """anny full body (13,718 vertices, 104 bones) with a fixed phenotype.

    body_pose: (B, 33, 3) axis-angle in each bone's local frame for ``ANNY_BODY_JOINTS``;
    right_hand_pose: (B, 19, 3) for ``ANNY_HAND_JOINTS``. Joint limits: ``self.limits``
    (body) and ``self.hand_limits`` (fingers).
    """

    def __init__(self, phenotype: dict[str, float] | None = None, subsample_vertices: int = 625):
        super().__init__()
        self.phenotype = dict(MEAN_ADULT_PHENOTYPE if phenotype is None else phenotype)
        self.layer = _AnnyLayer("anny", "anny", self.phenotype)
        self.body_joint_names = list(ANNY_BODY_JOINTS)
        self.hand_joint_names = list(ANNY_HAND_JOINTS)
        arm = ("clavicle", "shoulder01", "upperarm", "lowerarm", "wrist")
        self.right_arm_joint_names = [
            n for n in self.body_joint_names if n.endswith(".R") and n.startswith(arm)
        ]
        self.neck_joint_names = ["neck01", "neck02", "neck03", "head"]
        self.joint_names = self.layer.bone_labels
        self.register_buffer(
            "_body_idx", self.layer.bone_index(self.body_joint_names), persistent=False
        )
        self.register_buffer(
            "_hand_idx", self.layer.bone_index(self.hand_joint_names), persistent=False
        )
        left = [mirror_name(n) for n in self.hand_joint_names]
        self.register_buffer("_left_hand_idx", self.layer.bone_index(left), persistent=False)
        self._wrist = self.layer.bone_labels.index("wrist.R")
        self.limits = JointLimits.for_anny(self.body_joint_names)
        self.hand_limits = JointLimits.for_anny(self.hand_joint_names)
        self._subsample_count = subsample_vertices
        self._hand_model: AnnyHand | None = None

    @property
    def faces(self) -> np.ndarray:
        return self.layer.faces

    @property
    def num_vertices(self) -> int:
        return self.layer.rest_vertices.shape[0]

    def forward(
        self,
        body_pose,
        global_orient=None,
        transl=None,
        right_hand_pose=None,
        vertex_ids=None,
        left_hand_pose=None,
    ) -> ModelOutput:
        batch = body_pose.shape[0]
        if body_pose.shape[1:] != (self.num_body_joints, 3):
            raise ValueError(
                f"body_pose must be (B, {self.num_body_joints}, 3), got {tuple(body_pose.shape)}"
            )
        rot = {self._body_idx: as_rotmat(body_pose, 3)}
        if right_hand_pose is not None:
            rot[self._hand_idx] = as_rotmat(right_hand_pose, 3)
        if left_hand_pose is not None:
            rot[self._left_hand_idx] = as_rotmat(left_hand_pose, 3)
        placement = None
        if global_orient is not None or transl is not None:  # about the root, at the origin
            dt, dev = self.layer.rest_vertices.dtype, self.layer.rest_vertices.device
            eye = torch.eye(3, dtype=dt, device=dev).expand(batch, 3, 3)
            R = eye if global_orient is None else as_rotmat(global_orient, 2).to(dt)
            t = torch.zeros(batch, 3, dtype=dt, device=dev) if transl is None else transl.to(dt)
            placement = (R, t)
        verts, frames, joints = self.layer.pose(rot, batch, vertex_ids, placement=placement)
        return ModelOutput(vertices=verts, joints=joints, joint_frames=frames)

    def right_wrist_frame(self, output: ModelOutput):
        return output.joint_frames[:, self._wrist], output.joints[:, self._wrist]

    def left_wrist_frame(self, output: ModelOutput):
        # the wrist bones' rest frames are exact mirror images (models/mirror.py): the
        # mirrored hand at the left wrist's frame lies on the body's left hand (0.13 mm mean)
        left = self.layer.bone_labels.index("wrist.L")
        return output.joint_frames[:, left], output.joints[:, left]

    def mirror_frames(self, names: list[str]) -> torch.Tensor:
        # the neck bones' rest frames are rolled 1-4 deg off the mirror (models/mirror.py)
        layer = self.layer
        with torch.no_grad():
            eye = torch.eye(3).expand(1, len(layer.bone_labels), 3, 3).to(layer.rest_vertices)
            rest = layer.kinematics(eye)[0][0].double()
        bones = layer.bone_index(list(names))
        partners = layer.bone_index([mirror_name(n) for n in names])
        m = torch.tensor(MIRROR, dtype=torch.float64)
        return (rest[partners].transpose(1, 2) @ m @ rest[bones]).float()

    def shape_summary(self) -> dict:
        from flexgrasp.models.body_shape import measure  # anny's own anthropometry

        m = measure(self.phenotype)
        return {
            "phenotype": dict(self.phenotype),
            "age_years": round(m.age_years, 2),
            "height_m": round(m.height_m, 4),
            "mass_kg": round(m.mass_kg, 2),
        }

    def rig(self) -> Rig:
        layer = self.layer
        return Rig(
            names=list(layer.bone_labels),
            parents=list(layer.bone_parents),
            bind=layer.rest_bone_poses.detach().cpu().double().numpy(),
            skin_weights=layer.skin_weights.detach().cpu().double().numpy(),
            rest_vertices=layer.rest_vertices.detach().cpu().double().numpy(),
        )

    def make_hand_model(self) -> AnnyHand:
        if self._hand_model is None:
            self._hand_model = AnnyHand(self.phenotype).to(self.layer.rest_vertices.device)
        return self._hand_model

    def _compute_skeleton(self) -> Skeleton:
        labels = self.layer.bone_labels
        joints = {"pelvis": "root", "lumbar": "spine04", "neck": "neck01", "head": "head"}
        for s in "LR":
            joints |= {
                f"shoulder.{s}": f"upperarm01.{s}",
                f"elbow.{s}": f"lowerarm01.{s}",
                f"wrist.{s}": f"wrist.{s}",
                f"hand.{s}": f"finger3-1.{s}",
                f"hip.{s}": f"upperleg01.{s}",
                f"knee.{s}": f"lowerleg01.{s}",
                f"ankle.{s}": f"foot.{s}",
            }
        by_prefix = {
            "neck": "head",
            "head": "head",
            "eye": "head",
            "shoulder01": "upperarm",
            "upperarm": "upperarm",
            "lowerarm": "forearm",
            "wrist": "hand",
            "finger": "hand",
            "metacarpal": "hand",
            "upperleg": "thigh",
            "lowerleg": "shank",
            "foot": "foot",
            "toe": "foot",
        }
        joint_segment = {}
        for i, bone in enumerate(labels):
            for prefix, segment in by_prefix.items():
                if bone.startswith(prefix):
                    sided = segment != "head"
                    joint_segment[i] = f"{segment}.{bone[-1]}" if sided else segment
        dominant = self.layer.skin_weights.argmax(1).cpu().numpy()
        with torch.no_grad():
            zero = torch.zeros(1, self.num_body_joints, 3, device=self.layer.rest_vertices.device)
            verts = self.forward(zero).vertices[0].cpu().numpy().astype(np.float64)
        segment = segments_of_vertices(dominant, joint_segment, SEGMENTS)
        up, forward = np.array([0.0, 0.0, 1.0]), np.array([0.0, -1.0, 0.0])
        heels = {
            s: heel_vertices(
                verts, np.flatnonzero(segment == SEGMENTS.index(f"foot.{s}")), up, forward
            )
            for s in "LR"
        }
        return Skeleton({k: labels.index(v) for k, v in joints.items()}, segment, heels)

    def _compute_vertex_sets(self) -> BodyVertexSets:
        hand = self.make_hand_model()
        labels = self.layer.bone_labels
        with torch.no_grad():
            zero = torch.zeros(1, self.num_body_joints, 3, device=self.layer.rest_vertices.device)
            out = self.forward(zero)
        verts = out.vertices[0].cpu().numpy().astype(np.float64)  # A-pose, root at origin
        joints = out.joints[0].cpu().numpy()
        weights = self.layer.skin_weights.cpu().numpy()
        dominant = weights.argmax(1)

        # Hand part vertices are body base-mesh vertices: map through the base indices.
        body_of_base = np.full(int(self.layer.base_mesh_vertex_indices.max()) + 1, -1)
        body_of_base[self.layer.base_mesh_vertex_indices] = np.arange(self.num_vertices)
        right_hand = body_of_base[hand.layer.base_mesh_vertex_indices]
        if (right_hand < 0).any():
            raise RuntimeError("anny hand vertices missing from the body mesh")
        hand_cols = [labels.index(b) for b in _HAND_BONES]
        wrist = wrist_region(verts, weights, right_hand, hand_cols, joints[self._wrist])

        head_ids = np.flatnonzero(dominant == labels.index("head"))
        eye_center = 0.5 * (joints[labels.index("eye.L")] + joints[labels.index("eye.R")])
        forward, up = np.array([0.0, -1.0, 0.0]), np.array([0.0, 0.0, 1.0])
        back, front = head_gaze_points(verts, head_ids, eye_center, forward, up)

        foot_cols = [i for i, b in enumerate(labels) if b.startswith(("foot", "toe"))]
        soles = lowest_vertices(verts, up, 0.015, np.flatnonzero(np.isin(dominant, foot_cols)))
        return BodyVertexSets(
            right_hand=right_hand.astype(np.int64),
            hand_vertex_ids=np.arange(len(right_hand), dtype=np.int64),
            wrist=wrist.astype(np.int64),
            head_back=back,
            head_front=front,
            soles=soles.astype(np.int64),
            subsampled=subsample_mesh(verts, self.faces, self._subsample_count),
        )
