"""A rigged glTF per sample: the body's skeleton, skin weights and the sample's pose as joint
rotations, so that an animator can re-pose or retarget the human.

The file (GLB, glTF 2.0) holds one root node, ``flexgrasp_z_up`` (z-up -> y-up, as in
:mod:`.export`), with three children: the skeleton (one node per joint, the sample's pose as
each joint's rotation and translation relative to its parent), the skinned body (its rest
vertices, up to four joint influences per weight set, as many sets as the model needs) and
the object, static. Skinning in glTF is v = sum_j w_j G_j IBM_j r with G_j the joint node's
global transform: with IBM_j the inverse of the joint's rest frame B_j and G_j the root's
rotation times the posed frame W_j, that is the body model's own blend skinning, so the file
at its stored pose gives the sample's vertices (:func:`skinned_vertices` checks it).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pygltflib as gl
import torch
from scipy.spatial.transform import Rotation

from flexgrasp.config import Config
from flexgrasp.errors import FlexgraspError
from flexgrasp.models import BodyModel, Rig, load_body_model
from flexgrasp.result import load_result_arrays
from flexgrasp.viewer.export import ROOT_NODE, Z_UP_TO_Y_UP
from flexgrasp.viz.render import OBJECT_RGB, distinct_colors, rgb

_FLOAT, _UINT16, _UINT32 = 5126, 5123, 5125


def _posed_frames(body: BodyModel, arrays: dict, k: int) -> np.ndarray:
    """(J, 4, 4) world frames W_j of sample ``k``'s joints (z-up, metres)."""

    def t(name):
        return torch.as_tensor(arrays[name][k : k + 1])

    with torch.no_grad():
        out = body(
            t("body_pose"),
            global_orient=t("global_orient"),  # axis-angle, or a matrix (schema 1)
            right_hand_pose=t("right_hand_pose"),
            transl=t("transl"),
            # results before the left hand existed have no left_hand_pose
            left_hand_pose=t("left_hand_pose") if "left_hand_pose" in arrays else None,
        )
    frames = np.tile(np.eye(4), (out.joints.shape[1], 1, 1))
    frames[:, :3, :3] = out.joint_frames[0].double().numpy()
    frames[:, :3, 3] = out.joints[0].double().numpy()
    return frames


def _rigid_inverse(m: np.ndarray) -> np.ndarray:
    inv = np.eye(4)
    inv[:3, :3] = m[:3, :3].T
    inv[:3, 3] = -m[:3, :3].T @ m[:3, 3]
    return inv


