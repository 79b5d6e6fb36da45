"""Real furniture from Sweet Home 3D's furniture libraries (Debian's ``sweethome3d-furniture``:
five zip libraries of CC-0 / CC-BY models under ``/usr/share/sweethome3d/furniture``).

Each library (``*.sh3f``) holds OBJ models and a ``PluginFurnitureCatalog.properties`` with
one entry per model (``id#N``, ``name#N``, ``category#N``, ``model#N``, ``width#N`` /
``depth#N`` / ``height#N`` in cm, ``modelRotation#N``, ``creator#N``). Models are y-up with
their front toward +z, at arbitrary scale: Sweet Home 3D rotates a model by its
``modelRotation`` and then scales each axis to the catalog's width (x), height (y) and depth
(z). :func:`load_furniture` does the same, in metres, and turns the result into this
project's frame: z up, the front toward -y (a person stands at y < 0), the footprint
centred on the origin, the bottom on the floor (z = 0).

Catalog ids listed in ``reserved_sh3d_ids.txt`` (next to this file) are kept for
independent evaluation: this module refuses to load them.
"""

from __future__ import annotations

import io
import re
import zipfile
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np
import trimesh

from flexgrasp.benchmark.replicagrasp import BenchmarkError

LIBRARY_DIR = Path("/usr/share/sweethome3d/furniture")
RESERVED_IDS_FILE = Path(__file__).with_name("reserved_sh3d_ids.txt")
INSTALL_HINT = "install Debian's furniture libraries: apt-get install sweethome3d-furniture"

# y-up, front +z (Sweet Home 3D) -> z-up, front -y: (x, y, z) -> (x, -z, y), a rotation
_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


@cache
def reserved_ids() -> frozenset[str]:
    """Catalog ids that must never be used (benchmark, training, tests)."""
    lines = RESERVED_IDS_FILE.read_text(encoding="utf-8").splitlines()
    return frozenset(s.strip() for s in lines if s.strip() and not s.startswith("#"))


@dataclass(frozen=True)
class CatalogEntry:
    """One model of a furniture library; sizes in metres (the catalog's cm / 100)."""

    id: str
    name: str
    category: str
    library: Path
    model: str  # path of the OBJ inside the library's zip
    width_m: float  # x
    depth_m: float  # front to back
    height_m: float
    model_rotation: tuple[float, ...] | None  # row-major 3x3, applied before scaling
    creator: str
    license: str

    @property
    def reserved(self) -> bool:
        return self.id in reserved_ids()


def _properties(text: str) -> tuple[dict[str, str], dict[int, dict[str, str]]]:
    header: dict[str, str] = {}
    entries: dict[int, dict[str, str]] = {}
    for line in text.splitlines():
        if not line.strip() or line.lstrip().startswith("#") or "=" not in line:
            continue
        key, value = line.split("=", 1)
        m = re.fullmatch(r"(\w+)#(\d+)", key.strip())
        if m:
            entries.setdefault(int(m.group(2)), {})[m.group(1)] = value.strip()
        else:
            header[key.strip()] = value.strip()
    return header, entries


def read_catalog(library_dir: str | Path = LIBRARY_DIR) -> list[CatalogEntry]:
    """Every model of every library in ``library_dir`` (reserved ones included, flagged by
    :attr:`CatalogEntry.reserved`), in library and catalog order."""
    folder = Path(library_dir)
    libraries = sorted(folder.glob("*.sh3f")) if folder.is_dir() else []
    if not libraries:
        raise BenchmarkError(f"no furniture libraries (*.sh3f) in {folder}; {INSTALL_HINT}")
    catalog = []
    for lib in libraries:
        with zipfile.ZipFile(lib) as z:
            text = z.read("PluginFurnitureCatalog.properties").decode("utf-8", "replace")
        header, entries = _properties(text)
        for _, e in sorted(entries.items()):
            if "model" not in e or "id" not in e:
                continue
            rotation = e.get("modelRotation")
            catalog.append(
                CatalogEntry(
                    id=e["id"],
                    name=e.get("name", e["id"]),
                    category=e.get("category", ""),
                    library=lib,
                    model=e["model"].lstrip("/"),
                    width_m=float(e["width"]) / 100,
                    depth_m=float(e["depth"]) / 100,
                    height_m=float(e["height"]) / 100,
                    model_rotation=tuple(float(x) for x in rotation.split()) if rotation else None,
                    creator=e.get("creator", ""),
                    license=header.get("license", ""),
                )
            )
    return catalog


