"""A physical check of a grasp: does the object stay in the fixed hand under gravity?

MuJoCo simulates the object (convex pieces, free body) resting in the rigid, fixed hand
(one convex hull per hand bone, from the posed vertices that bone dominates) for
``seconds``; the grasp holds if the object moved less than ``max_drop_m``.
"""

from __future__ import annotations

import numpy as np


def mesh_xml(name: str, vertices: np.ndarray) -> str:
    flat = " ".join(f"{x:.5f}" for x in np.asarray(vertices).ravel())
    return f'<mesh name="{name}" vertex="{flat}"/>'


def hold_test(
    hand_vertices: np.ndarray,
    hand_parts: np.ndarray,
    object_pieces: list[np.ndarray],
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81),
    seconds: float = 2.0,
    max_drop_m: float = 0.02,
    density: float = 400.0,
    friction: float = 1.0,
) -> tuple[bool, float]:
    """hand_vertices (V, 3) posed, hand_parts (V,) part label per vertex, object_pieces: list
    of (N_i, 3) vertex arrays (convex pieces), all in one frame (metres).

    Returns (held, displacement of the object in metres)."""
    import mujoco

    assets, hand_geoms, obj_geoms = [], [], []
    for k, part in enumerate(np.unique(hand_parts)):
        pts = hand_vertices[hand_parts == part]
        if len(pts) < 4 or np.linalg.matrix_rank(pts - pts.mean(0)) < 3:
            continue
        assets.append(mesh_xml(f"h{k}", pts))
        hand_geoms.append(f'<geom type="mesh" mesh="h{k}" friction="{friction} 0.01 0.001"/>')
    for k, piece in enumerate(object_pieces):
        assets.append(mesh_xml(f"o{k}", piece))
        obj_geoms.append(f'<geom type="mesh" mesh="o{k}" density="{density}" '
                         f'friction="{friction} 0.01 0.001"/>')  # fmt: skip
    g = " ".join(str(x) for x in gravity)
    xml = f"""<mujoco><option timestep="0.002" gravity="{g}" cone="elliptic"/>
<asset>{"".join(assets)}</asset>
<worldbody><body name="hand">{"".join(hand_geoms)}</body>
<body name="object"><freejoint/>{"".join(obj_geoms)}</body></worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    start = data.xpos[model.body("object").id].copy()
    for _ in range(int(seconds / model.opt.timestep)):
        mujoco.mj_step(model, data)
    moved = float(np.linalg.norm(data.xpos[model.body("object").id] - start))
    return moved < max_drop_m and bool(np.isfinite(moved)), moved
