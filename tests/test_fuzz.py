"""Hostile and broken input, generated from a seed: every malformed scene, mesh, configuration
and override ends in one of the project's own errors (or loads into something usable), never
in another exception, a hang, code run from the file, or a NaN that gets through.

The cases are made by mutating valid scenes and configurations: values replaced by hostile
ones (NaN, inf, 1e308, 400-digit integers, strings, nested lists, YAML aliases), keys
misspelled, removed or added, meshes swapped for crafted files, whole files replaced by bytes
that are not YAML or not UTF-8.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import warnings

import numpy as np
import pytest
import trimesh
import yaml

from flexgrasp.config import BOUNDS, CHOICES, SECTIONS, Config
from flexgrasp.errors import FlexgraspError
from flexgrasp.geometry.mesh_io import load_mesh, orient_outward, oriented_extents
from flexgrasp.scene import check_object, load_scene, scene_from_dict

SEED = 20261216
HOSTILE = [
    None,
    True,
    0,
    -1,
    1e-9,
    1e308,
    -1e308,
    float("nan"),
    float("inf"),
    10**400,
    "abc",
    "",
    "4e-6",
    "x" * 5000,
    [],
    [1],
    [1, 2],
    [1, 2, 3, 4],
    ["a", "b", "c"],
    [[1, 2, 3]] * 3,
    [float("nan")] * 3,
    [1e300] * 3,
    [0, 0, 0],
    [-0.1, 0.2, 0.3],
    [True, False, True],
    [None, 1, 2],
    {"a": 1},
    {"x": [1, 2, 3]},
    [[1, 0, 0], [0, 1, 0], [0, 0, -1]],  # a mirror
    [[1, 0, 0], [0, 1, 0], [0, 0, float("nan")]],
    [["1", 0, 0], [0, 1, 0], [0, 0, 1]],
    [10**400, 0, 0],
]
RAW_FILES = [
    b"",
    b"object: [unclosed\n",
    b"\xff\xfe\x00garbage\x80\x81",
    b"[" * 5000 + b"]" * 5000,
    b"{a: " * 3000 + b"1" + b"}" * 3000,
    b"object: !!python/object/apply:os.system ['touch pwned']\n",
    b"!!python/object/new:pathlib.Path ['pwned']\n",
    b"object: {box: [0.1, 0.1, 0.1], position: " + b"9" * 5000 + b"}\n",
    b"- 1\n- 2\n",
    b"42\n",
    b"object: {grab: mug, position: &p [0, 0, 1]}\nobstacles: [*p, *p]\n",
    b"a: &a [1, 1, 1]\nb: &b [*a, *a, *a, *a, *a, *a, *a, *a, *a]\n"
    b"c: &c [*b, *b, *b, *b, *b, *b, *b, *b, *b]\nd: &d [*c, *c, *c, *c, *c, *c, *c, *c, *c]\n"
    b"e: &e [*d, *d, *d, *d, *d, *d, *d, *d, *d]\nf: &f [*e, *e, *e, *e, *e, *e, *e, *e, *e]\n",
    b"object:\n  box: &e [[[[[[1]]]]]]\n  position: *e\n",
    b"units: [m]\nobject: {grab: mug, position: [0, 0, 1]}\n",
    b"units: mm\nobject: {box: [50, 50, 100], position: [0, 0, 1000]}\n",
    b"object: {grab: mug, position: [0, 0, 1], rotation_deg: [1e308, 0, 0]}\n",
    b"object: {mesh: ~nosuchuser/x.ply, position: [0, 0, 1]}\n",
    b"object: {mesh: " + b"a" * 300 + b".ply, position: [0, 0, 1]}\n",
    b"object: {mesh: /dev/null, position: [0, 0, 1]}\n",
    b"object: {mesh: /etc/passwd.ply, position: [0, 0, 1]}\n",
    b"object: {grab: mugg, position: [0, 0, 1]}\n",
    b"object: {grab: mug, position: [0, 0, 1]}\nobstacles: {box: [1, 1, 1]}\n",
    b"name: 2001-12-14\nobject: {grab: mug, position: [0, 0, 1]}\n",
    b"object: {grab: !!binary aGVsbG8=, position: [0, 0, 1]}\n",
]


def _crafted_meshes(folder) -> list[str]:
    """Mesh files that are broken in one way each; their names, relative to ``folder``."""
    box = trimesh.creation.box(extents=[0.4, 0.4, 0.4])
    inside_out = box.copy()
    inside_out.faces = inside_out.faces[:, ::-1]
    inside_out.export(folder / "inside_out.ply")
    trimesh.creation.box(extents=[5e6, 1, 1]).export(folder / "huge.obj")
    trimesh.creation.box(extents=[1e-6, 1e-6, 1e-6]).export(folder / "tiny.obj")
    box.export(folder / "good.stl")
    files = {
        "empty.obj": b"",
        "garbage.ply": bytes(np.random.default_rng(0).integers(0, 256, 4000, dtype=np.uint8)),
        "nan.obj": b"v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
        "inf.obj": b"v 1e400 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
        "out_of_range.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99\n",
        "points.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\n",
        "collinear.obj": b"v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n",
        "lying_header.ply": b"ply\nformat ascii 1.0\nelement vertex 1000000\n"
        b"property float x\nend_header\n1 2 3\n",
        "junk.glb": b"glTF" + bytes(200),
        "text.stl": b"solid x\nfacet normal nan nan nan\nouter loop\nvertex 0 0 0\n",
        "mesh.fbx": b"Kaydara FBX Binary",
    }
    for name, data in files.items():
        (folder / name).write_bytes(data)
    (folder / "folder.ply").mkdir()
    return [*files, "folder.ply", "inside_out.ply", "huge.obj", "tiny.obj", "good.stl", "none.obj"]


BASE_SCENE = {
    "name": "fuzz",
    "units": "m",
    "object": {"grab": "mug", "position": [0.0, -0.1, 0.9], "rotation_deg": [0, 0, 30]},
    "obstacles": [
        {"box": [0.8, 0.4, 0.02], "position": [0.0, 0.0, 0.85]},
        {"mesh": "good.stl", "position": [1.0, 1.0, 0.2]},
    ],
}


def _paths(doc, prefix=()):
    """Every (path, value) in a nested scene document."""
    yield prefix, doc
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _paths(v, (*prefix, i))


def _set(doc, path, value):
    if not path:
        return value
    node = doc
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value
    return doc


def mutated_scene(rng: np.random.Generator, meshes: list[str]):
    """A scene document with one to three hostile changes."""
    doc = copy.deepcopy(BASE_SCENE)
    for _ in range(rng.integers(1, 4)):
        paths = [p for p, _ in _paths(doc)]
        path = paths[rng.integers(len(paths))]
        kind = rng.integers(6)
        parent_ok = path and isinstance(path[-1], str)
        if kind == 0 or not parent_ok:
            doc = _set(doc, path, copy.deepcopy(HOSTILE[rng.integers(len(HOSTILE))]))
        elif kind == 1:  # a misspelled key
            node = doc
            for p in path[:-1]:
                node = node[p]
            key = path[-1]
            node[key[:-1] + key[-1] * 2 if len(key) > 2 else key + "x"] = node.pop(key)
        elif kind == 2:  # a missing key
            node = doc
            for p in path[:-1]:
                node = node[p]
            node.pop(path[-1])
        elif kind == 3:  # an entry's mesh swapped for a crafted file
            entry = doc["object"] if rng.random() < 0.5 else None
            if entry is None and isinstance(doc.get("obstacles"), list) and doc["obstacles"]:
                entry = doc["obstacles"][0]
            if isinstance(entry, dict):
                for k in ("mesh", "grab", "box"):
                    entry.pop(k, None)
                entry["mesh"] = meshes[rng.integers(len(meshes))]
        elif kind == 4:  # units
            doc["units"] = ["m", "cm", "mm", "km", "M", 1, None][rng.integers(7)]
        else:  # an extra key
            node = doc
            for p in path[:-1]:
                node = node[p]
            node["extra"] = 1
        if not isinstance(doc, dict):
            break
    return doc


def _usable(scene) -> None:
    """What loaded must be usable: finite meshes in metres, and a check that answers."""
    for mesh in [scene.object_mesh, *scene.obstacles]:
        v = np.asarray(mesh.vertices)
        assert len(mesh.faces) > 0 and np.isfinite(v).all() and np.abs(v).max() <= 1000
    reason = check_object(scene)
    assert reason is None or isinstance(reason, str)


def test_fuzzed_scenes_fail_only_with_our_errors(tmp_path):
    meshes = _crafted_meshes(tmp_path)
    rng = np.random.default_rng(SEED)
    unexpected, outcomes = [], {"loaded": 0, "refused": 0}
    cases = [("dict", mutated_scene(rng, meshes)) for _ in range(220)]
    cases += [("file", raw) for raw in RAW_FILES]
    cases += [("file", yaml.safe_dump(mutated_scene(rng, meshes)).encode()) for _ in range(40)]
    for i, (kind, case) in enumerate(cases):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                if kind == "dict":
                    scene = scene_from_dict(case, base=tmp_path, source=f"case {i}")
                else:
                    path = tmp_path / f"case_{i}.yaml"
                    path.write_bytes(case)
                    scene = load_scene(path)
            _usable(scene)
            outcomes["loaded"] += 1
        except FlexgraspError as exc:
            assert str(exc) and len(str(exc)) < 2000, f"case {i}: an unreadable message"
            outcomes["refused"] += 1
        except Exception as exc:  # noqa: BLE001 - the finding this test exists for
            unexpected.append(f"case {i} ({kind}): {type(exc).__name__}: {exc}"[:300])
    assert not unexpected, "\n".join(unexpected[:10])
    assert len(cases) >= 280 and outcomes["loaded"] > 10 and outcomes["refused"] > 150
    assert not (tmp_path / "pwned").exists()


def _numeric_keys() -> list[str]:
    return [
        f"{section}.{f.name}"
        for section, cls in SECTIONS.items()
        for f in dataclasses.fields(cls)
        if f"{section}.{f.name}" not in CHOICES
    ]


def test_every_numeric_setting_has_a_range():
    for section, cls in SECTIONS.items():
        for f in dataclasses.fields(cls):
            value = getattr(Config(), section).__dict__[f.name]
            if isinstance(value, (int, float, list, dict)) and not isinstance(value, bool):
                assert f"{section}.{f.name}" in BOUNDS, f"{section}.{f.name} has no range"
    Config().check()
    Config().with_preset("fast").check()


RAW_OVERRIDES = [
    "",
    "abc",
    "1e400",
    ".nan",
    "-.inf",
    "-5",
    "3.5",
    "0",
    "9" * 400,
    "9" * 5000,
    "[",
    "{a: 1}",
    "[1, 2.5]",
    "!!python/object/apply:os.system ['touch pwned']",
    "null",
    "true",
    "4e-6",
    "1e-3",
    "cuda:99",
    "cpu",
    "'300'",
    "[100, 50]",
]


def _in_range(cfg: Config) -> None:
    """An accepted configuration holds only finite numbers inside their ranges."""
    for dotted, bounds in BOUNDS.items():
        section, key = dotted.split(".")
        value = getattr(getattr(cfg, section), key)
        if isinstance(value, dict):
            items = list(value.values())
        else:
            items = value if isinstance(value, list) else [value]
        for x in items:
            if x is None:
                continue
            assert math.isfinite(x) and x in bounds, f"{dotted} = {x!r} was accepted"


def test_fuzzed_settings_fail_only_with_config_errors(tmp_path):
    from flexgrasp.errors import ConfigError

    rng = np.random.default_rng(SEED + 1)
    keys = _numeric_keys() + list(CHOICES) + ["search.itres", "serch.iters", "search", "a.b.c"]
    unexpected, accepted = [], 0
    cases = []
    for _ in range(160):
        key = keys[rng.integers(len(keys))]
        if rng.random() < 0.5:
            cases.append(("override", f"{key}={RAW_OVERRIDES[rng.integers(len(RAW_OVERRIDES))]}"))
        else:
            section, _, name = key.partition(".")
            value = copy.deepcopy(HOSTILE[rng.integers(len(HOSTILE))])
            cases.append(("dict", {section: {name: value}} if name else {section: value}))
    cases += [("file", raw) for raw in RAW_FILES[:12]]
    for i, (kind, case) in enumerate(cases):
        try:
            if kind == "override":
                cfg = Config().with_overrides([case])
            elif kind == "dict":
                cfg = Config.from_dict(case, source=f"case {i}")
            else:
                path = tmp_path / f"config_{i}.yaml"
                path.write_bytes(case)
                cfg = Config.from_yaml(path)
            cfg.check()
            _in_range(cfg)
            accepted += 1
        except ConfigError as exc:
            assert str(exc), f"case {i}: an empty message"
        except Exception as exc:  # noqa: BLE001
            unexpected.append(f"case {i} ({kind}: {str(case)[:80]}): {type(exc).__name__}: {exc}")
    assert not unexpected, "\n".join(unexpected[:10])
    assert len(cases) >= 170 and accepted > 5
    assert not (tmp_path / "pwned").exists()


def test_help_example_and_integral_floats_are_accepted():
    cfg = Config().with_overrides(["eval.sigma=4e-6", "search.iters=300.0", "search.lr_z=1e-3"])
    assert cfg.eval.sigma == 4e-6 and cfg.search.iters == 300 and isinstance(cfg.search.iters, int)


@pytest.mark.parametrize(
    "override, message",
    [
        ("search.iters=3.5", "integer"),
        ("search.prune_iters=5", "list of integers"),
        ("geometry.sdf_voxel_m=0", r"\[0.0005, 0.2\]"),
        ("search.lr_drop_factor=0", r"\(0, "),
        ("search.cmaes_population=0", r"\[2, "),
        ("models.device=5", "cpu, cuda or cuda:N"),
        ("models.phenotype={heigth: 0.3}", "did you mean 'height'"),
        ("search.itres=3", "did you mean 'iters'"),
        ("search.max_hand_residual_mm=-1", "number in"),
        ("geometry.obstacle_margin_m=-1", "number in"),
        ("search.w_obstacle=-5", "number in"),
    ],
)
def test_bad_settings_say_what_the_setting_takes(override, message):
    from flexgrasp.errors import ConfigError

    with pytest.raises(ConfigError, match=message):
        Config().with_overrides([override])


def test_inside_out_parts_are_flipped(tmp_path):
    box = trimesh.creation.box(extents=[0.5, 0.5, 0.5])
    panel = trimesh.creation.box(extents=[0.5, 0.5, 0.01]).apply_translation([0, 0, 1])
    flipped = box.copy()
    flipped.faces = flipped.faces[:, ::-1]
    mesh = trimesh.util.concatenate([flipped, panel])
    faces, n_flipped, parts, watertight = orient_outward(
        np.asarray(mesh.vertices), np.asarray(mesh.faces)
    )
    assert (n_flipped, parts, watertight) == (1, 2, True)
    assert trimesh.Trimesh(mesh.vertices, faces).volume > 0
    # an open box (no lid) turned inside out is flipped too; a lone open panel is left alone
    lidless = trimesh.Trimesh(box.vertices, box.faces[np.abs(box.face_normals[:, 2]) < 0.5])
    lidless.faces = lidless.faces[:, ::-1]
    assert orient_outward(np.asarray(lidless.vertices), np.asarray(lidless.faces))[1] == 1
    quad = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]])
    assert orient_outward(np.asarray(quad.vertices), np.asarray(quad.faces))[1] == 0
    # through the loader: the inside of the file's inside-out box counts as inside
    flipped.export(tmp_path / "inside_out.ply")
    with pytest.warns(UserWarning, match="inside out"):
        loaded = load_mesh(tmp_path / "inside_out.ply")
    from flexgrasp.geometry.sdf import ExactSDF

    centre = np.zeros((1, 3))
    assert ExactSDF([loaded], margin_m=0.0).value_and_grad(centre)[0][0] < -0.2


def test_oriented_extents_hold_the_mesh():
    rng = np.random.default_rng(3)
    R = trimesh.transformations.random_rotation_matrix(rng.random(3))
    box = trimesh.creation.box(extents=[0.05, 0.12, 0.3]).apply_transform(R)
    np.testing.assert_allclose(oriented_extents(box.vertices), [0.05, 0.12, 0.3], atol=1e-6)
    cloud = rng.normal(size=(50_000, 3)) * [0.02, 0.05, 0.1]
    ext = oriented_extents(cloud, max_points=2000)
    assert (ext >= np.sort(np.ptp(cloud, 0)) * 0.5).all()  # a box that holds every point
    flat = np.c_[rng.random((100, 2)), np.zeros(100)]
    assert oriented_extents(flat)[0] < 1e-9


def _cli(*args: str):
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "flexgrasp.cli", *args]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    return done.returncode, " ".join((done.stdout + done.stderr).split())  # rich wraps lines


def test_cli_exit_codes_for_bad_and_infeasible_input(tmp_path):
    """1 for a scene no one can solve (its result folder written, no model loaded), 2 for
    input to fix, each with one readable line and no traceback."""
    high = tmp_path / "high.yaml"
    high.write_text("object: {grab: mug, position: [0, 0, 3.0]}\n")
    code, out = _cli("grasp", str(high), "--out", str(tmp_path / "o"))
    assert code == 1 and "out of reach" in out
    assert "out of reach" in (tmp_path / "o" / "result.json").read_text()
    nan = tmp_path / "nan.yaml"
    nan.write_text("object: {grab: mug, position: [.nan, 0, 1]}\n")
    bad_config = tmp_path / "bad.yaml"
    bad_config.write_bytes(b"search:\n  iters: \xff\xfe\n")
    for args, message in [
        (("grasp", str(nan), "--out", str(tmp_path / "n")), "must be finite"),
        (("info", "--set", "search.iters=3.5"), "must be an integer"),
        (("info", "--config", str(bad_config)), "not UTF-8"),
        (("info", "--set", "search.iters=!!python/object/apply:os.getcwd []"), "not valid YAML"),
    ]:
        code, out = _cli(*args)
        assert code == 2 and message in out and "Traceback" not in out, (args, out)


def test_scenes_built_in_python_are_checked_before_the_search():
    from flexgrasp.scene import Scene, SceneError, validate_scene
    from flexgrasp.search import grasp

    obj = trimesh.creation.box(extents=[0.06, 0.06, 0.1]).apply_translation([0, 0, 1])
    shelf = trimesh.creation.box(extents=[0.8, 0.4, 0.02]).apply_translation([0, 0, 0.94])
    validate_scene(Scene(obj, [shelf]))
    v = np.asarray(shelf.vertices).copy()
    v[0, 0] = np.nan
    for bad, message in [
        (trimesh.Trimesh(v, shelf.faces, process=False), "non-finite"),
        (shelf.copy().apply_translation([1e5, 0, 0]), "from the origin"),
        (trimesh.Trimesh(shelf.vertices, np.asarray(shelf.faces) + 100, process=False), "indexing"),
    ]:
        with pytest.raises(SceneError, match=message):
            grasp(Scene(obj, [bad]))  # before any model loads
