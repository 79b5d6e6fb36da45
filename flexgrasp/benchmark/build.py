"""`flexgrasp bench build`: the ReplicaGrasp-structured benchmark this project builds.

Every GRAB object (myosuite 2.12.2) is dropped by MuJoCo on every receptacle of
:mod:`flexgrasp.benchmark.receptacles`, upright (``up``) and in any orientation (``all``,
fallen), in a seeded state of the receptacle's articulation; instances that do not come to
rest on the support within 6 attempts are left out; so are those of an object held with both
hands (the large set) without room for a hand beside its left and right sides
(:data:`flexgrasp.scene.TWO_HAND_ROOM_M`). Each instance has its own seed (from
the build seed and its names), so the set does not depend on the order or the number of
workers. Written in the ReplicaGrasp format plus ``manifest.json``, with a validation split
of 500 instances ordered round-robin over the receptacles.
"""

from __future__ import annotations

import json
import multiprocessing
import time
import zlib
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import trimesh

from flexgrasp.benchmark.placement import place_object
from flexgrasp.benchmark.receptacles import Receptacle, all_receptacles
from flexgrasp.benchmark.replicagrasp import (
    VAL_SIZE,
    BenchmarkError,
    Instance,
    write_dset_info,
    write_receptacles,
)
from flexgrasp.data.objects import GRAB_OBJECTS, contact_pieces, load_object_raw
from flexgrasp.scene import TWO_HAND_ROOM_M, object_needs_two_hands

ORIENTATIONS = ("up", "all")


def _instance_seed(seed: int, obj: str, receptacle: str, orientation: str) -> np.random.Generator:
    names = zlib.crc32(f"{obj}|{receptacle}|{orientation}".encode())
    return np.random.default_rng(np.random.SeedSequence([seed, names]))


#: the receptacles and the objects not from GRAB of the build under way, by name (set in
#: each worker process)
_RECEPTACLES: dict[str, Receptacle] = {}
_OBJECTS: dict[str, trimesh.Trimesh] = {}


def _use_receptacles(receptacles: list[Receptacle], objects: dict | None = None) -> None:
    _RECEPTACLES.clear()
    _RECEPTACLES.update({r.name: r for r in receptacles})
    _OBJECTS.clear()
    _OBJECTS.update(objects or {})


def _object(name: str) -> tuple[trimesh.Trimesh, list[np.ndarray]]:
    """An object's mesh in its own frame and its convex pieces (MuJoCo's collision shapes)."""
    if name in _OBJECTS:
        from flexgrasp.benchmark.sh3d import convex_pieces

        mesh = _OBJECTS[name]
        return mesh, convex_pieces(mesh)
    mesh = load_object_raw(name)
    return mesh, [np.asarray(p.vertices) for p in contact_pieces(name, centered=False)]


def _place_one(args: tuple[int, str, str, str]) -> dict | None:
    seed, obj, rec_name, orientation = args

    rec = _RECEPTACLES[rec_name]
    mesh, pieces = _object(obj)
    rng = _instance_seed(seed, obj, rec_name, orientation)
    v = np.asarray(mesh.vertices)
    # a box or basin is held by both hands: it needs room beside both sides
    room = TWO_HAND_ROOM_M if object_needs_two_hands(v) else None
    placed = place_object(v, pieces, rec, orientation, rng, hand_room_m=room)
    if placed is None:
        return None
    centre = (np.asarray(mesh.vertices) @ placed.rotation.T + placed.translation).mean(0)
    return {
        "key": f"{obj}_{rec_name}_{orientation}_0",
        "object": obj,
        "receptacle": rec_name,
        "orientation": orientation,
        "index": 0,
        "state": placed.state,
        "state_label": rec.state_labels[placed.state],
        "support": placed.support,
        "support_height": round(rec.supports[placed.support].height, 4),
        "translation": placed.translation.tolist(),
        "rotation": placed.rotation.tolist(),
        "height": float(centre[2]),
        "attempts": placed.attempts,
    }


FURNITURE = ("boxes", "sh3d", "all", "none")


def furniture_set(furniture: str, rooms: int = 0, seed: int = 0) -> list[Receptacle]:
    """The receptacles of ``furniture``: ``boxes`` (the 29 built from boxes), ``sh3d`` (the
    real furniture models of Debian's sweethome3d-furniture with supports found on them),
    ``all`` (both) or ``none``; then ``rooms`` whole rooms of real furniture
    (:mod:`flexgrasp.benchmark.rooms`, drawn from ``seed``)."""
    if furniture not in FURNITURE:
        raise BenchmarkError(f"furniture must be one of {list(FURNITURE)}, got '{furniture}'")
    if furniture == "none" and rooms < 1:
        raise BenchmarkError("furniture 'none' builds rooms only: give --rooms N (N >= 1)")
    out = all_receptacles() if furniture in ("boxes", "all") else []
    if furniture in ("sh3d", "all"):
        from flexgrasp.benchmark.sh3d import furniture_receptacles

        out += furniture_receptacles()
    if rooms > 0:
        from flexgrasp.benchmark.rooms import room_receptacles

        out += room_receptacles(rooms, seed)
    return out


