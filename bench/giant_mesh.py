"""Giant meshes: a 2.6M-face object (two 1.3M-face spheres of 10 cm, as a scanned object
could be) loaded through a scene file and checked before any search.

Prints the seconds of ``load_scene`` (read, validate, merge, orient every part outward) and
of ``check_object`` (the oriented box that decides whether a hand can hold it), and the
last line as JSON {"faces": F, "load_s": .., "check_s": .., "total_s": ..}. Target (issue
"hostile and broken input"): load and check in <= 10 s.

Run alone: .venv/bin/python bench/giant_mesh.py [--subdivisions 8]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
import warnings
from pathlib import Path

import trimesh

from flexgrasp.scene import check_object, load_scene


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--subdivisions", type=int, default=8, help="icosphere level (8: 1.3M)")
    args = parser.parse_args()
    sphere = trimesh.creation.icosphere(subdivisions=args.subdivisions, radius=0.05)
    mesh = trimesh.util.concatenate([sphere, sphere.copy().apply_translation([0.0, 0.0, 0.12])])
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "giant.ply"
        mesh.export(path)
        scene_file = Path(tmp) / "scene.yaml"
        scene_file.write_text(
            "object: {mesh: giant.ply, position: [0, 0, 1.0]}\n"
            "obstacles:\n  - {box: [0.8, 0.4, 0.02], position: [0, 0, 0.8]}\n"
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t = time.perf_counter()
            scene = load_scene(scene_file)
            load_s = time.perf_counter() - t
            t = time.perf_counter()
            reason = check_object(scene)
            check_s = time.perf_counter() - t
    faces = len(scene.object_mesh.faces)
    print(f"{faces:,} faces: load {load_s:.2f} s, check {check_s:.2f} s ({reason or 'ok'})")
    print(
        json.dumps(
            {
                "faces": faces,
                "load_s": round(load_s, 2),
                "check_s": round(check_s, 2),
                "total_s": round(load_s + check_s, 2),
            }
        )
    )


if __name__ == "__main__":
    main()
