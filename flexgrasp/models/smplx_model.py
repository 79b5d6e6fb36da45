"""SMPL-X body + MANO right hand from the user's licensed files (the paper's setup).

Files (paths from the configuration or environment variables, see ``ModelsConfig``):
``SMPLX_NEUTRAL.npz`` (or .pkl), ``MANO_RIGHT.pkl`` and ``MANO_SMPLX_vertex_ids.pkl``.
They are licensed downloads from the SMPL-X / MANO websites (registration required).

The layer evaluates SMPL-X's linear blend skinning on a vertex subset with the shape baked
once; outputs are turned from SMPL-X's y-up frame into flexgrasp's z-up world (facing -y).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import roma
import smplx
import torch
from smplx.joint_names import JOINT_NAMES
from smplx.lbs import batch_rigid_transform, blend_shapes, vertices2joints

from flexgrasp.errors import ModelFileError
from flexgrasp.geometry.rotations import as_rotmat
from flexgrasp.models.base import (
    SEGMENTS,
    BodyModel,
    BodyVertexSets,
    HandModel,
    ModelOutput,
    Skeleton,
)
from flexgrasp.models.vertex_sets import (
    head_gaze_points,
    heel_vertices,
    lowest_vertices,
    segments_of_vertices,
    subsample_mesh,
    wrist_region,
)
from flexgrasp.safe_files import check_npz_file, check_pickle_file, load_pickle_file

# SMPL-X joint indices (smplx.joint_names.JOINT_NAMES)
_PELVIS, _HEAD, _RIGHT_WRIST, _LEFT_EYE, _RIGHT_EYE = 0, 15, 21, 23, 24
_RIGHT_HAND_JOINTS = list(range(40, 55))
_FEET = [7, 8, 10, 11]
# y-up (SMPL-X) -> z-up world: +90 degrees about x; the body then faces -y.
_Y_UP_TO_Z_UP = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _resolve(path: str | None, what: str, default_name: str, env: str) -> Path:
    if not path:
        raise ModelFileError(
            f"{what} not configured: set models.{env.lower().replace('flexgrasp_', '')} in the "
            f"config or the environment variable {env} to {default_name} (or its folder)"
        )
    p = Path(path).expanduser()
    if p.is_dir():
        candidates = [p / default_name] + sorted(p.glob(default_name.rsplit(".", 1)[0] + ".*"))
        p = next((c for c in candidates if c.is_file()), p / default_name)
    if not p.is_file():
        raise ModelFileError(f"{what}: file not found: {p} (expected {default_name})")
    return p


def _check_model_file(path: Path) -> None:
    """Before the smplx package loads ``path`` (it unpickles .pkl files and object arrays in
    .npz files): refuse any pickle naming more than numpy / scipy.sparse / chumpy arrays."""
    if path.suffix == ".npz":
        check_npz_file(path)
    elif path.is_file():
        check_pickle_file(path, allowed_modules=("chumpy.",))


def load_mano_smplx_ids(path: str | Path) -> np.ndarray:
    """Right-hand SMPL-X vertex ids (778,) from ``MANO_SMPLX_vertex_ids.pkl``."""
    path = Path(path)
    data = load_pickle_file(path)
    if not isinstance(data, dict) or "right_hand" not in data:
        raise ModelFileError(f"{path}: expected a dict with 'right_hand' and 'left_hand' ids")
    ids = np.asarray(data["right_hand"], dtype=np.int64)
    if ids.shape != (778,):
        raise ModelFileError(f"{path}: 'right_hand' must hold 778 vertex ids, got {ids.shape}")
    return ids


class ManoHand(HandModel):
    """MANO right hand (778 vertices, 15 finger joints), full axis-angle, flat mean pose.

    ``global_orient`` rotates the hand about its wrist joint from MANO's rest frame (aligned
    with SMPL-X's rest frame); ``transl`` is the world position of the wrist joint.
    """

    def __init__(self, mano_path: str | Path):
        super().__init__()
        path = Path(mano_path)
        _check_model_file(path)  # the smplx package unpickles it: nothing else may be named
        try:
            self.mano = smplx.MANO(
                str(path), is_rhand=True, use_pca=False, flat_hand_mean=True, ext=path.suffix[1:]
            )
        except Exception as exc:
            raise ModelFileError(f"{path}: could not be loaded as a MANO model ({exc})") from exc
        self.joint_names = [
            f"right_{n}"
            for n in (
                "index1",
                "index2",
                "index3",
                "middle1",
                "middle2",
                "middle3",
                "pinky1",
                "pinky2",
                "pinky3",
                "ring1",
                "ring2",
                "ring3",
                "thumb1",
                "thumb2",
                "thumb3",
            )
        ]

    @property
    def faces(self) -> np.ndarray:
        return np.asarray(self.mano.faces, dtype=np.int64)

    @property
    def num_vertices(self) -> int:
        return int(self.mano.v_template.shape[0])

    def forward(self, hand_pose, global_orient, transl, vertex_ids=None) -> ModelOutput:
        b = hand_pose.shape[0]
        if hand_pose.shape[1:] == (15, 3, 3):
            hand_pose = roma.rotmat_to_rotvec(hand_pose)
        if hand_pose.shape[1:] != (15, 3):
            raise ValueError(
                f"hand_pose must be (B, 15, 3) or (B, 15, 3, 3), got {tuple(hand_pose.shape)}"
            )
        zeros = hand_pose.new_zeros(b, 3)
        out = self.mano(
            hand_pose=hand_pose.reshape(b, 45),
            global_orient=zeros,
            transl=zeros,
            betas=hand_pose.new_zeros(b, self.mano.num_betas),
        )
        R = as_rotmat(global_orient, 2).to(hand_pose)
        wrist = out.joints[:, :1]
        verts = out.vertices if vertex_ids is None else out.vertices[:, vertex_ids]
        verts = (verts - wrist) @ R.transpose(1, 2) + transl[:, None]
        joints = (out.joints - wrist) @ R.transpose(1, 2) + transl[:, None]
        return ModelOutput(vertices=verts, joints=joints)

    def template_wrist(self) -> torch.Tensor:
        """MANO's rest wrist joint: GrabNet predicts MANO's ``transl``, which moves the
        template, while ``forward`` takes the wrist joint's position."""
        return (self.mano.J_regressor[0] @ self.mano.v_template).float()


