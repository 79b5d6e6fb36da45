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


def _y_up_room(path):
    """A glTF of two named nodes, y up: a 2 m tall cabinet and a 10 cm cup on it."""
    to_y_up = np.array([[1, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]], float)
    scene = trimesh.Scene()
    cabinet = trimesh.creation.box(extents=(0.6, 0.4, 2.0)).apply_translation((0, 0, 1.0))
    cup = trimesh.creation.cylinder(radius=0.04, height=0.1).apply_translation((0, 0, 2.05))
    scene.add_geometry(cabinet, node_name="cabinet", geom_name="cabinet_mesh", transform=to_y_up)
    scene.add_geometry(cup, node_name="cup_node", geom_name="cup_mesh", transform=to_y_up)
    scene.export(path)


def test_a_y_up_gltf_scene_loads_upright_and_a_node_becomes_the_object(tmp_path):
    from flexgrasp.scene import SceneError, load_scene

    _y_up_room(tmp_path / "room.glb")
    scene_file = tmp_path / "scene.yaml"
    scene_file.write_text("scene_file: room.glb\nobject: {scene_node: cup_node}\n")
    scene = load_scene(scene_file)
    assert scene.object_name == "cup_node" and len(scene.obstacles) == 1
    np.testing.assert_allclose(
        scene.obstacles[0].bounds, [[-0.3, -0.2, 0], [0.3, 0.2, 2]], atol=1e-6
    )
    np.testing.assert_allclose(scene.object_mesh.bounds[:, 2], [2.0, 2.1], atol=1e-6)
    # by the mesh's name too; a z-up reading of the same file lies on its side
    scene_file.write_text("scene_file: room.glb\nobject: {scene_node: cup_mesh}\n")
    assert load_scene(scene_file).object_mesh.bounds[0, 2] > 1.99
    scene_file.write_text("scene_file: room.glb\nup: z\nobject: {scene_node: cup_node}\n")
    assert np.ptp(load_scene(scene_file).obstacles[0].bounds[:, 2]) < 0.5
    for text, message in [
        ("scene_file: room.glb\nobject: {scene_node: cup_nod}\n", "did you mean 'cup_node'"),
        (
            "scene_file: room.glb\nobject: {scene_node: cup_node, position: [0, 0, 1]}\n",
            "placed by its file",
        ),
        ("object: {scene_node: cup_node}\n", "scene_file"),
        ("scene_file: room.glb\nup: x\nobject: {scene_node: cup_node}\n", "'up' must be y"),
        ("scene_file: none.glb\nobject: {scene_node: cup_node}\n", "not found"),
        ("scene_file: room.glb\nobject: {scene_nod: cup_node}\n", "did you mean 'scene_node'"),
    ]:
        scene_file.write_text(text)
        with pytest.raises(SceneError, match=message):
            load_scene(scene_file)


def test_the_example_room():
    from pathlib import Path

    from flexgrasp.scene import check_object, load_scene

    root = Path(__file__).resolve().parents[1]
    scene = load_scene(root / "examples" / "room" / "scene.yaml")
    assert scene.object_name == "mug_01" and len(scene.obstacles) == 9
    bounds = np.concatenate([o.bounds for o in scene.obstacles])
    assert bounds[:, 2].min() == pytest.approx(0.0, abs=1e-6) and bounds[
        :, 2
    ].max() == pytest.approx(2.5)
    assert 1.3 < scene.object_center[2] < 1.5 and check_object(scene) is None
