"""An interactive browser viewer of a result folder (viser, served on localhost only), and a
static one-file HTML export of the same scene.

The viewer shows the obstacles (see-through grey), the object (orange) and the kept samples
in distinct colours, with a label per sample; the side panel toggles samples and lists each
one's losses and metrics. Drag to rotate, scroll to zoom, click a point to centre on it.
"""

from __future__ import annotations

import socket
from pathlib import Path

import numpy as np
import trimesh
import viser

from flexgrasp.viewer.meshes import ResultMeshes, load_result_meshes
from flexgrasp.viz.render import OBJECT_RGB, OBSTACLE_RGB, distinct_colors, rgb


def _sample_text(k: int, row: dict) -> str:
    m = row.get("metrics", {})
    parts = [f"#{k}", f"loss {row.get('loss', float('nan')):.3f}"]
    if m.get("hand", "right") != "right":  # the paper's right hand goes without saying
        parts.insert(1, f"{m['hand']} hand" if m["hand"] != "both" else "both hands")
    if "hand_match_mm" in m:
        parts.append(f"hands {m['hand_match_mm']:.1f} mm")
    if "obj_contact_pct" in m:
        parts.append(f"contact {m['obj_contact_pct']:.1f} %")
    return ", ".join(parts)


def _sample_table(meshes: ResultMeshes) -> str:
    """Markdown table of each sample's losses and metrics."""
    cols = [
        ("loss", None),
        ("hand_match", "losses"),
        ("obstacle_inter", "losses"),
        ("obstacle_conn", "losses"),
        ("gaze", "losses"),
        ("obj_contact_pct", "metrics"),
        ("obj_penet_pct", "metrics"),
        ("obst_penet_pct", "metrics"),
        ("hand_match_mm", "metrics"),
    ]
    head = "| # | hand | " + " | ".join(c for c, _ in cols) + " |"
    lines = [head, "|---" * (len(cols) + 2) + "|"]
    for k, row in enumerate(meshes.rows):
        vals = [row.get(c) if g is None else row.get(g, {}).get(c) for c, g in cols]
        hand = row.get("metrics", {}).get("hand", "right")
        lines.append(
            f"| {k} | {hand} | " + " | ".join("-" if v is None else f"{v:.4g}" for v in vals) + " |"
        )
    return "\n".join(lines)


def add_result_to_scene(server, meshes: ResultMeshes) -> list:
    """Add the scene and samples to a viser server; returns the sample mesh handles."""
    server.scene.set_up_direction("+z")
    if meshes.obstacles is not None:
        server.scene.add_mesh_simple(
            "/scene/obstacles",
            meshes.obstacles.vertices,
            meshes.obstacles.faces,
            color=OBSTACLE_RGB,
            opacity=0.45,
            side="double",
        )
    server.scene.add_mesh_simple(
        "/scene/object", meshes.object_mesh.vertices, meshes.object_mesh.faces, color=OBJECT_RGB
    )
    colors = distinct_colors(max(len(meshes.samples), 1))
    handles = []
    for k, v in enumerate(meshes.samples):
        handles.append(
            server.scene.add_mesh_simple(
                f"/samples/sample_{k:02d}",
                v,
                meshes.faces,
                color=rgb(colors[k]),
            )
        )
        top = v[np.argmax(v[:, 2])]
        # a short label above the head (the side panel has the details)
        server.scene.add_label(
            f"/samples/sample_{k:02d}/label", f"#{k}", position=tuple(top + np.array([0, 0, 0.06]))
        )
    return handles


def _ray_hit(meshes: list[trimesh.Trimesh], origin, direction) -> np.ndarray | None:
    """Nearest intersection of a ray with the meshes (Moller-Trumbore), or None."""
    o, d = np.asarray(origin, float), np.asarray(direction, float)
    best = None
    for m in meshes:
        tri = np.asarray(m.triangles)
        e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
        p = np.cross(d, e2)
        det = np.einsum("ij,ij->i", e1, p)
        ok = np.abs(det) > 1e-12
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        s = o - tri[:, 0]
        u = np.einsum("ij,ij->i", s, p) * inv
        q = np.cross(s, e1)
        w = (q @ d) * inv
        t = np.einsum("ij,ij->i", e2, q) * inv
        hit = ok & (u >= 0) & (w >= 0) & (u + w <= 1) & (t > 1e-6)
        if hit.any():
            tmin = t[hit].min()
            if best is None or tmin < best:
                best = tmin
    return None if best is None else o + best * d


def start_viewer(folder: str | Path, port: int = 8080, host: str = "127.0.0.1"):
    """Serve the viewer of a result folder on ``host:port`` (localhost by default); returns
    the viser server (``server.stop()`` ends it)."""
    meshes = load_result_meshes(folder)
    server = viser.ViserServer(host=host, port=port, label=f"flexgrasp: {meshes.title}")
    handles = add_result_to_scene(server, meshes)
    with server.gui.add_folder("samples"):
        boxes = []
        for k, h in enumerate(handles):
            row = meshes.rows[k] if k < len(meshes.rows) else {}
            box = server.gui.add_checkbox(_sample_text(k, row), initial_value=True)

            @box.on_update
            def _(event, h=h, box=box) -> None:
                h.visible = box.value

            boxes.append(box)
        only_best = server.gui.add_button("best only")
        show_all = server.gui.add_button("show all")

        @only_best.on_click
        def _(event) -> None:
            for k, (h, b) in enumerate(zip(handles, boxes, strict=True)):
                h.visible = b.value = k == 0

        @show_all.on_click
        def _(event) -> None:
            for h, b in zip(handles, boxes, strict=True):
                h.visible = b.value = True

    with server.gui.add_folder("losses and metrics", expand_by_default=False):
        server.gui.add_markdown(_sample_table(meshes))
    # (mesh, handle): the scene is always pickable, a sample only while it is shown
    pickable = [(meshes.object_mesh, None)] + (
        [(meshes.obstacles, None)] if meshes.obstacles else []
    )
    pickable += [
        (trimesh.Trimesh(v, meshes.faces, process=False), h)
        for v, h in zip(meshes.samples, handles, strict=True)
    ]

    @server.scene.on_click()
    def _(event) -> None:
        shown = [m for m, h in pickable if h is None or h.visible]
        point = _ray_hit(shown, event.ray_origin, event.ray_direction)
        if point is not None:
            event.client.camera.look_at = point

    _initial_camera(server, meshes)
    return server


def _initial_camera(server, meshes: ResultMeshes) -> None:
    """Look at the object from the front-right, a little above it."""
    c = meshes.object_mesh.bounds.mean(0)
    server.initial_camera.look_at = c
    server.initial_camera.position = c + np.array([1.6, -2.2, 0.6])
    server.initial_camera.up = (0.0, 0.0, 1.0)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def export_html(folder: str | Path, path: str | Path) -> Path:
    """One self-contained HTML file with the scene and samples (viser's client with the
    recording embedded): opens from disk, no server, no network."""
    meshes = load_result_meshes(folder)
    server = viser.ViserServer(host="127.0.0.1", port=_free_port(), verbose=False)
    try:
        serializer = server.get_scene_serializer()
        add_result_to_scene(server, meshes)
        _initial_camera(server, meshes)
        html = serializer.as_html()
    finally:
        server.stop()
    path = Path(path)
    path.write_text(html)
    return path
