"""A whole room of real furniture: ten Sweet Home 3D models (a bed, a corner sofa, plants,
chairs: ~400k faces, not watertight) composed by ``flexgrasp.benchmark.rooms``, a mug
dropped by MuJoCo on one of its supports, and the search run on it; then the feasibility
checks on crafted variants of the same room: the mug inside a closed box (enclosed), lifted
to 2.6 m (out of reach) and sunk into the bed (inside an obstacle).

Prints the room (pieces, faces), the search's timings and metrics, each crafted case's
reason, and the last line as JSON {"faces": F, "pieces": P, "prepare_s": .., "search_s": ..,
"feasible": .., "hand_match_mm": .., "crafted_ok": N, "crafted": 3}. Target (issue "real
scenes"): a 10-piece room of >= 300k faces loads, prepares and searches without error, and
each crafted case gives its reason.

Run alone: .venv/bin/python bench/room_search.py [--preset fast] [--seed 0] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import time
import warnings

import numpy as np
import trimesh

from flexgrasp.benchmark.placement import place_object
from flexgrasp.benchmark.rooms import Role, compose_room
from flexgrasp.config import Config
from flexgrasp.data.objects import contact_pieces, load_object_raw
from flexgrasp.scene import Scene
from flexgrasp.search import Models, grasp

HEAVY_LIVING_ROOM = [
    Role("wall", r"Blend Swap CC-BY#lettoCloud", (1, 1)),  # bed, 62k faces
    Role("wall", r"Kator Legaz#full-bookcase", (1, 1)),
    Role("wall", r"Blend Swap CC-BY#chest$", (1, 1)),
    Role("wall", r"Blend Swap CC-0#shelves$", (1, 1)),
    Role("centre", r"Blend Swap CC-BY#coffeeTable", (1, 1)),
    Role("around", r"Blend Swap CC-0#L_shaped_sofa", (1, 1)),  # 58k
    Role("around", r"Blend Swap CC-0#oakChair|Scopia#kids_desk_chair", (2, 2)),
    Role("corner", r"Blend Swap CC-0#decorativePlant", (1, 1)),  # 63k
    Role("corner", r"Blend Swap CC-BY#spider_plant|Blend Swap CC-BY#mediumIndoorPlant", (2, 2)),
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--preset", default="fast", help="paper or fast (default)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="write the result folder here")
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    t = time.perf_counter()
    room = compose_room(
        "living_room", args.seed, "heavy_room", template=HEAVY_LIVING_ROOM, size_m=(6.5, 6.0)
    )
    faces = len(room.furniture.faces)
    print(
        f"room: {len(room.source['pieces'])} pieces, {faces:,} faces, "
        f"{len(room.supports)} supports, composed in {time.perf_counter() - t:.1f} s"
    )
    for piece in room.source["pieces"]:
        print(f"  {piece}")
    mug = load_object_raw("mug")
    pieces = [np.asarray(p.vertices) for p in contact_pieces("mug", centered=False)]
    rng = np.random.default_rng(args.seed)
    placed = None
    for _ in range(20):
        placed = place_object(np.asarray(mug.vertices), pieces, room, "up", rng)
        if placed is not None:
            break
    if placed is None:
        raise SystemExit("no support of the room holds the mug")
    v = np.asarray(mug.vertices) @ placed.rotation.T + placed.translation
    obj = trimesh.Trimesh(v, np.asarray(mug.faces), process=False)
    print(f"mug at {obj.bounds.mean(0).round(2).tolist()} (support {placed.support})")
    cfg = Config().with_preset(args.preset)
    models = Models.load(cfg)
    scene = Scene(obj, [room.furniture], name="heavy_room", object_name="mug")
    result = grasp(scene, cfg, models=models)
    if args.out:
        result.save(args.out)
    timing = result.info["timings"]
    m = result.metrics
    print(
        f"search ({args.preset}): prepare {timing.get('prepare_s', 0):.1f} s, search "
        f"{timing.get('search_s', 0):.1f} s; feasible {result.feasible} "
        f"({result.reason or 'ok'}); hands {m.get('hand_match_mm', float('nan')):.1f} mm, "
        f"contact {m.get('obj_contact_pct', float('nan')):.2f} %, obstacle penetration "
        f"{m.get('obst_penet_pct', float('nan')):.2f} %"
    )
    centre = obj.bounds.mean(0)
    shell = trimesh.creation.box(extents=(0.3, 0.3, 0.3)).apply_translation(centre)
    inner = trimesh.creation.box(extents=(0.26, 0.26, 0.26)).apply_translation(centre)
    inner.invert()
    closed_box = trimesh.util.concatenate([shell, inner])  # 2 cm walls around the mug
    bed_top = _first_piece_centre(room)
    crafted = {
        "enclosed": (Scene(obj, [room.furniture, closed_box]), "enclosed"),
        "out of reach": (
            Scene(obj.copy().apply_translation((0, 0, 2.6)), [room.furniture]),
            "out of reach",
        ),
        "inside an obstacle": (
            Scene(obj.copy().apply_translation(bed_top - centre), [room.furniture]),
            "inside an obstacle",
        ),
    }
    ok = 0
    for label, (case, expected) in crafted.items():
        got = grasp(case, cfg, models=models)
        good = (not got.feasible) and expected in (got.reason or "")
        ok += good
        print(f"  {label}: {'ok' if good else 'WRONG'} ({got.reason})")
    print(
        json.dumps(
            {
                "faces": faces,
                "pieces": len(room.source["pieces"]),
                "prepare_s": timing.get("prepare_s"),
                "search_s": timing.get("search_s"),
                "feasible": result.feasible,
                "hand_match_mm": m.get("hand_match_mm"),
                "crafted_ok": ok,
                "crafted": len(crafted),
            }
        )
    )


def _first_piece_centre(room) -> np.ndarray:
    """A point inside the bed (the first piece): the middle of its mattress, 15 cm under
    its top surface."""
    bed = [s for s in room.supports if s.height > 0.3][0]
    return np.array([bed.center[0], bed.center[1], bed.height - 0.15])


if __name__ == "__main__":
    main()