def _influences(weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Dense skin weights (V, J) -> joint ids (V, 4 s) uint16 and weights (V, 4 s) float32, the
    non-zero ones first, in as many sets s of four as the most influenced vertex needs."""
    count = int((weights > 0).sum(1).max())
    slots = 4 * int(np.ceil(count / 4))
    order = np.argsort(-weights, axis=1, kind="stable")[:, :slots]
    w = np.take_along_axis(weights, order, 1)
    order = np.where(w > 0, order, 0)
    return order.astype(np.uint16), w.astype(np.float32)


class _Buffer:
    """The GLB's one binary buffer, with a view and an accessor per array."""

    def __init__(self, doc: gl.GLTF2):
        self.doc, self.data = doc, bytearray()

    def add(self, array: np.ndarray, kind: str, component: int, target: int | None = None):
        array = np.ascontiguousarray(array)
        while len(self.data) % 4:
            self.data.append(0)
        offset = len(self.data)
        self.data.extend(array.tobytes())
        self.doc.bufferViews.append(
            gl.BufferView(buffer=0, byteOffset=offset, byteLength=array.nbytes, target=target)
        )
        acc = gl.Accessor(
            bufferView=len(self.doc.bufferViews) - 1,
            componentType=component,
            count=len(array),
            type=kind,
        )
        if kind == "VEC3" and component == _FLOAT:  # POSITION needs its bounds
            acc.min, acc.max = array.min(0).tolist(), array.max(0).tolist()
        self.doc.accessors.append(acc)
        return len(self.doc.accessors) - 1


def _material(doc: gl.GLTF2, name: str, color) -> int:
    doc.materials.append(
        gl.Material(
            name=name,
            pbrMetallicRoughness=gl.PbrMetallicRoughness(
                baseColorFactor=[c / 255 for c in color] + [1.0],
                metallicFactor=0.0,
                roughnessFactor=0.8,
            ),
            doubleSided=True,
        )
    )
    return len(doc.materials) - 1


def rigged_gltf(
    rig: Rig,
    frames: np.ndarray,
    faces: np.ndarray,
    name: str,
    color=(120, 150, 200),
    object_mesh: tuple[np.ndarray, np.ndarray] | None = None,
) -> gl.GLTF2:
    """A glTF document of one skinned body posed at ``frames`` (J, 4, 4) world frames (module
    docstring); ``object_mesh``: (vertices (O, 3), faces) in the world, added static."""
    doc = gl.GLTF2(asset=gl.Asset(generator="flexgrasp", version="2.0"))
    buf = _Buffer(doc)
    J = len(rig.names)
    root_matrix = Z_UP_TO_Y_UP.T.reshape(-1).tolist()  # glTF matrices are column-major
    doc.nodes.append(gl.Node(name=ROOT_NODE, matrix=root_matrix, children=[]))
    first = len(doc.nodes)
    for j, joint in enumerate(rig.names):
        p = rig.parents[j]
        local = frames[j] if p < 0 else _rigid_inverse(frames[p]) @ frames[j]
        quat = Rotation.from_matrix(local[:3, :3]).as_quat()  # x, y, z, w as glTF
        doc.nodes.append(
            gl.Node(name=joint, translation=local[:3, 3].tolist(), rotation=quat.tolist())
        )
    for j, p in enumerate(rig.parents):
        parent = doc.nodes[0] if p < 0 else doc.nodes[first + p]
        parent.children.append(first + j)
    ibm = np.stack([np.linalg.inv(b) for b in rig.bind]).transpose(0, 2, 1)  # column-major
    doc.skins.append(
        gl.Skin(
            name=f"{name}_skin",
            joints=list(range(first, first + J)),
            skeleton=first + rig.parents.index(-1),
            inverseBindMatrices=buf.add(ibm.reshape(J, 16).astype(np.float32), "MAT4", _FLOAT),
        )
    )
    ids, weights = _influences(rig.skin_weights)
    attributes = gl.Attributes(
        POSITION=buf.add(rig.rest_vertices.astype(np.float32), "VEC3", _FLOAT, 34962)
    )
    for s in range(ids.shape[1] // 4):
        setattr(attributes, f"JOINTS_{s}", buf.add(ids[:, 4 * s : 4 * s + 4], "VEC4", _UINT16))
        setattr(attributes, f"WEIGHTS_{s}", buf.add(weights[:, 4 * s : 4 * s + 4], "VEC4", _FLOAT))
    tri = buf.add(np.asarray(faces, np.uint32).reshape(-1), "SCALAR", _UINT32, 34963)
    paint = _material(doc, name, color)
    body_prim = gl.Primitive(attributes=attributes, indices=tri, material=paint)
    doc.meshes.append(gl.Mesh(name=name, primitives=[body_prim]))
    doc.nodes.append(gl.Node(name=name, mesh=len(doc.meshes) - 1, skin=0))
    doc.nodes[0].children.append(len(doc.nodes) - 1)
    if object_mesh is not None:
        v, f = object_mesh
        pos = buf.add(np.asarray(v, np.float32), "VEC3", _FLOAT, 34962)
        idx = buf.add(np.asarray(f, np.uint32).reshape(-1), "SCALAR", _UINT32, 34963)
        prim = gl.Primitive(
            attributes=gl.Attributes(POSITION=pos),
            indices=idx,
            material=_material(doc, "object", OBJECT_RGB),
        )
        doc.meshes.append(gl.Mesh(name="object", primitives=[prim]))
        doc.nodes.append(gl.Node(name="object", mesh=len(doc.meshes) - 1))
        doc.nodes[0].children.append(len(doc.nodes) - 1)
    doc.scenes.append(gl.Scene(nodes=[0]))
    doc.scene = 0
    doc.buffers.append(gl.Buffer(byteLength=len(buf.data)))
    doc.set_binary_blob(bytes(buf.data))
    return doc


def export_rigged(
    folder: str | Path, samples: list[int] | None = None, out_dir: str | Path | None = None
) -> list[Path]:
    """``sample_NN_rigged.glb`` for the ``samples`` (ranks; all when None) of a result
    folder, in ``out_dir`` (default: the folder). The body model is rebuilt from the
    configuration in ``result.json``."""
    folder = Path(folder)
    js = folder / "result.json"
    if not js.is_file() or not (folder / "result.npz").is_file():
        raise FlexgraspError(f"{folder} is not a flexgrasp result folder (no result.json/npz)")
    info = json.loads(js.read_text())
    arrays = load_result_arrays(folder)
    count = len(arrays.get("vertices", []))
    samples = list(range(count)) if samples is None else samples
    bad = [k for k in samples if not 0 <= k < count]
    if bad:
        raise FlexgraspError(f"{folder} has samples 0-{count - 1}; no sample {bad[0]}")
    saved = info.get("config", {})
    cfg = Config.from_dict({k: saved[k] for k in ("models", "body") if k in saved}, str(js))
    shapes = info.get("body_shapes")  # a population: each sample its own body
    cfg.body.population = 0
    body = None if shapes else load_body_model(cfg.models, cfg.body)
    out_dir = Path(out_dir) if out_dir else folder
    out_dir.mkdir(parents=True, exist_ok=True)
    colors = distinct_colors(max(count, 1))
    written = []
    for k in samples:
        if shapes:
            cfg.models.phenotype = shapes[k]["phenotype"]
            body = load_body_model(cfg.models)
        rig = body.rig()
        doc = rigged_gltf(
            rig,
            _posed_frames(body, arrays, k),
            body.faces,
            f"sample_{k:02d}",
            rgb(colors[k]),
            (arrays["object_vertices"], arrays["object_faces"]),
        )
        path = out_dir / f"sample_{k:02d}_rigged.glb"
        doc.save_binary(str(path))
        written.append(path)
    return written


def skinned_vertices(path: str | Path, mesh: int = 0) -> np.ndarray:
    """(V, 3) vertices of a skinned mesh of a GLB at its stored pose, computed as the glTF
    specification skins them, in the file's y-up world; for checks."""
    doc = gl.GLTF2().load_binary(str(path))
    blob = doc.binary_blob()

    def read(i):
        acc = doc.accessors[i]
        view = doc.bufferViews[acc.bufferView]
        dtype = {_FLOAT: np.float32, _UINT16: np.uint16, _UINT32: np.uint32}[acc.componentType]
        width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}[acc.type]
        start = (view.byteOffset or 0) + (acc.byteOffset or 0)
        data = np.frombuffer(blob, dtype, acc.count * width, start)
        return data.reshape(acc.count, width)

    local = []
    for node in doc.nodes:
        m = np.eye(4)
        if node.matrix:
            m = np.asarray(node.matrix, float).reshape(4, 4).T
        else:
            if node.rotation:
                m[:3, :3] = Rotation.from_quat(node.rotation).as_matrix()
            if node.translation:
                m[:3, 3] = node.translation
        local.append(m)
    world = [None] * len(doc.nodes)

    def visit(i, parent):
        world[i] = parent @ local[i]
        for c in doc.nodes[i].children or []:
            visit(c, world[i])

    for r in doc.scenes[doc.scene].nodes:
        visit(r, np.eye(4))
    skin = doc.skins[0]
    ibm = read(skin.inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)
    joint_m = np.stack([world[n] @ ibm[j] for j, n in enumerate(skin.joints)])
    prim = doc.meshes[mesh].primitives[0]
    rest = read(prim.attributes.POSITION).astype(float)
    rest_h = np.concatenate([rest, np.ones((len(rest), 1))], 1)
    out = np.zeros((len(rest), 4))
    s = 0
    while getattr(prim.attributes, f"JOINTS_{s}", None) is not None:
        ids = read(getattr(prim.attributes, f"JOINTS_{s}")).astype(int)
        w = read(getattr(prim.attributes, f"WEIGHTS_{s}")).astype(float)
        for c in range(4):
            out += w[:, c, None] * np.einsum("vij,vj->vi", joint_m[ids[:, c]], rest_h)
        s += 1
    return out[:, :3]


__all__ = ["export_rigged", "rigged_gltf", "skinned_vertices"]
