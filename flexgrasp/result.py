"""What a search returns: the kept humans with their parameters, meshes, losses and metrics,
and the output folder they are written to::

    DIR/result.npz     per sample (K first): body_pose, global_orient, transl,
                       right_hand_pose, left_hand_pose (the free hand's at rest),
                       vertices, joints, hand_vertices, grasp_orient, grasp_transl,
                       alpha, pose_latent, grasp_latent, loss_<term>, loss_total;
                       two-handed results also left_hand_vertices, left_grasp_orient,
                       left_grasp_transl (alpha and grasp_latent: the right's, then the left's)
                       (orientations axis-angle, radians); faces,
                       hand_faces, object_vertices, object_faces, obstacle_vertices,
                       obstacle_faces (all obstacles as one mesh, when there are any)
    DIR/result.json    schema version, conventions (units, up axis, frame, backend, body
                       shape), feasibility, per-sample losses and metrics, the aggregate
                       metrics, timings, seed, configuration, joint names, versions
    DIR/sample_NN.ply  each human (NN = rank, 00 is the best)
    DIR/object.ply, DIR/scene.ply   the object; object and obstacles together
    DIR/preview.png    the best samples in the scene
"""

from __future__ import annotations

import importlib.metadata as md
import json
import os
import platform
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from flexgrasp.errors import FlexgraspError
from flexgrasp.scene import Scene
from flexgrasp.viz.preview import preview_image
from flexgrasp.viz.render import OBJECT_RGB, OBSTACLE_RGB, distinct_colors, rgb

ARRAY_KEYS = (
    "body_pose",
    "global_orient",
    "transl",
    "right_hand_pose",
    "left_hand_pose",
    "vertices",
    "joints",
    "hand_vertices",
    "grasp_orient",
    "grasp_transl",
    "alpha",
    "pose_latent",
    "grasp_latent",
)


#: result.json's layout; 2: orientations axis-angle, joints, conventions
SCHEMA_VERSION = 2


class ResultError(FlexgraspError, ValueError):
    """A result cannot be written where it was asked to go."""