def catalog_entry(model_id: str, library_dir: str | Path = LIBRARY_DIR) -> CatalogEntry:
    """The entry with catalog id ``model_id`` (e.g. ``"Blend Swap CC-0#bookcase"``)."""
    for entry in read_catalog(library_dir):
        if entry.id == model_id:
            return entry
    raise BenchmarkError(f"no furniture model with id '{model_id}' in {library_dir}")


def load_furniture(entry: CatalogEntry) -> trimesh.Trimesh:
    """The model as Sweet Home 3D shows it, in metres, z up, front toward -y, footprint
    centred on the origin, bottom at z = 0. Refuses reserved ids."""
    if entry.reserved:
        raise BenchmarkError(
            f"furniture model '{entry.id}' is reserved for independent evaluation "
            f"(listed in {RESERVED_IDS_FILE.name}); pick another model"
        )
    with zipfile.ZipFile(entry.library) as z:
        data = z.read(entry.model)
    mesh = trimesh.load(
        io.BytesIO(data), file_type="obj", force="mesh", skip_materials=True, process=False
    )
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise BenchmarkError(f"furniture model '{entry.id}' ({entry.model}) has no triangles")
    v = np.asarray(mesh.vertices, dtype=np.float64)
    if entry.model_rotation is not None:
        v = v @ np.asarray(entry.model_rotation, dtype=np.float64).reshape(3, 3).T
    lo, hi = v.min(0), v.max(0)
    size = np.maximum(hi - lo, 1e-9)
    target = np.array([entry.width_m, entry.height_m, entry.depth_m])
    v = (v - (lo + hi) / 2) * (target / size)  # centred, scaled per axis (y-up frame)
    v = v @ _TO_Z_UP.T
    v[:, 2] -= v[:, 2].min()
    return trimesh.Trimesh(v, np.asarray(mesh.faces), process=False)


def support_heights(
    mesh: trimesh.Trimesh,
    xy: np.ndarray,
    clearance_m: float = 0.12,
    up_cos: float = 0.9,
) -> list[list[float]]:
    """Heights (m) of the upward surfaces under each vertical line ``xy`` (N, 2) that have at
    least ``clearance_m`` of free space above them: every crossing of the line with the mesh,
    top to bottom, is kept where its face points up (normal z >= ``up_cos``) and the next
    crossing above it is ``clearance_m`` or more higher (the undersides of boards and the
    floors of closed compartments are not supports an object can be put on from outside:
    a closed compartment still counts here, its walls are checked elsewhere)."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    tri = np.asarray(mesh.triangles)  # (F, 3, 3)
    normals = np.asarray(mesh.face_normals)
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    # a vertical line crosses a triangle where (x, y) lies in its projection on the floor
    e1, e2 = b[:, :2] - a[:, :2], c[:, :2] - a[:, :2]
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    flat = np.abs(det) > 1e-12  # triangles seen edge-on from above are never crossed
    out: list[list[float]] = []
    for p in xy:
        d = p - a[:, :2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = (d[:, 0] * e2[:, 1] - d[:, 1] * e2[:, 0]) / det
            v = (e1[:, 0] * d[:, 1] - e1[:, 1] * d[:, 0]) / det
            hit = flat & (u >= 0) & (v >= 0) & (u + v <= 1)
        z = a[hit, 2] + u[hit] * (b[hit, 2] - a[hit, 2]) + v[hit] * (c[hit, 2] - a[hit, 2])
        up = np.abs(normals[hit, 2]) >= up_cos  # facing up (or a model with flipped faces)
        up &= normals[hit, 2] > 0
        order = np.argsort(-z)  # top to bottom
        heights, above = [], np.inf
        for i in order:
            if above - z[i] < 1e-4:  # the same crossing through coincident faces
                continue
            if up[i] and above - z[i] >= clearance_m:
                heights.append(float(z[i]))
            above = z[i]
        out.append(heights)
    return out


__all__ = [
    "LIBRARY_DIR",
    "CatalogEntry",
    "catalog_entry",
    "load_furniture",
    "read_catalog",
    "reserved_ids",
    "support_heights",
]