class SmplxBody(BodyModel):
    """SMPL-X with a fixed shape (``betas``), neutral expression, flat mean hand pose.

    body_pose: (B, 21, 3); right_hand_pose: (B, 15, 3); outputs in the z-up world.
    """

    def __init__(
        self,
        smplx_path: str | None,
        mano_path: str | None,
        mano_smplx_ids_path: str | None,
        gender: str = "neutral",
        betas: np.ndarray | None = None,
        subsample_vertices: int = 625,
    ):
        super().__init__()
        model_file = _resolve(
            smplx_path, "SMPL-X model", f"SMPLX_{gender.upper()}.npz", "FLEXGRASP_SMPLX_PATH"
        )
        self._mano_file = _resolve(mano_path, "MANO model", "MANO_RIGHT.pkl", "FLEXGRASP_MANO_PATH")
        ids_file = _resolve(
            mano_smplx_ids_path,
            "MANO-SMPL-X correspondence",
            "MANO_SMPLX_vertex_ids.pkl",
            "FLEXGRASP_MANO_SMPLX_IDS",
        )
        _check_model_file(model_file)
        try:
            self.smplx = smplx.SMPLX(
                str(model_file),
                gender=gender,
                use_pca=False,
                flat_hand_mean=True,
                num_betas=10,
                ext=model_file.suffix[1:],
            )
        except Exception as exc:
            raise ModelFileError(f"{model_file}: could not be loaded as SMPL-X ({exc})") from exc
        self._right_hand_ids = load_mano_smplx_ids(ids_file)
        if self._right_hand_ids.max() >= self.smplx.v_template.shape[0]:
            raise ModelFileError(f"{ids_file}: vertex ids exceed the SMPL-X vertex count")
        self.joint_names = list(JOINT_NAMES[:55])
        self.body_joint_names = list(JOINT_NAMES[1:22])
        self.hand_joint_names = list(JOINT_NAMES[40:55])
        self.right_arm_joint_names = [
            "right_collar",
            "right_shoulder",
            "right_elbow",
            "right_wrist",
        ]
        self.neck_joint_names = ["neck", "head"]
        b = (
            torch.zeros(1, 10)
            if betas is None
            else torch.as_tensor(betas, dtype=torch.float32)[None]
        )
        with torch.no_grad():
            shaped = self.smplx.v_template[None] + blend_shapes(b, self.smplx.shapedirs)
            joints = vertices2joints(self.smplx.J_regressor, shaped)
        self.register_buffer("betas", b[0])
        self.register_buffer("v_shaped", shaped[0])
        self.register_buffer("j_rest", joints[0])
        n_v = shaped.shape[1]
        self.register_buffer("posedirs", self.smplx.posedirs.reshape(-1, n_v, 3))  # (P, V, 3)
        self.register_buffer("axis_fix", _Y_UP_TO_Z_UP.clone())
        self._subsample_count = subsample_vertices
        self._hand: ManoHand | None = None

    @property
    def faces(self) -> np.ndarray:
        return np.asarray(self.smplx.faces, dtype=np.int64)

    @property
    def num_vertices(self) -> int:
        return int(self.v_shaped.shape[0])

    def forward(
        self,
        body_pose,
        global_orient=None,
        transl=None,
        right_hand_pose=None,
        vertex_ids=None,
        left_hand_pose=None,
    ) -> ModelOutput:
        b, dev, dt = body_pose.shape[0], body_pose.device, self.v_shaped.dtype
        if body_pose.shape[1:] != (21, 3) and body_pose.shape[1:] != (21, 3, 3):
            raise ValueError(f"body_pose must be (B, 21, 3), got {tuple(body_pose.shape)}")
        eye = torch.eye(3, device=dev, dtype=dt)
        rot = eye.expand(b, 55, 3, 3).clone()
        rot[:, 1:22] = as_rotmat(body_pose, 3).to(dt)
        if right_hand_pose is not None:
            rot[:, 40:55] = as_rotmat(right_hand_pose, 3).to(dt)
        if left_hand_pose is not None:
            rot[:, 25:40] = as_rotmat(left_hand_pose, 3).to(dt)
        ids = slice(None) if vertex_ids is None else torch.as_tensor(vertex_ids, device=dev)
        pose_feature = (rot[:, 1:] - eye).reshape(b, -1)
        posed = self.v_shaped[ids] + torch.einsum(
            "bp,pvc->bvc", pose_feature, self.posedirs[:, ids]
        )
        j_posed, A = batch_rigid_transform(
            rot, self.j_rest.expand(b, -1, -1), self.smplx.parents, dtype=dt
        )
        T = torch.einsum("vj,bjxy->bvxy", self.smplx.lbs_weights[ids], A)
        verts = (T[..., :3, :3] @ posed[..., None])[..., 0] + T[..., :3, 3]
        G = self.axis_fix.to(dt).expand(b, 3, 3)
        if global_orient is not None:
            G = as_rotmat(global_orient, 2).to(dt) @ G
        root = self.j_rest[_PELVIS]
        t = torch.zeros(b, 3, device=dev, dtype=dt) if transl is None else transl
        verts = (verts - root) @ G.transpose(1, 2) + t[:, None]
        joints = (j_posed - root) @ G.transpose(1, 2) + t[:, None]
        frames = G[:, None] @ A[..., :3, :3]
        return ModelOutput(vertices=verts, joints=joints, joint_frames=frames)

    def right_wrist_frame(self, output: ModelOutput):
        return output.joint_frames[:, _RIGHT_WRIST], output.joints[:, _RIGHT_WRIST]

    def shape_summary(self) -> dict:
        return {"betas": self.betas.tolist(), "gender": self.smplx.gender}

    def native_parameters(self, body_pose, global_orient, transl, right_hand_pose):
        """``smplx.create(path, model_type="smplx", use_pca=False, flat_hand_mean=True)``'s
        arguments for these bodies: its output, in SMPL-X's y-up frame, turned by
        (x, y, z) -> (x, -z, y) is this model's z-up output. SMPL-X rotates about the pelvis
        and adds ``transl``: R_smplx = F^T R F, transl_smplx = F^T t - pelvis (F the y-up ->
        z-up rotation, pelvis the shaped rest joint)."""
        b = body_pose.shape[0]
        F = self.axis_fix.to(body_pose)
        R = F.T @ as_rotmat(global_orient, 2).to(body_pose) @ F
        return {
            "betas": self.betas.to(body_pose).expand(b, -1),
            "global_orient": roma.rotmat_to_rotvec(R),
            "body_pose": roma.rotmat_to_rotvec(as_rotmat(body_pose, 3)).reshape(b, 63),
            "right_hand_pose": roma.rotmat_to_rotvec(as_rotmat(right_hand_pose, 3)).reshape(b, 45),
            "transl": transl @ F - self.j_rest[_PELVIS].to(body_pose),
            # what this backend holds still, so that any batch size feeds smplx as it is
            "left_hand_pose": body_pose.new_zeros(b, 45),
            "jaw_pose": body_pose.new_zeros(b, 3),
            "leye_pose": body_pose.new_zeros(b, 3),
            "reye_pose": body_pose.new_zeros(b, 3),
            "expression": body_pose.new_zeros(b, self.smplx.num_expression_coeffs),
        }

    def make_hand_model(self) -> ManoHand:
        if self._hand is None:
            self._hand = ManoHand(self._mano_file).to(self.v_shaped.device)
        return self._hand

    def _compute_skeleton(self) -> Skeleton:
        index = {name: i for i, name in enumerate(JOINT_NAMES)}
        joints = {
            "pelvis": index["pelvis"],
            "lumbar": index["spine1"],
            "neck": index["neck"],
            "head": index["head"],
        }
        side_name = {"L": "left", "R": "right"}
        joint_segment = {
            index["neck"]: "head",
            index["head"]: "head",
            index["jaw"]: "head",
            index["left_eye_smplhf"]: "head",
            index["right_eye_smplhf"]: "head",
        }
        for s, n in side_name.items():
            joints |= {
                f"shoulder.{s}": index[f"{n}_shoulder"],
                f"elbow.{s}": index[f"{n}_elbow"],
                f"wrist.{s}": index[f"{n}_wrist"],
                f"hand.{s}": index[f"{n}_middle1"],
                f"hip.{s}": index[f"{n}_hip"],
                f"knee.{s}": index[f"{n}_knee"],
                f"ankle.{s}": index[f"{n}_ankle"],
            }
            joint_segment |= {
                index[f"{n}_shoulder"]: f"upperarm.{s}",
                index[f"{n}_elbow"]: f"forearm.{s}",
                index[f"{n}_hip"]: f"thigh.{s}",
                index[f"{n}_knee"]: f"shank.{s}",
                index[f"{n}_ankle"]: f"foot.{s}",
                index[f"{n}_foot"]: f"foot.{s}",
            }
            for name, i in index.items():  # the wrist and every finger joint of that hand
                if (
                    i >= index[f"{n}_wrist"]
                    and name.startswith(n)
                    and (
                        name.endswith("wrist")
                        or any(f in name for f in ("index", "middle", "pinky", "ring", "thumb"))
                    )
                ):
                    joint_segment[i] = f"hand.{s}"
        dominant = self.smplx.lbs_weights.argmax(1).cpu().numpy()
        segment = segments_of_vertices(dominant, joint_segment, SEGMENTS)
        verts = self.v_shaped.cpu().numpy().astype(np.float64)  # template frame: y up, faces +z
        up, forward = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
        heels = {
            s: heel_vertices(
                verts, np.flatnonzero(segment == SEGMENTS.index(f"foot.{s}")), up, forward
            )
            for s in "LR"
        }
        return Skeleton(joints, segment, heels)

    def _compute_vertex_sets(self) -> BodyVertexSets:
        verts = self.v_shaped.cpu().numpy().astype(np.float64)  # template frame: y up, faces +z
        joints = self.j_rest.cpu().numpy()
        weights = self.smplx.lbs_weights.cpu().numpy()
        dominant = weights.argmax(1)
        up, forward = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
        rh = self._right_hand_ids
        hand_cols = [_RIGHT_WRIST, *_RIGHT_HAND_JOINTS]
        wrist = wrist_region(verts, weights, rh, hand_cols, joints[_RIGHT_WRIST])
        head_ids = np.flatnonzero(dominant == _HEAD)
        if len(head_ids) < 2:
            head_ids = np.arange(len(verts))
        eye_center = 0.5 * (joints[_LEFT_EYE] + joints[_RIGHT_EYE])
        back, front = head_gaze_points(verts, head_ids, eye_center, forward, up)
        feet = np.flatnonzero(np.isin(dominant, _FEET))
        soles = lowest_vertices(verts, up, 0.015, feet if len(feet) else np.arange(len(verts)))
        return BodyVertexSets(
            right_hand=rh,
            hand_vertex_ids=np.arange(len(rh), dtype=np.int64),
            wrist=wrist.astype(np.int64),
            head_back=back,
            head_front=front,
            soles=soles.astype(np.int64),
            subsampled=subsample_mesh(verts, self.faces, self._subsample_count),
        )
