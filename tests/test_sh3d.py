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
    support_heights,
)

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