def build_benchmark(
    out: str | Path,
    seed: int = 0,
    objects: list[str] | None = None,
    receptacles: list[str] | None = None,
    workers: int = 2,
    progress: Callable[[int, int], None] | None = None,
    furniture: str = "boxes",
    rooms: int = 0,
    object_set: str = "grab",
) -> dict:
    """Build the set into ``out``; returns the manifest. objects / receptacles: subsets by
    name (default: all 52 GRAB objects, every receptacle of ``furniture``)."""
    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    all_recs = furniture_set(furniture, rooms, seed)
    reserved = _reserved_used(all_recs)
    if reserved:
        raise BenchmarkError(f"reserved furniture ids in the build: {reserved}")
    extra = _object_set(object_set)
    _use_receptacles(all_recs, extra)
    names = [r.name for r in all_recs]
    alone = object_set in ("sh3d", "large")
    known_objects = ([] if alone else list(GRAB_OBJECTS)) + list(extra)
    objects = list(objects or known_objects)
    receptacles = list(receptacles or names)
    unknown = [o for o in objects if o not in known_objects] + [
        r for r in receptacles if r not in names
    ]
    if unknown:
        raise BenchmarkError(
            f"unknown objects or receptacles: {unknown}; objects ({object_set}): "
            f"{known_objects}; "
            f"receptacles ({furniture}): {names}"
        )
    joined = [o for o in objects if "_" in o]
    if joined:  # an instance's key joins object, receptacle and orientation with "_"
        raise BenchmarkError(f"object names may not contain '_': {joined}")
    jobs = [(seed, o, r, ori) for r in receptacles for o in objects for ori in ORIENTATIONS]
    rows: list[dict] = []
    done = 0
    if workers > 1:
        # spawned, not forked: finding the supports started Warp's and torch's threads here,
        # and a forked child can inherit a lock one of them held (it then hangs)
        with ProcessPoolExecutor(
            workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_use_receptacles,
            initargs=(all_recs, extra),
        ) as pool:
            for row in pool.map(_place_one, jobs, chunksize=4):
                done += 1
                rows.append(row)
                if progress:
                    progress(done, len(jobs))
    else:
        for job in jobs:
            rows.append(_place_one(job))
            done += 1
            if progress:
                progress(done, len(jobs))
    kept = [r for r in rows if r is not None]
    # validation split: seeded shuffle, then round-robin over receptacles
    rng = np.random.default_rng(seed)
    by_rec: dict[str, list[dict]] = {}
    for i in rng.permutation(len(kept)):
        by_rec.setdefault(kept[i]["receptacle"], []).append(kept[i])
    order: list[dict] = []
    while any(by_rec.values()):
        for rec in sorted(by_rec):
            if by_rec[rec]:
                order.append(by_rec[rec].pop())
    for i, row in enumerate(order):
        row["split"] = "val" if i < VAL_SIZE else "test"
    instances = [
        Instance(
            r["key"],
            r["object"],
            r["receptacle"],
            r["orientation"],
            0,
            np.array(r["translation"]),
            np.array(r["rotation"]),
            r["state"],
        )
        for r in order
    ]
    write_dset_info(out / "dset_info.npz", instances)
    used = {r["object"] for r in order}
    if any(o in extra for o in used):  # the objects not from GRAB travel with the set
        (out / "objects").mkdir(exist_ok=True)
        for name in sorted(used & set(extra)):
            extra[name].export(out / "objects" / f"{name}.ply")
    rec_map = {r.name: r for r in all_recs if r.name in receptacles}
    meshes = {n: [r.mesh(s) for s in range(len(r.states))] for n, r in rec_map.items()}
    write_receptacles(out / "receptacles.npz", meshes)
    heights = [r["height"] for r in order]
    manifest = {
        "format": "ReplicaGrasp (dset_info.npz, receptacles.npz) + manifest",
        "seed": seed,
        "objects": objects,
        "receptacles": receptacles,
        "orientations": list(ORIENTATIONS),
        "attempted": len(jobs),
        "kept": len(order),
        "val": min(VAL_SIZE, len(order)),
        "test": max(len(order) - VAL_SIZE, 0),
        "height_m": {
            "min": min(heights, default=0),
            "max": max(heights, default=0),
            "mean": float(np.mean(heights)) if heights else 0,
        },
        "seconds": round(time.perf_counter() - t0, 1),
        "furniture": furniture,
        "rooms": rooms,
        "object_set": object_set,
        "furniture_models": {n: r.source for n, r in rec_map.items() if r.source},
        "reserved_ids_used": len(_reserved_used(list(rec_map.values()))),
        "receptacle_states": {n: r.state_labels for n, r in rec_map.items()},
        "instances": order,
    }
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return manifest


OBJECT_SETS = ("grab", "sh3d", "all", "large")


def _object_set(object_set: str) -> dict[str, trimesh.Trimesh]:
    """The objects besides GRAB's of ``object_set``: none (``grab``), the unseen
    household objects of the furniture libraries (``sh3d``, ``all``), or the boxes and basin
    of two-handed grasps (``large``, alone)."""
    if object_set not in OBJECT_SETS:
        raise BenchmarkError(f"objects must be one of {list(OBJECT_SETS)}, got '{object_set}'")
    if object_set == "grab":
        return {}
    if object_set == "large":  # two-handed objects (search.hand=both)
        from flexgrasp.benchmark.large import large_objects

        return large_objects()
    from flexgrasp.benchmark.sh3d import unseen_objects

    return unseen_objects()


def build_summary(manifest: dict) -> dict:
    """The one-line account of a build: instances written, placements that came to rest,
    furniture models (receptacles), objects, reserved ids used (always 0), seconds."""
    return {
        "instances": manifest["kept"],
        "placements_at_rest": manifest["kept"],
        "attempted": manifest["attempted"],
        "furniture_models": len(manifest["receptacles"]),
        "objects": len(manifest["objects"]),
        "reserved_ids_used": manifest["reserved_ids_used"],
        "seconds": manifest["seconds"],
    }


def _reserved_used(receptacles: list[Receptacle]) -> list[str]:
    from flexgrasp.benchmark.sh3d import reserved_ids

    reserved = reserved_ids()
    used = [i for r in receptacles for i in [r.source.get("id"), *r.source.get("pieces", [])]]
    return [i for i in used if i in reserved]
