"""The grasping hand: a left-hand result is the mirror image of a right-hand search.

``search.hand`` (or a scene's ``hand:``) = left runs the paper's right-hand search in the scene
reflected about the vertical plane through the object's centre (``Scene.mirrored``), then
reflects the kept humans back (:func:`mirror_result`): body pose, orientation and position by
``models/mirror.py``'s rules, the fingers onto the left hand, the grasp prior's hand, its wrist
and approach. The metrics and posture measures are those measured in the mirrored scene
(every one of them is unchanged by a reflection; the free arm measured there is the right arm
here). The vertices are posed again from the mirrored parameters, so meshes, viewer and
rigged exports agree; they lie within ~1.4 mm of the measured bodies' mirror image (anny's
rest mesh is symmetric to 0.3 mm, its joint heads to 2 mm).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from flexgrasp.metrics import hand_choice, object_right_cm
from flexgrasp.models import BodyModel
from flexgrasp.models.mirror import mirror_faces, mirror_points, mirror_pose, mirror_rotvec
from flexgrasp.result import Result
from flexgrasp.scene import Scene
from flexgrasp.search.start import InitialState


def mirror_result(result: Result, scene: Scene, body: BodyModel, plane_x: float) -> Result:
    """A right-hand result found in ``scene.mirrored(plane_x)`` -> the left-hand result in
    ``scene`` (a new :class:`Result`; ``result`` is left as it was)."""
    arrays = dict(result.arrays)
    if len(result):

        def t(key: str) -> torch.Tensor:
            return torch.as_tensor(arrays[key], dtype=torch.float32)

        names = list(body.body_joint_names)
        pose = mirror_pose(t("body_pose"), names, body.mirror_frames(names))
        orient = mirror_rotvec(t("global_orient"))
        transl = mirror_points(t("transl"), plane_x)
        fingers = mirror_rotvec(t("right_hand_pose"))
        with torch.no_grad():
            posed = body(pose, global_orient=orient, transl=transl, left_hand_pose=fingers)
        new = {
            "body_pose": pose,
            "global_orient": orient,
            "transl": transl,
            "left_hand_pose": fingers,
            "right_hand_pose": torch.zeros_like(fingers),  # the free hand at rest
            "vertices": posed.vertices,
            "joints": posed.joints,
            "hand_vertices": mirror_points(t("hand_vertices"), plane_x),
            "grasp_orient": mirror_rotvec(t("grasp_orient")),
            "grasp_transl": mirror_points(t("grasp_transl"), plane_x),
            "alpha": mirror_rotvec(t("alpha")),
        }
        arrays.update({k: v.numpy().astype(np.float32) for k, v in new.items()})
    # the object to the right of the mirrored body is to the left of this one
    sided = ("object_right_cm", "start_object_right_cm")
    samples = [
        {**row, **{k: -row[k] for k in sided if k in row}, "hand": "left"}
        for row in result.sample_metrics
    ]
    info = {**result.info, "hand": "left", "mirror_plane_x": float(plane_x)}
    if "config" in info:  # the configuration asked for the left hand, not the inner search's
        config = {**info["config"], "search": {**info["config"]["search"], "hand": "left"}}
        info["config"] = config
    return dataclasses.replace(
        result,
        scene=scene,
        hand_faces=mirror_faces(result.hand_faces),
        arrays=arrays,
        sample_metrics=samples,
        metrics={**result.metrics, **hand_choice(samples)},
        info=info,
    )


def object_right_at_start_cm(
    transl_xy: torch.Tensor, yaw: torch.Tensor, rest_hips_xy: np.ndarray, object_xy: np.ndarray
) -> np.ndarray:
    """:func:`~flexgrasp.metrics.object_right_cm` of bodies at their starting state: the rest
    body (hips ``rest_hips_xy`` (2, 2), left then right) turned by ``yaw`` (B,) and moved by
    ``transl_xy`` (B, 2); pitch and roll left out."""
    yaw = yaw.detach().cpu().double().numpy()
    rot = np.stack([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]).transpose(2, 0, 1)
    turned = np.einsum("bij,hj->bhi", rot, rest_hips_xy)  # (B, 2 hips, 2)
    pelvis = transl_xy.detach().cpu().double().numpy() + turned.mean(1)
    return object_right_cm(pelvis, turned[:, 1] - turned[:, 0], object_xy)


def split_by_side(
    z: torch.Tensor,
    init: InitialState,
    rest_hips_xy: np.ndarray,
    object_xy: np.ndarray,
    plane_x: float,
) -> tuple[tuple[torch.Tensor, InitialState], tuple[torch.Tensor, InitialState]]:
    """Starting candidates (latents z (N, Dz), states) shared out between the hands
    (``hand: auto``): a candidate whose start has the object on its left grasps with the
    left hand, as a person does, the others with the right. Returns (right's, left's); the
    left's states reflected into the mirrored scene (x -> 2 plane_x - x, yaw -> -yaw: a body
    facing (sin yaw, -cos yaw) mirrors to one facing its reflection)."""
    left = object_right_at_start_cm(init.transl_xy, init.yaw, rest_hips_xy, object_xy) < 0
    li = torch.as_tensor(np.flatnonzero(left), device=init.yaw.device)
    ri = torch.as_tensor(np.flatnonzero(~left), device=init.yaw.device)
    mirrored = init.index(li)
    xy = mirrored.transl_xy.clone()
    xy[:, 0] = 2 * plane_x - xy[:, 0]
    return (z[ri.cpu()], init.index(ri)), (z[li.cpu()], InitialState(xy, -mirrored.yaw))
