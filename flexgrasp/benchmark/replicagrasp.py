"""The ReplicaGrasp file format, read and written by the same code for the real dataset and
for the benchmark this project builds.

- ``dset_info.npz``: key ``{obj}_{receptacle}_{orientation}_{index}`` -> an object array
  ``[translation (3,), rotation (3, 3), receptacle_state_index]``; the object's world
  vertices are ``v @ R.T + t`` (z up, floor at 0) for its own mesh vertices v.
- ``receptacles.npz``: receptacle name -> a list of ``[vertices, faces]``, one per
  articulation state.
- ``manifest.json`` (this project's addition; optional): per instance its object,
  receptacle, orientation, state, object height and split, with how the set was built.

Keys are enumerated, never assumed to form a full product. GRAB object names contain no
underscore, so a key splits into object (first token), orientation and index (last two) and
the receptacle (the rest).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from flexgrasp.data.objects import load_object_raw
from flexgrasp.errors import FlexgraspError
from flexgrasp.safe_files import check_npz_file
from flexgrasp.scene import Scene

VAL_SIZE = 500


class BenchmarkError(FlexgraspError, ValueError):
    """A benchmark folder or file cannot be used."""


@dataclass
class Instance:
    key: str
    object: str
    receptacle: str
    orientation: str
    index: int
    translation: np.ndarray
    rotation: np.ndarray
    state: int
    split: str = "test"
    height: float | None = None  # of the object's centre above the floor (m)


def parse_key(key: str) -> tuple[str, str, str, int]:
    """``{obj}_{receptacle}_{orientation}_{index}`` -> (obj, receptacle, orientation, index)."""
    parts = key.rsplit("_", 2)
    if len(parts) != 3:
        raise BenchmarkError(f"instance key '{key}' is not obj_receptacle_orientation_index")
    head, orientation, index = parts
    obj, _, receptacle = head.partition("_")
    if not obj or not receptacle or not index.isdigit():
        raise BenchmarkError(f"instance key '{key}' is not obj_receptacle_orientation_index")
    return obj, receptacle, orientation, int(index)


def write_dset_info(path: Path, instances: list[Instance]) -> None:
    entries = {}
    for inst in instances:
        value = np.empty(3, dtype=object)
        value[0] = np.asarray(inst.translation, dtype=np.float64)
        value[1] = np.asarray(inst.rotation, dtype=np.float64)
        value[2] = int(inst.state)
        entries[inst.key] = value
    np.savez(path, **entries)


def write_receptacles(path: Path, meshes: dict[str, list[trimesh.Trimesh]]) -> None:
    entries = {}
    for name, states in meshes.items():
        value = np.empty(len(states), dtype=object)
        for i, m in enumerate(states):
            pair = np.empty(2, dtype=object)
            pair[0] = np.asarray(m.vertices, dtype=np.float64)
            pair[1] = np.asarray(m.faces, dtype=np.int64)
            value[i] = pair
        entries[name] = value
    np.savez(path, **entries)


class ReplicaGraspSet:
    """A ReplicaGrasp-format folder: the real dataset or one built by ``flexgrasp bench
    build``. ``objects`` is a folder of object meshes named ``{obj}.ply`` / ``.obj`` /
    ``.stl`` (the GRAB meshes); without it, the GRAB meshes myosuite ships are used."""

    def __init__(self, folder: str | Path, objects: str | Path | None = None):
        self.folder = Path(folder)
        self.objects_dir = Path(objects) if objects else None
        for name in ("dset_info.npz", "receptacles.npz"):
            if not (self.folder / name).is_file():
                raise BenchmarkError(
                    f"{self.folder / name} not found: a ReplicaGrasp folder holds dset_info.npz "
                    "and receptacles.npz (build one with `flexgrasp bench build --out DIR`)"
                )
        try:
            check_npz_file(self.folder / "dset_info.npz")  # its object arrays are pickles
            with np.load(self.folder / "dset_info.npz", allow_pickle=True) as data:
                raw = {k: data[k] for k in data.files}
        except Exception as exc:  # numpy raises several types for broken archives
            raise BenchmarkError(f"{self.folder / 'dset_info.npz'}: unreadable ({exc})") from None
        manifest_path = self.folder / "manifest.json"
        self.manifest = json.loads(manifest_path.read_text()) if manifest_path.is_file() else {}
        rows = {r["key"]: r for r in self.manifest.get("instances", [])}
        self.instances: dict[str, Instance] = {}
        for key in sorted(raw):
            value = raw[key]
            try:
                t = np.asarray(value[0], dtype=np.float64).reshape(3)
                R = np.asarray(value[1], dtype=np.float64).reshape(3, 3)
                state = int(value[2])
            except (TypeError, ValueError, IndexError):
                raise BenchmarkError(
                    f"dset_info.npz: entry '{key}' is not [t (3,), R (3, 3), state]"
                ) from None
            obj, rec, orient, idx = parse_key(key)
            row = rows.get(key, {})
            self.instances[key] = Instance(
                key, obj, rec, orient, idx, t, R, state, row.get("split", "test"), row.get("height")
            )
        if not rows:  # the real dataset: a seeded validation split of VAL_SIZE instances
            keys = list(self.instances)
            rng = np.random.default_rng(0)
            for k in rng.permutation(keys)[:VAL_SIZE]:
                self.instances[str(k)].split = "val"
        self._receptacles = None
        self._order = [r["key"] for r in self.manifest.get("instances", [])] or list(self.instances)

    def keys(self, split: str | None = None) -> list[str]:
        """Instance keys of a split ("val", "test" or None for all), in the set's order (for a
        built set: validation instances round-robin over receptacles, so any prefix covers
        them evenly)."""
        if split not in (None, "val", "test"):
            raise BenchmarkError(f"split must be 'val' or 'test', got '{split}'")
        return [k for k in self._order if split is None or self.instances[k].split == split]

    def receptacle_meshes(self, name: str) -> list[trimesh.Trimesh]:
        if self._receptacles is None:
            check_npz_file(self.folder / "receptacles.npz")
            with np.load(self.folder / "receptacles.npz", allow_pickle=True) as data:
                self._receptacles = {k: data[k] for k in data.files}
        if name not in self._receptacles:
            raise BenchmarkError(f"receptacle '{name}' is not in receptacles.npz")
        return [
            trimesh.Trimesh(
                np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64), process=False
            )
            for v, f in self._receptacles[name]
        ]

    def object_mesh(self, name: str) -> trimesh.Trimesh:
        own = self.folder / "objects" / f"{name}.ply"  # objects a built set brings along
        if own.is_file():
            return trimesh.load(own, force="mesh", process=False)
        if self.objects_dir is not None:
            for suffix in (".ply", ".obj", ".stl"):
                path = self.objects_dir / f"{name}{suffix}"
                if path.is_file():
                    return trimesh.load(path, force="mesh", process=False)
            raise BenchmarkError(f"no mesh for object '{name}' in {self.objects_dir}")

        return load_object_raw(name)

    def scene(self, key: str) -> Scene:
        """The instance as a :class:`Scene`: the posed object, the receptacle in its state."""
        inst = self.instances[key]
        mesh = self.object_mesh(inst.object)
        v = np.asarray(mesh.vertices) @ inst.rotation.T + inst.translation
        obj = trimesh.Trimesh(v, np.asarray(mesh.faces), process=False)
        states = self.receptacle_meshes(inst.receptacle)
        if not 0 <= inst.state < len(states):
            raise BenchmarkError(
                f"{key}: state {inst.state} but '{inst.receptacle}' has {len(states)}"
            )
        return Scene(
            obj, [states[inst.state]], name=key, source=str(self.folder), object_name=inst.object
        )
