"""Objects for two-handed grasps (``flexgrasp bench build --objects-from large``): boxes and
crates of 25-50 cm and a basin, larger than one hand holds (``scene.MAX_GRIP_WIDTH_M``) and
within what two hands hold (``scene.MAX_TWO_HAND_WIDTH_M``).

They are built here, not loaded: a box's size is all that matters to a two-handed hold. Their
faces are subdivided to 2 cm edges so that the contact metrics, which count object vertices,
see the whole surface and not 8 corners.
"""

from __future__ import annotations

import trimesh

#: name -> (width, depth, height) in metres of the boxes (names without "_": a benchmark
#: instance's key joins object, receptacle and orientation with it)
LARGE_BOXES: dict[str, tuple[float, float, float]] = {
    "box25": (0.25, 0.20, 0.18),
    "box30": (0.30, 0.22, 0.20),
    "box35": (0.35, 0.25, 0.25),
    "box40": (0.40, 0.30, 0.24),
    "box50": (0.50, 0.35, 0.30),
    "crate45": (0.45, 0.32, 0.22),
}
#: a round basin: outer diameter, height (m)
BASIN = ("basin38", 0.38, 0.14)
EDGE_M = 0.02


def _subdivided(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    v, f = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, EDGE_M)
    out = trimesh.Trimesh(v, f, process=True)
    out.apply_translation([0.0, 0.0, -out.bounds[0, 2]])  # bottom at z = 0
    return out


def large_objects() -> dict[str, trimesh.Trimesh]:
    """Name -> mesh (metres, z up, centred in x, y, bottom at z = 0) of every large object."""
    out = {name: _subdivided(trimesh.creation.box(size)) for name, size in LARGE_BOXES.items()}
    name, diameter, height = BASIN
    basin = trimesh.creation.cylinder(radius=diameter / 2, height=height, sections=48)
    out[name] = _subdivided(basin)
    return out


__all__ = ["BASIN", "LARGE_BOXES", "large_objects"]