@dataclass
class Result:
    """K generated humans for one scene, best first (metres, radians).

    arrays: name -> (K, ...) numpy arrays (:data:`ARRAY_KEYS`); losses: term -> (K,), with
    "total"; sample_metrics: one dict per sample; metrics: the aggregate over the samples
    (keys of :data:`flexgrasp.metrics.METRIC_KEYS`); feasible/reason: whether any
    sample joins body and grasp (hands within ``search.max_hand_residual_mm``), and why not.
    """

    scene: Scene
    faces: np.ndarray
    hand_faces: np.ndarray
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    losses: dict[str, np.ndarray] = field(default_factory=dict)
    sample_metrics: list[dict] = field(default_factory=list)
    metrics: dict = field(default_factory=dict)
    feasible: bool = True
    reason: str | None = None
    interrupted: bool = False
    info: dict = field(default_factory=dict)  # method, seed, timings, config, history

    def __len__(self) -> int:
        return len(self.arrays.get("vertices", ()))

    @property
    def vertices(self) -> np.ndarray:
        """(K, V, 3) body vertices of the samples, best first."""
        return self.arrays["vertices"]

    # ------------------------------------------------------------------ output
    def to_json(self) -> dict:
        samples = []
        for k in range(len(self)):
            samples.append(
                {
                    "rank": k,
                    "loss": float(self.losses["total"][k]),
                    "losses": {
                        t: float(v[k])
                        for t, v in self.losses.items()
                        if t not in ("total", "search_total")
                    },
                    "metrics": self.sample_metrics[k] if k < len(self.sample_metrics) else {},
                    "feasible": bool(self.sample_metrics[k].get("feasible", True))
                    if k < len(self.sample_metrics)
                    else None,
                    "mesh": f"sample_{k:02d}.ply",
                }
            )
            if "body_shapes" in self.info:  # a population: each sample its own body
                samples[-1]["body_shape"] = self.info["body_shapes"][k]
        config = self.info.get("config", {})
        models = config.get("models", {})
        return {
            "schema_version": SCHEMA_VERSION,
            "conventions": {
                "units": "metres; angles in radians, every orientation axis-angle",
                "up": "+z (the floor is z = 0)",
                "frame": "the scene file's world frame",
                "backend": models.get("backend"),
                "body_shape": self.info.get("body_shape")
                or ("per sample" if "body_shapes" in self.info else None)
                or {"phenotype": models.get("phenotype")},
            },
            "scene": self.scene.name,
            "scene_file": self.scene.source,
            "object": self.scene.object_name,
            "feasible": self.feasible,
            "reason": self.reason,
            "interrupted": self.interrupted,
            "samples_kept": len(self),
            "metrics": self.metrics,
            "samples": samples,
            **self.info,
            "versions": versions(),
        }

    def save(self, out_dir: str | Path, preview: bool = True) -> list[Path]:
        """Write the output folder (module docstring); returns the files written.

        Whole results or none: the folder is written as a hidden sibling and renamed into
        place, replacing an earlier result there (no stale ``sample_NN.ply`` of a larger
        run, no files of two runs after a kill). A folder holding anything but a flexgrasp
        result is never replaced (:class:`ResultError`)."""
        out = Path(out_dir)
        if out.exists() and not out.is_dir():
            raise ResultError(f"{out} is a file; give a folder for the result")
        if out.is_dir() and any(out.iterdir()) and not (out / "result.json").is_file():
            raise ResultError(
                f"{out} holds files that are not a flexgrasp result (no result.json): it is "
                "not replaced; give a new or empty folder"
            )
        out.parent.mkdir(parents=True, exist_ok=True)
        for pattern in (f".{out.name}.partial-*", f".{out.name}.replaced-*"):
            for stale in out.parent.glob(pattern):  # left by a killed save
                shutil.rmtree(stale, ignore_errors=True)
        tmp = out.parent / f".{out.name}.partial-{os.getpid()}"
        tmp.mkdir()
        try:
            names = [p.name for p in self._write_files(tmp, preview)]
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        old = out.parent / f".{out.name}.replaced-{os.getpid()}"
        if out.exists():
            os.replace(out, old)
        os.replace(tmp, out)
        shutil.rmtree(old, ignore_errors=True)
        return [out / n for n in names]

    def _write_files(self, out: Path, preview: bool) -> list[Path]:
        written = []
        obj = self.scene.object_mesh
        arrays = {k: v for k, v in self.arrays.items()}
        arrays.update({f"loss_{k}": v for k, v in self.losses.items()})
        arrays.update(
            faces=self.faces,
            hand_faces=self.hand_faces,
            object_vertices=np.asarray(obj.vertices, dtype=np.float32),
            object_faces=np.asarray(obj.faces),
        )
        obstacles = self.scene.obstacle_mesh()
        if obstacles is not None:
            arrays.update(
                obstacle_vertices=np.asarray(obstacles.vertices, dtype=np.float32),
                obstacle_faces=np.asarray(obstacles.faces),
            )
        written.append(_atomic(out / "result.npz", lambda p: np.savez_compressed(p, **arrays)))
        colors = distinct_colors(max(len(self), 1))  # the viewer's, sample by sample
        for k in range(len(self)):
            mesh = trimesh.Trimesh(self.vertices[k], self.faces, process=False)
            mesh = _coloured(mesh, colors[k])
            written.append(
                _atomic(out / f"sample_{k:02d}.ply", lambda p, m=mesh: m.export(p, "ply"))
            )
        obj_ply = _coloured(trimesh.Trimesh(obj.vertices, obj.faces, process=False), OBJECT_RGB)
        written.append(_atomic(out / "object.ply", lambda p: obj_ply.export(p, "ply")))
        scene_mesh = _scene_mesh(self.scene)
        written.append(_atomic(out / "scene.ply", lambda p: scene_mesh.export(p, "ply")))
        if preview and len(self):
            written.append(_atomic(out / "preview.png", self._write_preview))
        text = json.dumps(self.to_json(), indent=2, default=_json_default)
        written.append(_atomic(out / "result.json", lambda p: Path(p).write_text(text)))
        return written

    def _write_preview(self, path: str) -> None:
        labels = []
        for j in range(len(self)):
            hm = (
                self.sample_metrics[j].get("hand_match_mm", float("nan"))
                if self.sample_metrics
                else 0
            )
            # the loss that ranks them (the search's, before the finishing steps)
            rank_loss = self.losses.get("search_total", self.losses["total"])[j]
            hand = self.sample_metrics[j].get("hand", "right") if self.sample_metrics else "right"
            said = {"left": ", left hand", "both": ", both hands"}.get(hand, "")
            labels.append(f"#{j} loss {rank_loss:.3f}, hands {hm:.1f} mm{said}")
        # a population shows every body in the overview: their heights differ
        together = min(len(self), 16) if "body_shapes" in self.info else 5
        preview_image(
            self.scene,
            self.vertices,
            self.faces,
            self.arrays["transl"][:, :2],
            labels,
            path,
            together=together,
        )


def _scene_mesh(scene: Scene) -> trimesh.Trimesh:
    """Object (orange) and obstacles (grey) in one coloured mesh."""
    parts = [(scene.object_mesh, OBJECT_RGB)] + [(o, OBSTACLE_RGB) for o in scene.obstacles]
    return trimesh.util.concatenate(
        [_coloured(trimesh.Trimesh(m.vertices, m.faces, process=False), c) for m, c in parts]
    )


def _coloured(mesh: trimesh.Trimesh, color) -> trimesh.Trimesh:
    """``mesh`` with every vertex of one colour: 8-bit RGB, or floats 0-1."""
    c = rgb(color) if all(isinstance(x, float) for x in color) else tuple(color)
    rgba = np.array([*c, 255], dtype=np.uint8)
    mesh.visual.vertex_colors = np.tile(rgba, (len(mesh.vertices), 1))
    return mesh


def _atomic(path: Path, write) -> Path:
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    write(str(tmp))
    os.replace(tmp, path)
    return path


def _json_default(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON serializable: {type(x).__name__}")


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for pkg in ("flexgrasp", "torch", "numpy", "anny", "trimesh", "libigl"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            pass
    return out


def load_result_arrays(out_dir: str | Path) -> dict[str, np.ndarray]:
    """The arrays of ``DIR/result.npz`` as a dict."""
    with np.load(Path(out_dir) / "result.npz") as data:
        return {k: data[k] for k in data.files}
