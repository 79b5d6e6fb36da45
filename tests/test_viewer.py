"""The viewer in headless Chromium, the static HTML export, mesh exports and the offscreen
renders."""

import json
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from flexgrasp.result import Result
from flexgrasp.scene import scene_from_dict
from flexgrasp.viz.render import MeshItem, contact_sheet, distinct_colors

from .headless_browser import CHROMIUM, headless_page

needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed")


@pytest.fixture(scope="module")
def result_dir(anny_body, tmp_path_factory):
    """A result folder of three A-pose bodies beside a shelf with a box on it."""
    with torch.no_grad():
        v = anny_body(torch.zeros(1, anny_body.num_body_joints, 3)).vertices[0].numpy()
    v = v - [0, 0, v[:, 2].min()]
    samples = np.stack([v + [dx, -0.6, 0] for dx in (-0.6, 0.0, 0.6)]).astype(np.float32)
    scene = scene_from_dict(
        {
            "object": {"box": [0.06, 0.06, 0.1], "position": [0, 0, 0.96]},
            "obstacles": [{"box": [1.0, 0.4, 0.02], "position": [0, 0, 0.9]}],
        }
    )
    rows = [
        {
            "obj_contact_pct": 1.0 + k,
            "obj_penet_pct": 0.5,
            "obst_penet_pct": 0.0,
            "ground_cm": 0.0,
            "hand_match_mm": 2.0 + k,
            "feasible": True,
        }
        for k in range(3)
    ]
    result = Result(
        scene=scene,
        faces=anny_body.faces,
        hand_faces=np.zeros((0, 3), np.int64),
        arrays={"vertices": samples, "transl": samples[:, 0]},
        losses={"total": np.array([0.1, 0.2, 0.3]), "hand_match": np.zeros(3)},
        sample_metrics=rows,
        metrics={},
    )
    out = tmp_path_factory.mktemp("result")
    result.save(out)
    return out


def _colourful_share(img: np.ndarray, rgb) -> float:
    """Share of saturated pixels with the hue of ``rgb`` (lighting changes brightness and
    saturation, not the hue)."""
    from matplotlib.colors import rgb_to_hsv

    hsv = rgb_to_hsv(np.clip(img.reshape(-1, 3), 0, 1))
    hue = rgb_to_hsv(np.asarray(rgb, np.float64))[0]
    dh = np.abs(hsv[:, 0] - hue)
    dh = np.minimum(dh, 1 - dh)
    return float(np.mean((dh < 0.04) & (hsv[:, 1] > 0.2) & (hsv[:, 2] > 0.2)))


def _read_png(path):
    import matplotlib.image as mpimg

    return mpimg.imread(path)[..., :3]


def _settled_screenshot(page, path, colours, timeout_s: float = 90.0) -> np.ndarray:
    """The page's screenshot once every colour of ``colours`` is on screen, or the last one
    taken by ``timeout_s``: the scene fades in over seconds, and a busy machine (another
    job's CPU, swiftshader's WebGL on the CPU) took longer than any fixed wait."""
    deadline = time.monotonic() + timeout_s
    while True:
        page.screenshot(str(path))
        img = _read_png(path)
        settled = all(_colourful_share(img, rgb) > 0.002 for rgb in colours)
        if settled or time.monotonic() > deadline:
            return img
        time.sleep(2.0)


def test_exports(result_dir, tmp_path):
    from flexgrasp.viewer import export_meshes
    from flexgrasp.viewer.export import ROOT_NODE
    from flexgrasp.viz.render import OBJECT_RGB

    glb = trimesh.load(export_meshes(result_dir, "glb", tmp_path / "s.glb"))
    assert {"obstacles", "object", "sample_00", "sample_02"} <= set(glb.geometry)
    assert len(glb.geometry["sample_01"].vertices) == 13718
    # y-up: the meshes keep flexgrasp's z-up coordinates under one root node that turns them
    transform, geometry = glb.graph["sample_00"]
    assert ROOT_NODE in glb.graph.nodes and geometry == "sample_00"
    up = trimesh.transform_points(glb.geometry["sample_00"].vertices, transform)
    assert abs(up[:, 1].min()) < 1e-4 and up[:, 1].max() > 1.4  # standing along +y
    material = glb.geometry["object"].visual.material
    assert np.allclose(np.asarray(material.baseColorFactor[:3]), OBJECT_RGB, atol=1)
    ply = trimesh.load(export_meshes(result_dir, "ply", tmp_path / "s.ply"))
    assert len(ply.vertices) >= 3 * 13718 and ply.visual.vertex_colors.shape[1] == 4
    assert abs(ply.vertices[:, 2].min()) < 1e-4  # PLY stays z-up
    obj = export_meshes(result_dir, "obj", tmp_path / "s.obj")
    text = obj.read_text()
    names = [ln.split()[1] for ln in text.splitlines() if ln.startswith(("o ", "g "))]
    assert {"object", "obstacles", "sample_00", "sample_02"} <= set(names)
    assert "mtllib s.mtl" in text and "newmtl object" in (tmp_path / "s.mtl").read_text()
    ys = np.array([float(ln.split()[2]) for ln in text.splitlines() if ln.startswith("v ")])
    assert abs(ys.min()) < 1e-4 and ys.max() > 1.4  # y-up
    with pytest.raises(ValueError, match="glb, ply or obj"):
        export_meshes(result_dir, "fbx")


