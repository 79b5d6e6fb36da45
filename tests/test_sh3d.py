"""Sweet Home 3D furniture (Debian's sweethome3d-furniture, installed by make system-deps)."""

import numpy as np
import pytest
import trimesh

from flexgrasp.benchmark.replicagrasp import BenchmarkError
from flexgrasp.benchmark.sh3d import (
    catalog_entry,
    load_furniture,
    read_catalog,
    reserved_ids,
)
from flexgrasp.benchmark.supports import support_heights

BOOKCASE = "Kator Legaz#full-bookcase"  # open shelves, not reserved


@pytest.fixture(scope="module")
def catalog():
    return read_catalog()


def test_reserved_ids_are_refused(catalog):
    reserved = reserved_ids()
    assert len(reserved) >= 30
    entries = [e for e in catalog if e.reserved]
    assert {e.id for e in entries} <= reserved and len(entries) >= 20
    with pytest.raises(BenchmarkError, match="reserved"):
        load_furniture(entries[0])


def test_furniture_is_upright_in_metres_facing_minus_y(catalog):
    entry = catalog_entry(BOOKCASE)
    mesh = load_furniture(entry)
    assert np.allclose(mesh.extents, [entry.width_m, entry.depth_m, entry.height_m], atol=1e-6)
    assert abs(mesh.bounds[0, 2]) < 1e-9 and np.allclose(mesh.bounds[:, :2].mean(0), 0, atol=1e-6)
    # open toward -y: from above a shelf, nothing lies in front; the back panel lies behind
    from flexgrasp.geometry.sdf import ExactSDF

    sdf = ExactSDF([mesh], margin_m=0.0)
    y0, y1 = mesh.bounds[:, 1]
    probe = np.array([[0.2, y0 + 0.08]])
    shelf = [h for h in support_heights(mesh, probe)[0] if 0.6 < h < 1.0][0]
    z = shelf + 0.05
    front = np.stack([np.full(30, 0.2), np.linspace(y0 + 0.03, y0 - 0.4, 30), np.full(30, z)], 1)
    back = np.stack([np.full(30, 0.2), np.linspace(y0 + 0.03, y1 + 0.1, 30), np.full(30, z)], 1)
    assert sdf.query(front)[0].min() > 0.01
    assert sdf.query(back)[0].min() < 0.005


def test_support_heights_on_a_crafted_shelf():
    """Tops of boards with room above are supports; their undersides, and a board with
    less than the clearance above it, are not."""
    boards = []
    for z in (0.0, 0.40, 0.45, 1.0):  # the 0.40 board has only 4 cm above it
        b = trimesh.creation.box(extents=(0.8, 0.4, 0.01))
        b.apply_translation((0, 0, z + 0.005))
        boards.append(b)
    mesh = trimesh.util.concatenate(boards)
    (heights,) = support_heights(mesh, np.array([[0.1, 0.05]]), clearance_m=0.12)
    assert np.allclose(sorted(heights), [0.01, 0.46, 1.01], atol=1e-6)
    (outside,) = support_heights(mesh, np.array([[2.0, 0.0]]))
    assert outside == []


