"""Write examples/room/room.glb: a small kitchen of ten pieces built from boxes, as a user's
glTF export would be (y up, one named node per piece), with a cup on the open shelf of the
wall unit. ``examples/room/scene.yaml`` picks the cup by its node name.

Run from the repository root: .venv/bin/python examples/make_room.py
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

OUT = Path(__file__).resolve().parent / "room" / "room.glb"
# z up (this project's frame) -> y up (glTF's): (x, y, z) -> (x, z, -y)
Z_UP_TO_Y_UP = np.array([[1, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]], float)


def panel(x0, x1, y0, y1, z0, z1) -> trimesh.Trimesh:
    """An axis-aligned box between the given corners (metres, z up)."""
    box = trimesh.creation.box(extents=(x1 - x0, y1 - y0, z1 - z0))
    return box.apply_translation(((x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2))


def pieces() -> dict[str, trimesh.Trimesh]:
    """Name -> mesh, z up, the back wall at y = 1.5, the room's floor z = 0."""
    legs = [
        panel(x - 0.025, x + 0.025, y - 0.025, y + 0.025, 0.0, 0.72)
        for x in (-0.55, 0.55)
        for y in (-0.55, -0.05)
    ]
    table = trimesh.util.concatenate([panel(-0.6, 0.6, -0.6, 0.0, 0.72, 0.75), *legs])

    def chair(x: float) -> trimesh.Trimesh:
        seat = panel(x - 0.22, x + 0.22, -1.1, -0.66, 0.43, 0.46)
        back = panel(x - 0.22, x + 0.22, -1.1, -1.07, 0.46, 0.9)
        feet = [
            panel(fx - 0.02, fx + 0.02, fy - 0.02, fy + 0.02, 0.0, 0.43)
            for fx in (x - 0.2, x + 0.2)
            for fy in (-1.08, -0.68)
        ]
        return trimesh.util.concatenate([seat, back, *feet])

    shelf_unit = trimesh.util.concatenate(
        [
            panel(-1.4, -1.38, 1.15, 1.5, 1.35, 2.0),
            panel(-0.6, -0.58, 1.15, 1.5, 1.35, 2.0),
            panel(-1.4, -0.58, 1.48, 1.5, 1.35, 2.0),
            panel(-1.4, -0.58, 1.15, 1.5, 1.35, 1.37),  # the open shelf the cup is on
            panel(-1.4, -0.58, 1.15, 1.5, 1.66, 1.68),
            panel(-1.4, -0.58, 1.15, 1.5, 1.98, 2.0),
        ]
    )
    cup = trimesh.creation.cylinder(radius=0.04, height=0.1, sections=32)
    return {
        "back_wall": panel(-2.5, 2.5, 1.5, 1.6, 0.0, 2.5),
        "side_wall": panel(-2.6, -2.5, -2.0, 1.6, 0.0, 2.5),
        "counter": panel(-1.5, 0.3, 0.9, 1.5, 0.0, 0.9),
        "wall_unit": shelf_unit,
        "fridge": panel(0.45, 1.15, 0.8, 1.5, 0.0, 1.8),
        "table": table,
        "chair_left": chair(-0.3),
        "chair_right": chair(0.3),
        "bin": panel(1.4, 1.7, 1.1, 1.4, 0.0, 0.5),
        "mug_01": cup.apply_translation((-1.0, 1.3, 1.37 + 0.05)),
    }


def main() -> None:
    scene = trimesh.Scene()
    for name, mesh in pieces().items():
        scene.add_geometry(mesh, node_name=name, geom_name=f"{name}_mesh", transform=Z_UP_TO_Y_UP)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    scene.export(OUT)
    print(f"wrote {OUT} ({sum(len(m.faces) for m in scene.geometry.values())} faces)")


if __name__ == "__main__":
    main()