def test_saved_meshes_have_the_viewers_colours(result_dir):
    from flexgrasp.viz.render import OBJECT_RGB, distinct_colors, rgb

    first = trimesh.load(result_dir / "sample_00.ply")
    assert tuple(first.visual.vertex_colors[0, :3]) == rgb(distinct_colors(3)[0])
    obj = trimesh.load(result_dir / "object.ply")
    assert tuple(obj.visual.vertex_colors[0, :3]) == OBJECT_RGB


BLENDER = shutil.which("blender")


def _blender(script: str, *args) -> dict:
    """Run ``tests/<script>`` in headless Blender with ``args``; its ``RESULT {json}`` line."""
    path = Path(__file__).with_name(script)
    run = subprocess.run(
        [BLENDER, "-b", "--factory-startup", "--python", str(path), "--", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    lines = [ln for ln in run.stdout.splitlines() if ln.startswith("RESULT ")]
    assert run.returncode == 0 and lines, run.stdout[-2000:] + run.stderr[-2000:]
    return json.loads(lines[-1][len("RESULT ") :])


@pytest.mark.skipif(BLENDER is None, reason="blender is not installed (make system-deps)")
@pytest.mark.parametrize("fmt", ["glb", "obj"])
def test_blender_imports_the_export_upright(result_dir, tmp_path, fmt):
    """Debian's Blender, headless, imports the export with its own importer: the humans stand
    on Blender's floor (z-up), 1.4 m or more tall, in the viewer's colours."""
    from flexgrasp.viewer import export_meshes
    from flexgrasp.viz.render import OBJECT_RGB

    path = export_meshes(result_dir, fmt, tmp_path / f"s.{fmt}")
    found = _blender("blender_import.py", path)
    samples = {k: v for k, v in found.items() if k.startswith("sample_")}
    assert len(samples) == 3
    for v in samples.values():
        assert abs(v["min_z"]) < 1e-3 and v["max_z"] > 1.4
    assert found["object"]["min_z"] > 0.9  # on the shelf, not under the floor
    assert np.allclose(found["object"]["color"], np.array(OBJECT_RGB) / 255, atol=0.02)


@needs_chromium
def test_static_html_export_renders_without_a_server(result_dir, tmp_path):
    from flexgrasp.viewer import export_html

    html = export_html(result_dir, tmp_path / "view.html")
    assert "__VISER_EMBED_DATA__" in html.read_text()[:2_000_000]
    with headless_page(html.as_uri(), settle_s=10) as page:
        assert page.evaluate("document.querySelectorAll('canvas').length") >= 1
        img = _settled_screenshot(page, tmp_path / "static.png", distinct_colors(3))
    for rgb in distinct_colors(3):
        assert _colourful_share(img, rgb) > 0.002  # each sample's colour is on screen


@needs_chromium
def test_live_viewer_serves_the_meshes_to_a_browser(result_dir, tmp_path):
    from flexgrasp.viewer import start_viewer

    server = start_viewer(result_dir, port=_free_port())
    try:
        with headless_page(f"http://127.0.0.1:{server.get_port()}", settle_s=12) as page:
            assert len(server.get_clients()) == 1  # the page connected and got the scene
            img = _settled_screenshot(page, tmp_path / "live.png", distinct_colors(3))
    finally:
        server.stop()
    assert img.std() > 0.02  # not blank
    for rgb in distinct_colors(3):
        assert _colourful_share(img, rgb) > 0.002


def _free_port():
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_render_shows_the_human_where_expected(anny_body, tmp_path):
    with torch.no_grad():
        v = anny_body(torch.zeros(1, anny_body.num_body_joints, 3)).vertices[0].numpy()
    v = v - [0, 0, v[:, 2].min()]
    tile = [MeshItem(v, anny_body.faces, (0.2, 0.4, 0.9))]
    path = contact_sheet(
        [tile],
        tmp_path / "h.png",
        columns=1,
        tile_px=300,
        azimuth_deg=0,
        elevation_deg=0,
        floor=False,
    )
    img = _read_png(path)
    h, w, _ = img.shape
    body = (img.max(-1) - img.min(-1)) > 0.2  # bluish body pixels on white
    # the body fills the middle column, top to bottom, and leaves the corners white
    assert body[int(0.2 * h) : int(0.8 * h), int(0.45 * w) : int(0.55 * w)].mean() > 0.6
    for corner in (body[:20, :20], body[:20, -20:], body[-20:, :20], body[-20:, -20:]):
        assert not corner.any()


def test_preview_shows_samples_and_object(result_dir):
    img = _read_png(result_dir / "preview.png")
    for rgb in distinct_colors(3)[:2]:
        assert _colourful_share(img, rgb) > 0.001
    assert _colourful_share(img, (0.95, 0.45, 0.1)) > 0.0002  # the object (orange)


def test_click_ray_finds_the_nearest_surface():
    from flexgrasp.viewer.browser import _ray_hit

    near = trimesh.creation.box(extents=[1, 1, 1])  # faces at x = +-0.5
    far = trimesh.creation.box(extents=[1, 1, 1]).apply_translation([3, 0, 0])
    hit = _ray_hit([far, near], origin=(-5, 0.1, 0.2), direction=(1, 0, 0))
    assert np.allclose(hit, [-0.5, 0.1, 0.2])
    assert _ray_hit([near], origin=(-5, 3, 0), direction=(1, 0, 0)) is None


@pytest.fixture(scope="module")
def posed_result_dir(anny_body, tmp_path_factory):
    """A result folder of two humans posed from parameters (a bent pose and the A-pose),
    turned and moved on the floor, as ``grasp`` saves them."""
    from flexgrasp.config import Config

    gen = torch.Generator().manual_seed(0)
    lo, hi = anny_body.limits.lower, anny_body.limits.upper
    pose = torch.stack([lo + 0.3 * (hi - lo) * torch.rand(lo.shape, generator=gen), 0 * lo])
    orient = torch.tensor([[0.0, 0.0, 0.7], [0.0, 0.0, -2.0]])
    fingers = torch.zeros(2, len(anny_body.hand_joint_names), 3)
    with torch.no_grad():
        out = anny_body(pose, global_orient=orient, right_hand_pose=fingers)
    lift = -out.vertices[..., 2].amin(1)
    transl = torch.stack([torch.tensor([0.3, -0.5]), torch.tensor([-0.4, -0.7])])
    transl = torch.cat([transl, lift[:, None]], 1)
    arrays = {
        "body_pose": pose.numpy(),
        "global_orient": orient.numpy(),
        "right_hand_pose": fingers.numpy(),
        "transl": transl.numpy(),
        "vertices": (out.vertices + transl[:, None]).numpy(),
    }
    scene = scene_from_dict({"object": {"box": [0.06, 0.06, 0.1], "position": [0, 0, 0.96]}})
    result = Result(
        scene=scene,
        faces=anny_body.faces,
        hand_faces=np.zeros((0, 3), np.int64),
        arrays=arrays,
        losses={"total": np.array([0.1, 0.2])},
        sample_metrics=[{"feasible": True}, {"feasible": True}],
        metrics={},
        info={"config": Config().to_dict()},
    )
    out_dir = tmp_path_factory.mktemp("posed")
    result.save(out_dir, preview=False)
    return out_dir


def test_rigged_gltf_skins_to_the_saved_humans(posed_result_dir, tmp_path):
    import pygltflib

    from flexgrasp.viewer.export import Z_UP_TO_Y_UP
    from flexgrasp.viewer.rigged import export_rigged, skinned_vertices

    paths = export_rigged(posed_result_dir, out_dir=tmp_path)
    assert [p.name for p in paths] == ["sample_00_rigged.glb", "sample_01_rigged.glb"]
    saved = np.load(posed_result_dir / "result.npz")["vertices"]
    for k, path in enumerate(paths):
        doc = pygltflib.GLTF2().load_binary(str(path))
        assert len(doc.skins) == 1 and len(doc.skins[0].joints) == 104
        assert doc.nodes[0].name == "flexgrasp_z_up" and doc.scenes[0].nodes == [0]
        # at its stored pose the skinned mesh is the saved human (y-up), well within 1 mm
        up = saved[k] @ Z_UP_TO_Y_UP[:3, :3].T
        assert np.abs(skinned_vertices(path) - up).max() < 1e-3
    with pytest.raises(Exception, match="no sample 5"):
        export_rigged(posed_result_dir, [5], tmp_path)
    from typer.testing import CliRunner

    from flexgrasp.cli import app

    args = ["export", str(posed_result_dir), "--rigged", "--sample", "1"]
    args += ["--out", str(tmp_path / "c")]
    run = CliRunner().invoke(app, args)
    assert run.exit_code == 0 and (tmp_path / "c" / "sample_01_rigged.glb").is_file(), run.output


@pytest.mark.skipif(BLENDER is None, reason="blender is not installed (make system-deps)")
def test_blender_poses_the_rigged_human(posed_result_dir, tmp_path):
    """Blender imports the rigged GLB as an armature of the body's 104 bones, the human on its
    floor, and turning one bone moves the vertices it skins and only those."""
    from flexgrasp.viewer.rigged import export_rigged

    (path,) = export_rigged(posed_result_dir, [0], tmp_path)
    found = _blender("blender_rig.py", path, "lowerarm01.L")
    saved = np.load(posed_result_dir / "result.npz")["vertices"][0]
    assert found["bones"] == 104 and found["vertices"] == len(saved)
    assert abs(found["min_z"] - saved[:, 2].min()) < 1e-3
    assert abs(found["max_z"] - saved[:, 2].max()) < 1e-3
    # the left forearm and hand move (by up to the forearm's length), the rest stays
    assert 0.05 < found["moved_max"] < 0.5 and 0.02 < found["moved_share"] < 0.3


def test_a_rigged_left_hand_grasp_bends_the_left_fingers(anny_body, tmp_path):
    """A left-hand result (fingers in left_hand_pose, the right hand at rest) skins to its
    saved human: the export poses the left hand's fingers."""
    from flexgrasp.config import Config
    from flexgrasp.viewer.export import Z_UP_TO_Y_UP
    from flexgrasp.viewer.rigged import export_rigged, skinned_vertices

    gen = torch.Generator().manual_seed(3)
    pose = torch.zeros(1, anny_body.num_body_joints, 3)
    fingers = 0.4 * torch.rand(1, len(anny_body.hand_joint_names), 3, generator=gen)
    with torch.no_grad():
        out = anny_body(pose, left_hand_pose=fingers)
        flat = anny_body(pose).vertices
    assert (out.vertices - flat).norm(dim=-1).max() > 0.01  # the left fingers moved
    arrays = {
        "body_pose": pose.numpy(),
        "global_orient": np.zeros((1, 3), np.float32),
        "right_hand_pose": np.zeros((1, len(anny_body.hand_joint_names), 3), np.float32),
        "left_hand_pose": fingers.numpy(),
        "transl": np.zeros((1, 3), np.float32),
        "vertices": out.vertices.numpy(),
    }
    scene = scene_from_dict({"object": {"box": [0.06, 0.06, 0.1], "position": [0.3, 0, 0.96]}})
    result = Result(
        scene=scene,
        faces=anny_body.faces,
        hand_faces=np.zeros((0, 3), np.int64),
        arrays=arrays,
        losses={"total": np.array([0.1])},
        sample_metrics=[{"feasible": True, "hand": "left"}],
        metrics={},
        info={"config": Config().to_dict(), "hand": "left"},
    )
    result.save(tmp_path / "left", preview=False)
    (path,) = export_rigged(tmp_path / "left", out_dir=tmp_path)
    up = arrays["vertices"][0] @ Z_UP_TO_Y_UP[:3, :3].T
    assert np.abs(skinned_vertices(path) - up).max() < 1e-3


def test_the_viewer_labels_say_which_hand_grasps():
    from flexgrasp.viewer.browser import _sample_text

    row = {"loss": 0.5, "metrics": {"hand": "left", "hand_match_mm": 3.0}}
    assert "left hand" in _sample_text(0, row)
    assert "both hands" in _sample_text(1, {"loss": 0.5, "metrics": {"hand": "both"}})
    assert "hand" not in _sample_text(2, {"loss": 0.5, "metrics": {"hand": "right"}})