def _crafted_shelf() -> trimesh.Trimesh:
    """A 0.8 x 0.4 x 1.1 m shelf unit, open at the front (-y), on a 10 cm plinth: boards with
    tops at 0.12, 0.50 and 1.00 m (the 1.00 one has 8 cm above it, too little), a top at
    1.10 m, and a closed compartment (a door in front) from 0.50 to 1.00 m on the right."""
    w, d, t = 0.8, 0.4, 0.02

    def panel(x0, x1, y0, y1, z0, z1):
        return trimesh.creation.box(
            extents=(x1 - x0, y1 - y0, z1 - z0),
            transform=trimesh.transformations.translation_matrix(
                ((x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2)
            ),
        )

    parts = [
        panel(-w / 2, -w / 2 + t, -d / 2, d / 2, 0, 1.10),  # left side
        panel(w / 2 - t, w / 2, -d / 2, d / 2, 0, 1.10),  # right side
        panel(-w / 2, w / 2, d / 2 - t, d / 2, 0, 1.10),  # back
        panel(-w / 2, w / 2, -d / 2, d / 2, 0.0, 0.12),  # plinth and bottom board
        panel(-w / 2, w / 2, -d / 2, d / 2, 0.48, 0.50),  # middle board
        panel(-w / 2, w / 2, -d / 2, d / 2, 0.98, 1.00),  # board under the top: 8 cm gap
        panel(-w / 2, w / 2, -d / 2, d / 2, 1.08, 1.10),  # top
        panel(-t / 2, t / 2, -d / 2, d / 2, 0.50, 0.98),  # divider
        panel(0.0, w / 2, -d / 2, -d / 2 + t, 0.50, 0.98),  # the right compartment's door
    ]
    return trimesh.util.concatenate(parts)


def test_supports_found_on_a_crafted_shelf():
    from flexgrasp.benchmark.supports import find_supports

    supports = find_supports(_crafted_shelf(), min_clearance_m=0.15)
    found = sorted((round(s.height, 3), round(s.center[0], 2)) for s in supports)
    heights = sorted({h for h, _ in found})
    # the bottom board, the middle board's open left half, the top; never an underside, the
    # board with 8 cm of room, the board under the divider or the floor of the closed
    # compartment (x > 0)
    assert heights == [0.12, 0.5, 1.1], found
    middle = [s for s in supports if abs(s.height - 0.5) < 1e-3]
    assert len(middle) == 1 and middle[0].center[0] < 0 and middle[0].size[0] < 0.4
    top = [s for s in supports if abs(s.height - 1.1) < 1e-3][0]
    assert top.clearance == 1.0 and top.size[0] > 0.6
    bottom = [s for s in supports if abs(s.height - 0.12) < 1e-3][0]
    assert abs(bottom.clearance - 0.36) < 0.01


def test_largest_rectangle():
    from flexgrasp.benchmark.supports import largest_rectangle

    mask = np.zeros((6, 8), bool)
    mask[1:4, 2:7] = True  # 3 x 5 = 15
    mask[5, :] = True  # 1 x 8 = 8
    assert largest_rectangle(mask) == (1, 4, 2, 7)
    assert largest_rectangle(np.zeros((3, 3), bool)) is None


def test_a_small_real_furniture_build(tmp_path):
    """Two real models, one object: placements at rest on the supports found, the models'
    licences in the manifest, no reserved id, the same set for the same seed."""
    from flexgrasp.benchmark.build import build_benchmark, build_summary
    from flexgrasp.benchmark.replicagrasp import ReplicaGraspSet
    from flexgrasp.benchmark.sh3d import catalog_entry, receptacle_name

    names = [receptacle_name(catalog_entry(i)) for i in (BOOKCASE, "Scopia#table4")]
    kwargs = dict(objects=["mug", "apple"], receptacles=names, furniture="sh3d", workers=1)
    manifest = build_benchmark(tmp_path / "a", seed=0, **kwargs)
    summary = build_summary(manifest)
    assert summary["furniture_models"] == 2 and summary["reserved_ids_used"] == 0
    assert summary["placements_at_rest"] >= 6
    assert all("license" in m and m["id"] for m in manifest["furniture_models"].values())
    bench = ReplicaGraspSet(tmp_path / "a")
    for row in manifest["instances"]:
        scene = bench.scene(row["key"])
        low = scene.object_mesh.bounds[0, 2]
        assert abs(low - row["support_height"]) < 0.015
    again = build_benchmark(tmp_path / "b", seed=0, **kwargs)
    strip = lambda m: [{k: v for k, v in r.items() if k != "attempts"} for r in m["instances"]]  # noqa: E731
    assert strip(again) == strip(manifest)


def test_a_composed_room():
    """A kitchen of real furniture: 5-15 pieces, none overlapping another, the walls, every
    support on the floor plan, no reserved model, the same room for the same seed."""
    from flexgrasp.benchmark.rooms import MIN_PIECES, compose_room

    room = compose_room("kitchen", seed=3)
    again = compose_room("kitchen", seed=3)
    assert room.source["pieces"] == again.source["pieces"]
    assert np.array_equal(room.furniture.vertices, again.furniture.vertices)
    assert MIN_PIECES <= len(room.source["pieces"]) <= 15
    assert not set(room.source["pieces"]) & reserved_ids()
    lo, hi = room.furniture.bounds
    assert hi[2] == pytest.approx(2.6) and lo[2] == pytest.approx(0.0, abs=1e-6)
    for s in room.supports:
        assert lo[0] <= s.center[0] <= hi[0] and lo[1] <= s.center[1] <= hi[1]
        assert 0.05 <= s.height <= 2.0
    # the pieces stand apart (footprints 5 cm apart on x or y) and inside the walls
    feet = np.array(room.source["footprints_m"])
    for i in range(len(feet)):
        for j in range(i):
            a, b = feet[i], feet[j]
            assert (a[0] >= b[1] + 0.049).any() or (a[1] <= b[0] - 0.049).any(), (i, j)
    assert (feet[:, 0, 0] >= lo[0] + 0.099).all() and (feet[:, 1, 1] <= hi[1] - 0.099).all()
    assert (feet[:, 0, 1] >= lo[1] - 1e-6).all() and (feet[:, 1, 0] <= hi[0] + 1e-6).all()


def test_unseen_objects_travel_with_the_set(tmp_path):
    """--objects-from sh3d: library objects placed on box furniture, their meshes written
    into the set, read back by the reader; the set's label says what it holds."""
    from flexgrasp.benchmark.build import build_benchmark
    from flexgrasp.benchmark.replicagrasp import ReplicaGraspSet
    from flexgrasp.benchmark.sh3d import UNSEEN_OBJECTS, object_name
    from flexgrasp.evaluate.benchmark import bench_label

    names = [object_name(catalog_entry(i)) for i in UNSEEN_OBJECTS[:2]]
    manifest = build_benchmark(
        tmp_path, objects=names, receptacles=["table"], object_set="sh3d", workers=1
    )
    assert manifest["kept"] >= 2 and manifest["object_set"] == "sh3d"
    assert sorted(p.stem for p in (tmp_path / "objects").glob("*.ply")) == sorted(
        {r["object"] for r in manifest["instances"]}
    )
    bench = ReplicaGraspSet(tmp_path)
    key = manifest["instances"][0]["key"]
    scene = bench.scene(key)
    assert abs(scene.object_mesh.bounds[0, 2] - 0.75) < 0.015  # on the table top
    assert bench_label(manifest) == "boxes, unseen objects"
    assert bench_label({}) == "ReplicaGrasp"
    with pytest.raises(BenchmarkError, match="unknown objects"):
        build_benchmark(tmp_path / "x", objects=["mug"], object_set="sh3d", workers=1)
