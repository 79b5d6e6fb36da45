import warnings

import numpy as np
import pytest
import trimesh

from flexgrasp.errors import MeshError
from flexgrasp.geometry.mesh_io import load_mesh


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".stl", ".glb", ".off"])
def test_formats_load_in_metres(tmp_path, suffix):
    box = trimesh.creation.box(extents=(0.1, 0.2, 0.3))
    path = tmp_path / f"box{suffix}"
    box.export(path)
    mesh = load_mesh(path)
    assert np.allclose(np.ptp(mesh.vertices, axis=0), [0.1, 0.2, 0.3], atol=1e-6)
    assert mesh.is_watertight
    in_mm = tmp_path / f"mm{suffix}"
    trimesh.Trimesh(box.vertices * 1000, box.faces).export(in_mm)
    assert np.allclose(np.ptp(load_mesh(in_mm, units="mm").vertices, axis=0), [0.1, 0.2, 0.3])


def test_gltf_scene_with_parts_is_merged(tmp_path):
    a = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    b = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    b.apply_translation((0.5, 0, 0))
    path = tmp_path / "two.gltf"
    trimesh.Scene([a, b]).export(path)
    assert len(load_mesh(path).faces) == 24


def _write_obj(path, verts, faces):
    lines = [f"v {x} {y} {z}" for x, y, z in verts]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_missing_file(tmp_path):
    with pytest.raises(MeshError, match=r"nope\.obj: file not found"):
        load_mesh(tmp_path / "nope.obj")


def test_empty_file(tmp_path):
    (tmp_path / "e.obj").write_text("")
    with pytest.raises(MeshError, match=r"e\.obj: file is empty"):
        load_mesh(tmp_path / "e.obj")


def test_unsupported_format(tmp_path):
    (tmp_path / "m.fbx").write_text("x")
    with pytest.raises(MeshError, match="unsupported mesh format"):
        load_mesh(tmp_path / "m.fbx")


def test_garbage_file(tmp_path):
    (tmp_path / "g.ply").write_bytes(b"\x00\x01garbage" * 10)
    with pytest.raises(MeshError, match=r"g\.ply"):
        load_mesh(tmp_path / "g.ply")


def test_no_faces(tmp_path):
    path = tmp_path / "pts.obj"
    path.write_text("v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\n")
    with pytest.raises(MeshError, match="no (triangle )?faces"):
        load_mesh(path)


def test_non_finite(tmp_path):
    path = _write_obj(
        tmp_path / "nan.obj", [(0, 0, 0), (0.1, 0, 0), (0, float("nan"), 0)], [(0, 1, 2)]
    )
    with pytest.raises(MeshError, match="non-finite"):
        load_mesh(path)


def test_degenerate_faces(tmp_path):
    path = _write_obj(tmp_path / "flat.obj", [(0, 0, 0), (0.1, 0, 0), (0.2, 0, 0)], [(0, 1, 2)])
    with pytest.raises(MeshError, match="degenerate"):
        load_mesh(path)
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    verts = np.vstack([box.vertices, [[0.3, 0, 0], [0.4, 0, 0], [0.5, 0, 0]]])
    faces = np.vstack([box.faces, [[8, 9, 10]]])
    path = _write_obj(tmp_path / "some.obj", verts, faces)
    with pytest.warns(UserWarning, match="dropped 1 degenerate"):
        assert len(load_mesh(path).faces) == 12


def test_absurd_size_names_the_units(tmp_path):
    box = trimesh.creation.box(extents=(100.0, 200.0, 300.0))  # a mug in mm read as metres
    path = tmp_path / "mug.stl"
    box.export(path)
    with pytest.raises(MeshError, match="set the right units"):
        load_mesh(path, units="m")
    assert load_mesh(path, units="mm").extents.max() == pytest.approx(0.3)


def test_non_watertight_warns_but_loads(tmp_path):
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    open_box = trimesh.Trimesh(box.vertices, box.faces[2:], process=False)
    path = tmp_path / "open.ply"
    open_box.export(path)
    with pytest.warns(UserWarning, match="not watertight"):
        mesh = load_mesh(path)
    assert len(mesh.faces) == 10


def test_watertight_mesh_does_not_warn(tmp_path):
    path = tmp_path / "b.ply"
    trimesh.creation.box(extents=(0.1, 0.1, 0.1)).export(path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_mesh(path)
