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
            # Java properties: ISO-8859-1 with \\uXXXX escapes
            text = z.read("PluginFurnitureCatalog.properties").decode("latin-1")
            text = re.sub(r"\\u([0-9a-fA-F]{4})", lambda m: chr(int(m.group(1), 16)), text)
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


#: furniture a person puts things on, by catalog name (kept only where supports are found)
FURNITURE_NAMES = re.compile(
    r"shel|bookcase|table|desk|counter|cabinet|sink|bedside|night|fridge|wardrobe|dresser|"
    r"chest|cupboard|sideboard|buffet|drawer|console|dressing",
    re.I,
)
#: ... and what those words also match that is not such furniture (seats are for sitting)
NOT_FURNITURE = re.compile(
    r"lamp|knife|remote|scale|tools|bat\b|tablet|football|pool|fan|toilet|air cond|freezer|"
    r"barrel|wheelbarrow|ibook|tennis|sofa|armchair",
    re.I,
)
FURNITURE_CATEGORIES = ("Kitchen", "Living room", "Bedroom", "Bathroom", "Office")


def receptacle_name(entry: CatalogEntry) -> str:
    """``sh3d_`` + the catalog id in lower case, every run of other characters one ``-``
    (benchmark keys split on ``_``: the object names have none)."""
    return "sh3d_" + re.sub(r"[^a-z0-9]+", "-", entry.id.lower()).strip("-")


def furniture_receptacles(
    library_dir: str | Path = LIBRARY_DIR, max_faces: int = 1_000_000
) -> list:
    """Every non-reserved furniture model of the libraries that :data:`FURNITURE_NAMES`
    names (in :data:`FURNITURE_CATEGORIES`) and on which :func:`find_supports` finds a
    support, as a :class:`Receptacle` in catalog-id order, with its id, name, creator and
    licence in ``source``."""
    from flexgrasp.benchmark.receptacles import Receptacle, support_slabs
    from flexgrasp.benchmark.supports import find_supports

    out = []
    for entry in sorted(read_catalog(library_dir), key=lambda e: e.id):
        if (
            entry.reserved
            or entry.category not in FURNITURE_CATEGORIES
            or not FURNITURE_NAMES.search(entry.name)
            or NOT_FURNITURE.search(entry.name)
        ):
            continue
        mesh = load_furniture(entry)
        if len(mesh.faces) > max_faces:
            continue
        supports = find_supports(mesh)
        if not supports:
            continue
        out.append(
            Receptacle(
                name=receptacle_name(entry),
                kind=entry.category.lower().replace(" ", "_"),
                states=[support_slabs(supports)],
                supports=supports,
                state_labels=["default"],
                furniture=mesh,
                source={
                    "id": entry.id,
                    "name": entry.name,
                    "creator": entry.creator,
                    "license": entry.license,
                    "library": entry.library.name,
                    "faces": len(mesh.faces),
                    "support_heights_m": [round(sp.height, 3) for sp in supports],
                },
            )
        )
    return out


#: small household objects of the libraries a hand can take (cups, glasses, bottles, boxes,
#: food, phones, toys): objects the GRAB-trained grasp prior never saw
UNSEEN_OBJECTS = (
    "Blend Swap CC-0#caffe_final",
    "Blend Swap CC-0#cosmeticsPot",
    "Blend Swap CC-0#flacon",
    "Blend Swap CC-0#iphone",
    "Blend Swap CC-0#bread",
    "Blend Swap CC-0#cupcake",
    "Blend Swap CC-0#woodToy",
    "Blend Swap CC-BY#clock",
    "Blend Swap CC-BY#lipStick",
    "Blend Swap CC-BY#mobile",
    "Blend Swap CC-BY#thermometer",
    "Blend Swap CC-BY#rubix2",
    "Blend Swap CC-BY#cocktailGlass",
    "Blend Swap CC-BY#hamburger",
    "Blend Swap CC-BY#saltShaker",
    "Blend Swap CC-BY#succulentPlant",
    "Kator Legaz#12-oz-glass",
    "Kator Legaz#red-wine-bottle-01",
    "Kator Legaz#stapler",
    "Scopia#pottery",
    "Scopia#com_bath",
    "Scopia#com_bath2_jabon_pijo",
    "Scopia#com_bath2_esponja",
    "Scopia#creamer",
    "Scopia#cup",
    "Scopia#medicoscopia_bottle",
    "Scopia#medicoscopia_bottle2",
    "Scopia#medicoscopia_box",
    "Scopia#penbox",
    "Scopia#sugar",
    "Scopia#reflex_camera",
    "Scopia#tv-remote-control",
    "Scopia#ps4-joystick",
)


def object_name(entry: CatalogEntry) -> str:
    """``sh3d-`` + the catalog id in lower case, other characters ``-`` (no ``_``: benchmark
    keys split on it)."""
    return "sh3d-" + re.sub(r"[^a-z0-9]+", "-", entry.id.lower()).strip("-")


def unseen_objects(library_dir: str | Path = LIBRARY_DIR) -> dict[str, trimesh.Trimesh]:
    """Name (:func:`object_name`) -> mesh of every :data:`UNSEEN_OBJECTS` model the libraries
    hold (metres, z up, bottom at z = 0); a reserved id is never among them."""
    by_id = {e.id: e for e in read_catalog(library_dir)}
    out = {}
    for model_id in UNSEEN_OBJECTS:
        entry = by_id.get(model_id)
        if entry is None or entry.reserved:
            continue
        out[object_name(entry)] = load_furniture(entry)
    return out


def convex_pieces(mesh: trimesh.Trimesh, max_pieces: int = 16) -> list[np.ndarray]:
    """Vertex arrays whose convex hulls approximate ``mesh`` for MuJoCo: one per connected
    part (a cup's handle, a bottle's cap), the whole mesh's hull past ``max_pieces``."""

    def solid(v: np.ndarray) -> bool:  # MuJoCo refuses a hull of (nearly) coplanar points
        spread = np.linalg.svd(v - v.mean(0), compute_uv=False) / np.sqrt(len(v))
        return len(v) >= 4 and spread[-1] > 1e-3

    parts = [p for p in mesh.split(only_watertight=False) if solid(np.asarray(p.vertices))]
    if not parts or len(parts) > max_pieces:
        return [np.asarray(mesh.vertices)]
    return [np.asarray(p.vertices) for p in parts]


__all__ = [
    "LIBRARY_DIR",
    "CatalogEntry",
    "catalog_entry",
    "convex_pieces",
    "object_name",
    "unseen_objects",
    "furniture_receptacles",
    "receptacle_name",
    "load_furniture",
    "read_catalog",
    "reserved_ids",
]
