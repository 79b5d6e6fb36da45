"""`flexgrasp eval bench DIR`: a search method over the instances of a ReplicaGrasp-format
benchmark, with the paper's metrics, tables, plots and the sigma sensitivity.

Output folder (one per run; runs of several methods/ablations can share a parent folder,
whose tables list them all): ``rows/<key>.json`` (one per instance, written atomically; a
rerun skips the instances already there), ``rows/<key>.npz`` (a fixed random subset of
1,000 body vertices of each kept sample, for Div_all), ``rows.jsonl``, ``metrics.json``,
``table.md`` / ``table.csv``, ``by_height.png`` and ``sigma.png``.

Aggregation: object contact, obstacle penetration, ground distance and the hand residual are
means over all kept samples of all instances; object penetration over the samples with
non-zero contact (the paper's rule); Div_samp the mean over instances of their sample
diversity; Div_all the mean pairwise distance between all samples of all instances (on the
vertex subset: an unbiased estimate of the all-vertex mean). ``infeasible`` counts the
instances marked infeasible; those rejected before any search have no samples and are not
in the means, those whose hands stayed apart are (their samples exist).
"""

from __future__ import annotations

import functools
import json
import math
import os
import time
import zlib
from collections.abc import Callable
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from flexgrasp.benchmark.replicagrasp import BenchmarkError, ReplicaGraspSet
from flexgrasp.config import Config
from flexgrasp.geometry.sdf import ExactSDF
from flexgrasp.metrics import (
    aggregate,
    contact_penetration_from_sd,
    hand_choice,
    human_to_obstacle_sd,
    object_to_human_sd,
    two_hand_metrics,
)
from flexgrasp.models import load_body_model
from flexgrasp.pool import WorkerPool
from flexgrasp.posture import POSTURE_METRIC_KEYS, aggregate_posture
from flexgrasp.search import Models, grasp
from flexgrasp.viz.preview import scene_items, view_azimuth
from flexgrasp.viz.render import MeshItem, contact_sheet

SIGMAS_MM = (0.5, 1.0, 2.0, 5.0)
DIV_VERTICES = 1000
#: the paper's ReplicaGrasp rows (Table 1, Table 3 ablations, supplement search methods)
PAPER_FLEX = {
    "obj_contact_pct": 2.20,
    "obj_penet_pct": 2.49,
    "obst_penet_pct": 0.53,
    "div_samp_cm": 10.37,
    "div_all_cm": 69.78,
    "ground_cm": 0.00,
}
COLUMNS = [
    ("obj_contact_pct", "Obj Cont (%) ↑"),
    ("obj_penet_pct", "Obj Penet (%) ↓"),
    ("obst_penet_pct", "Obst Penet (%) ↓"),
    ("div_samp_cm", "Div_samp (cm) ↑"),
    ("div_all_cm", "Div_all (cm) ↑"),
    ("ground_cm", "Ground (cm) ↓"),
    ("hand_match_mm", "Hands (mm) ↓"),
    ("plausible_pct", "Plausible (%) ↑"),
    ("top1_plausible_pct", "Best plausible (%) ↑"),
    ("balanced_pct", "Balanced (%) ↑"),
    ("free_arm_raised_pct", "Free arm up (%) ↓"),
    ("needless_toes_pct", "Needless toes (%) ↓"),
    ("needless_crouch_pct", "Needless crouch (%) ↓"),
    ("free_arm_out_pct", "Free arm out (%) ↓"),
    ("free_arm_lifted_pct", "Free hand held up (%) ↓"),
    ("wide_stance_pct", "Wide stance (%) ↓"),
    ("reba_mean", "REBA ↓"),
    ("seconds_per_instance", "s / instance"),
    ("instances", "instances"),
]


def run_label(cfg: Config) -> str:
    """The method (and ablation), with the candidates and iterations where they are not the
    paper's (``--preset fast``: "flex N=128 it=250")."""
    s = cfg.search
    label = s.method if s.ablation == "none" else f"{s.method}-{s.ablation}"
    if s.method == "flex" and (s.latents, s.iters) != (500, 500):
        label += f" N={s.latents} it={s.iters}"
    label += {"left": " left hand", "auto": " auto hand", "both": " both hands"}.get(s.hand, "")
    return label


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def evaluate_instance(bench, key: str, cfg: Config, models, div_ids: np.ndarray):
    """One instance: search, metrics (also at every sigma of SIGMAS_MM); returns the row,
    the Div_all vertex subset (K, DIV_VERTICES, 3) and the vertices (V, 3) of the best and a
    random kept sample (with its rank) for the contact sheets, or None without samples."""
    inst = bench.instances[key]
    scene = bench.scene(key)
    t = time.perf_counter()
    result = grasp(scene, cfg, models=models)
    seconds = time.perf_counter() - t
    row = {
        "key": key,
        "object": inst.object,
        "receptacle": inst.receptacle,
        "orientation": inst.orientation,
        "state": inst.state,
        "height": float(scene.object_center[2]),
        "feasible": result.feasible,
        "reason": result.reason,
        "samples": len(result),
        "seconds": round(seconds, 2),
        "interrupted": result.interrupted,
    }
    if len(result) == 0:
        return row, np.zeros((0, len(div_ids), 3), np.float16), None
    row["metrics"] = {k: v for k, v in result.metrics.items() if k != "seconds_per_instance"}
    row["sample_metrics"] = result.sample_metrics

    obj_v = np.asarray(scene.object_mesh.vertices)
    exact = ExactSDF(scene.obstacles, margin_m=0.0) if scene.obstacles else None
    # the distances do not depend on sigma: query once per sample, threshold per sigma
    sds = [
        (
            object_to_human_sd(obj_v, v, result.faces),
            None if exact is None else human_to_obstacle_sd(v, exact),
        )
        for v in result.vertices
    ]
    by_sigma = {}
    for mm in SIGMAS_MM:
        sigma = (mm / 1000) ** 2
        samples = []
        for obj_sd, obst_sd in sds:
            c, p = contact_penetration_from_sd(obj_sd, sigma)
            o = 0.0 if obst_sd is None else contact_penetration_from_sd(obst_sd, sigma)[1]
            samples.append({"obj_contact_pct": c, "obj_penet_pct": p, "obst_penet_pct": o})
        by_sigma[str(mm)] = aggregate(samples)
    row["by_sigma_mm"] = by_sigma
    random_rank = int(np.random.default_rng(zlib.crc32(key.encode())).integers(len(result)))
    picks = {
        "best": result.vertices[0],
        "random": result.vertices[random_rank],
        "random_rank": np.asarray(random_rank),
    }
    return row, result.vertices[:, div_ids].astype(np.float16), picks


def _claim_run_folder(out: Path, cfg: Config, split: str, bench_dir: Path) -> None:
    """``out/run.json`` records the configuration, split and benchmark of the rows in
    ``out``; a rerun with any of them changed is refused (rows of two configurations would
    be aggregated under one label), naming what differs."""
    mine = {"config": cfg.to_flat_dict(), "split": split, "bench": str(Path(bench_dir))}
    path = out / "run.json"
    if path.is_file():
        theirs = json.loads(path.read_text())
        a, b = theirs.get("config", {}), mine["config"]
        diff = []
        for k in sorted(set(a) | set(b)):
            if a.get(k) != b.get(k):
                diff.append(f"{k}: {a.get(k)!r} -> {b.get(k)!r}")
        if theirs.get("split") != split:
            diff.append(f"split: {theirs.get('split')!r} -> {split!r}")
        if diff:
            raise BenchmarkError(
                f"{out} holds rows of another run ({'; '.join(diff[:6])}); give this run its "
                "own --out folder (rows of two configurations are never mixed)"
            )
        return
    _write_atomic(path, json.dumps(mine, indent=1))


class _EvalWorker:
    """A worker's state for :func:`_eval_job`: the benchmark set, and the models and the
    Div_all vertex subset once its first instance loads them."""

    def __init__(self, bench_dir: str, objects_dir: str | None, cfg: dict) -> None:
        self.bench = ReplicaGraspSet(bench_dir, objects_dir)
        self.cfg = Config.from_dict(cfg)
        self.models = None
        self.div_ids = None

    def load(self) -> None:
        if self.models is None:
            self.models = Models.load(self.cfg)
            # the same subset in every worker: a fixed seed over the body's vertices
            rng = np.random.default_rng(0)
            n = self.models.body.num_vertices
            self.div_ids = np.sort(rng.choice(n, DIV_VERTICES, replace=False))


def _eval_job(state: _EvalWorker, key: str) -> dict:
    """A worker's part of one instance: its row, Div_all subset and contact-sheet picks."""
    state.load()
    row, sub, picks = evaluate_instance(state.bench, key, state.cfg, state.models, state.div_ids)
    if row["interrupted"]:  # a row of a cut search would be reused as if complete
        raise KeyboardInterrupt
    return {"row": row, "sub": sub, "picks": picks, "faces": state.models.body.faces}


def run_benchmark_eval(
    bench_dir: str | Path,
    out: str | Path,
    cfg: Config,
    split: str = "val",
    limit: int | None = None,
    objects_dir: str | Path | None = None,
    progress: Callable[[int, int, dict | None], None] | None = None,
    workers: int = 1,
    ray: str | None = None,
    cpus_per_worker: float = 1.0,
) -> dict:
    """Evaluate ``cfg``'s search method on a split; resumable. Returns the aggregate.

    The instances run on ``workers`` workers (:class:`~flexgrasp.pool.WorkerPool`; ``ray``
    None: in this process); only this process writes files. Each instance's row is written
    whole (a temporary file renamed into place) once its search has finished; a rerun into
    ``out`` skips the rows there. Ctrl-C raises ``KeyboardInterrupt`` without writing the
    row of an instance it cut. An instance that fails is reported (BenchmarkError) after the
    others have run."""
    bench = ReplicaGraspSet(bench_dir, objects_dir)
    keys = bench.keys(split)[: limit or None]
    out = Path(out)
    rows_dir = out / "rows"
    rows_dir.mkdir(parents=True, exist_ok=True)
    _claim_run_folder(out, cfg, split, Path(bench_dir))
    todo = [k for k in keys if not (rows_dir / f"{k}.json").is_file()]
    done = len(keys) - len(todo)
    if progress:
        progress(done, len(keys), None)
    failed, faces = [], None
    if todo:
        pool = WorkerPool(
            functools.partial(
                _EvalWorker,
                str(bench_dir),
                None if objects_dir is None else str(objects_dir),
                cfg.to_dict(),
            ),
            workers=workers,
            ray=ray,
            cpus=cpus_per_worker,
            gpus=1.0 if ray is not None and cfg.models.device.startswith("cuda") else 0.0,
        )
        with pool:
            for outcome in pool.map(_eval_job, [(k, k) for k in todo]):
                if outcome.status != "done":
                    failed.append(f"{outcome.job}: {outcome.error}")
                    continue
                key, value = outcome.job, outcome.value
                faces = value["faces"]
                tmp = rows_dir / f".{key}.tmp.npz"
                picks = value["picks"] or {}
                extra = {k: v.astype(np.float16) if v.ndim else v for k, v in picks.items()}
                np.savez_compressed(tmp, vertices=value["sub"], **extra)
                os.replace(tmp, rows_dir / f"{key}.npz")
                _write_atomic(rows_dir / f"{key}.json", json.dumps(value["row"]))
                done += 1
                if progress:
                    progress(done, len(keys), value["row"])
    if failed:
        raise BenchmarkError(
            f"{len(failed)} instance(s) failed; the others' rows are in {rows_dir}, and the "
            "same command runs the failed ones again. " + " | ".join(failed[:3])
        )
    rows = [json.loads((rows_dir / f"{k}.json").read_text()) for k in keys]
    subsets = [np.load(rows_dir / f"{k}.npz")["vertices"].astype(np.float32) for k in keys]
    (out / "rows.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    metrics = aggregate_rows(rows, subsets)
    metrics.update(
        method=cfg.search.method,
        ablation=cfg.search.ablation,
        split=split,
        bench=str(bench_dir),
        bench_label=bench_label(bench.manifest),
        label=run_label(cfg),
    )
    _write_atomic(out / "metrics.json", json.dumps(metrics, indent=2))
    write_tables(out.parent, out)
    plot_by_height(rows, out / "by_height.png")
    plot_sigma(rows, out / "sigma.png")
    plot_posture(rows, out / "posture.png")
    plot_by_faces(bench, rows, out / "by_faces.png")
    if keys:
        if faces is None:  # every row was there: the body's faces without the priors
            faces = load_body_model(cfg.models, cfg.body).faces
        instance_sheet(bench, keys, rows_dir, faces, out / "contact_sheet.png")
        instance_sheet(bench, keys, rows_dir, faces, out / "random_sheet.png", sample="random")
    return metrics


def instance_sheet(
    bench,
    keys: list[str],
    rows_dir: Path,
    faces: np.ndarray,
    path: Path,
    max_tiles: int = 64,
    sample: str = "best",
) -> Path | None:
    """One tile per instance: the receptacle (see-through), the object (orange) and one human,
    the best (``sample="best"``) or a random kept one (``"random"``, seeded by the key);
    titled with the key, the hand residual and the posture flags that failed."""
    tiles, titles, azimuths = [], [], []
    for key in keys[:max_tiles]:
        with np.load(rows_dir / f"{key}.npz") as data:
            human = data[sample].astype(np.float32) if sample in data.files else None
            rank = int(data[f"{sample}_rank"]) if f"{sample}_rank" in data.files else 0
        scene = bench.scene(key)
        items = scene_items(scene, obstacle_alpha=0.3)
        if human is not None:
            items.append(MeshItem(human, faces, (0.3, 0.55, 0.85)))
        # each tile seen from beside its human (the vertices' mean stands in for the pelvis)
        azimuths.append(-40.0 if human is None else view_azimuth(scene, human[:, :2].mean(0)))
        row = json.loads((rows_dir / f"{key}.json").read_text())
        samples = row.get("sample_metrics") or [{}]
        m = samples[min(rank, len(samples) - 1)]
        hm = m.get("hand_match_mm")
        flags = [
            name
            for key_, name in (
                ("balanced", "unbalanced"),
                ("free_arm_raised", "arm up"),
                ("needless_toes", "toes"),
                ("needless_crouch", "crouch"),
                ("free_arm_out", "arm out"),
                ("free_arm_lifted", "hand held up"),
                ("wide_stance", "wide stance"),
            )
            if key_ in m and bool(m[key_]) != (key_ == "balanced")
        ]
        tiles.append(items)
        titles.append(
            f"{key[:34]}\n#{rank} {'-' if hm is None else f'{hm:.0f} mm'} "
            f"{', '.join(flags) if flags else ('plausible' if 'plausible' in m else '')}"
        )
    if not tiles:
        return None
    return contact_sheet(
        tiles, path, columns=8, titles=titles, tile_px=220, azimuth_deg=azimuths, elevation_deg=20
    )


def div_all_cm(subsets: list[np.ndarray], max_pairs: int = 200_000, seed: int = 0) -> float:
    """Mean pairwise vertex-to-vertex distance (cm) between all samples of all instances
    (a seeded subset of pairs when there are more than ``max_pairs``)."""
    allv = np.concatenate([s for s in subsets if len(s)], 0) if subsets else np.zeros((0,))
    n = len(allv)
    if n < 2:
        return 0.0
    i, j = np.triu_indices(n, 1)
    if len(i) > max_pairs:
        pick = np.random.default_rng(seed).choice(len(i), max_pairs, replace=False)
        i, j = i[pick], j[pick]
    total = 0.0
    for a in range(0, len(i), 2000):
        d = np.linalg.norm(allv[i[a : a + 2000]] - allv[j[a : a + 2000]], axis=-1)
        total += float(d.mean(1).sum())
    return 100 * total / len(i)


def aggregate_rows(rows: list[dict], subsets: list[np.ndarray]) -> dict:
    done = [r for r in rows if r.get("samples", 0) > 0]
    samples = [s for r in done for s in r["sample_metrics"]]
    agg = aggregate(samples) if samples else {}
    keys = ("obj_contact_pct", "obj_penet_pct", "obst_penet_pct", "ground_cm", "hand_match_mm")
    out = {k: agg.get(k, math.nan) for k in keys}
    out["div_samp_cm"] = (
        float(np.mean([r["metrics"]["div_samp_cm"] for r in done])) if done else math.nan
    )
    out["div_all_cm"] = div_all_cm(subsets)
    out.update(aggregate_posture_rows(done))
    out.update(hand_choice_rows(done))
    out.update(two_hand_metrics(samples))  # two-handed runs: the left hand, both on
    out["seconds_per_instance"] = float(np.mean([r["seconds"] for r in done])) if done else math.nan
    out["instances"] = len(done)
    out["infeasible"] = sum(1 for r in rows if not r.get("feasible", False))
    out["infeasible_reasons"] = sorted(
        {r["reason"].split(" (")[0].split(":")[0] for r in rows if r.get("reason")}
    )
    out["receptacles"] = len({r["receptacle"] for r in done})
    sig = {}
    for mm in SIGMAS_MM:
        vals = [r["by_sigma_mm"][str(mm)] for r in done if "by_sigma_mm" in r]
        if vals:
            sig[str(mm)] = {k: float(np.mean([v[k] for v in vals])) for k in vals[0]}
    out["by_sigma_mm"] = sig
    return out


def hand_choice_rows(done: list[dict]) -> dict[str, float]:
    """:func:`~flexgrasp.metrics.hand_choice` over all kept samples (the hand-choice shares,
    the reaches across the body), and
    ``top1_side_hand_pct``: of the instances whose best sample started with the object more
    than 30 cm to one side, the share grasping it with the hand on that side (NaN where none
    did, or the rows predate the measure)."""
    samples = [s for r in done for s in r["sample_metrics"]]
    out = hand_choice(samples)
    best = [r["sample_metrics"][0] for r in done]
    out["top1_side_hand_pct"] = hand_choice(best)["side_hand_pct"]
    return out


def aggregate_posture_rows(done: list[dict]) -> dict[str, float]:
    """:func:`aggregate_posture` over all kept samples of the instances, with
    ``top1_plausible_pct`` over the instances' best samples; NaN where rows predate them."""
    samples = [s for r in done for s in r["sample_metrics"] if "plausible" in s]
    out = dict.fromkeys(POSTURE_METRIC_KEYS, math.nan) | aggregate_posture(samples)
    best = [r["sample_metrics"][0] for r in done if "plausible" in r["sample_metrics"][0]]
    out["top1_plausible_pct"] = aggregate_posture(best)["plausible_pct"] if best else math.nan
    return out


def _fmt(v) -> str:
    if isinstance(v, int):
        return str(v)
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return f"{v:.2f}"


def write_tables(parent: Path, out: Path) -> None:
    """table.md / table.csv in ``out`` over every run found beside it (``parent/*/metrics.json``),
    grouped like the paper: main (FLEX vs the paper's FLEX), ablations, search methods."""
    runs = {}
    for p in sorted(Path(parent).glob("*/metrics.json")):  # ``out`` is one of them
        m = json.loads(p.read_text())
        if "label" in m and "bench" in m:  # runs of this command only
            kind = m.get("bench_label", "boxes")
            runs[m["label"] if kind == "boxes" else f"{m['label']} [{kind}]"] = m
    header = "| method | " + " | ".join(c for _, c in COLUMNS) + " |"
    sep = "|---" * (len(COLUMNS) + 1) + "|"

    def line(name, m):
        return f"| {name} | " + " | ".join(_fmt(m.get(k)) for k, _ in COLUMNS) + " |"

    md = [
        "## Main (ReplicaGrasp layout)",
        "",
        header,
        sep,
        line("FLEX, paper (ReplicaGrasp, SMPL-X + VPoser + GrabNet)", PAPER_FLEX),
    ]
    md += [
        line(f"{k} (this benchmark)", m)
        for k, m in runs.items()
        if m.get("ablation") == "none" and m.get("method") == "flex"
    ]
    abl = [(k, m) for k, m in runs.items() if m.get("ablation", "none") != "none"]
    if abl:
        md += ["", "## Ablations", "", header, sep]
        md += [line(k, m) for k, m in runs.items() if k == "flex"] + [line(k, m) for k, m in abl]
    for kind in sorted({m.get("bench_label", "boxes") for m in runs.values()}):
        meth = [
            (k, m)
            for k, m in runs.items()
            if m.get("ablation") == "none" and m.get("bench_label", "boxes") == kind
        ]
        if len(meth) > 1:  # methods compare on one set
            title = "## Search methods" + ("" if kind == "boxes" else f" ({kind})")
            md += ["", title, "", header, sep] + [line(k, m) for k, m in meth]
    _write_atomic(out / "table.md", "\n".join(md) + "\n")
    csv = ["method," + ",".join(k for k, _ in COLUMNS)]
    csv.append("flex-paper," + ",".join(_fmt(PAPER_FLEX.get(k)) for k, _ in COLUMNS))
    csv += [f"{k}," + ",".join(_fmt(m.get(c)) for c, _ in COLUMNS) for k, m in runs.items()]
    _write_atomic(out / "table.csv", "\n".join(csv) + "\n")


def plot_by_height(rows: list[dict], path: Path) -> None:
    """Object contact, ground distance and sample diversity against object height."""

    done = [r for r in rows if r.get("samples", 0) > 0]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4), dpi=100)
    if done:
        h = np.array([r["height"] for r in done])
        edges = np.linspace(0.0, max(2.2, h.max() + 1e-6), 9)
        mids = (edges[1:] + edges[:-1]) / 2
        for ax, key, label in zip(
            axes,
            ("obj_contact_pct", "ground_cm", "div_samp_cm"),
            ("object contact (%)", "ground distance (cm)", "Div_samp (cm)"),
            strict=True,
        ):
            vals = np.array([r["metrics"][key] for r in done])
            ax.scatter(h, vals, s=10, alpha=0.5)
            means = [
                vals[(h >= a) & (h < b)].mean() if ((h >= a) & (h < b)).any() else np.nan
                for a, b in zip(edges[:-1], edges[1:], strict=True)
            ]
            ax.plot(mids, means, "o-", color="C1", label="mean per height bin")
            ax.set_xlabel("object height (m)")
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def bench_label(manifest: dict) -> str:
    """What a built set holds, for table rows: ``boxes``, ``real furniture``, ``3 rooms``,
    ``... + unseen objects``; ``ReplicaGrasp`` without a manifest of ours."""
    if "furniture" not in manifest and "receptacles" not in manifest:
        return "ReplicaGrasp"
    furniture = manifest.get("furniture", "boxes")
    parts = {"boxes": ["boxes"], "sh3d": ["real furniture"], "all": ["boxes", "real furniture"]}
    label = parts.get(furniture, [])
    if manifest.get("rooms"):
        label.append(f"{manifest['rooms']} rooms")
    objects = manifest.get("object_set", "grab")
    text = " + ".join(label) or "no furniture"
    said = {
        "grab": "",
        "sh3d": ", unseen objects",
        "all": ", GRAB + unseen objects",
        "large": ", large objects",
    }
    return text + said.get(objects, f", {objects} objects")


def plot_by_faces(bench, rows: list[dict], path: Path) -> None:
    """Object contact, obstacle penetration and seconds per instance against the face count
    of the instance's furniture (log scale)."""
    done = [r for r in rows if r.get("samples", 0) > 0]
    faces = {}
    for r in done:
        if r["receptacle"] not in faces:
            meshes = bench.receptacle_meshes(r["receptacle"])
            faces[r["receptacle"]] = len(meshes[min(r.get("state", 0), len(meshes) - 1)].faces)
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4), dpi=100)
    for ax, (key, label) in zip(
        axes,
        (
            ("obj_contact_pct", "object contact (%)"),
            ("obst_penet_pct", "obstacle penetration (%)"),
            ("seconds", "seconds per instance"),
        ),
        strict=True,
    ):
        if done:
            x = [faces[r["receptacle"]] for r in done]
            y = [r["seconds"] if key == "seconds" else r["metrics"][key] for r in done]
            ax.scatter(x, y, s=12, alpha=0.6)
            ax.set_xscale("log")
        ax.set_xlabel("furniture faces")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_sigma(rows: list[dict], path: Path) -> None:
    """Object contact, object penetration and obstacle penetration against sigma."""

    done = [r for r in rows if "by_sigma_mm" in r]
    fig, ax = plt.subplots(figsize=(5, 3.4), dpi=100)
    curves = (
        ("obj_contact_pct", "object contact"),
        ("obj_penet_pct", "object penetration"),
        ("obst_penet_pct", "obstacle penetration"),
    )
    for key, label in curves:
        ys = [
            np.mean([r["by_sigma_mm"][str(mm)][key] for r in done]) if done else np.nan
            for mm in SIGMAS_MM
        ]
        ax.plot(SIGMAS_MM, ys, "o-", label=label)
    ax.set_xscale("log")
    ax.set_xlabel("sigma as a distance (mm); the paper's 1e-6 m^2 = 1 mm")
    ax.set_ylabel("%")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_posture(rows: list[dict], path: Path) -> None:
    """The posture shares over all kept samples (and of the best per instance), and the
    distribution of REBA scores."""
    done = [r for r in rows if r.get("samples", 0) > 0]
    agg = aggregate_posture_rows(done)
    reba = [s["reba"] for r in done for s in r["sample_metrics"] if "reba" in s]
    fig, (a, b) = plt.subplots(1, 2, figsize=(8, 3.2), dpi=100)
    names = [
        ("plausible_pct", "plausible"),
        ("top1_plausible_pct", "best plausible"),
        ("balanced_pct", "balanced"),
        ("free_arm_raised_pct", "free arm up"),
        ("needless_toes_pct", "needless toes"),
        ("needless_crouch_pct", "needless crouch"),
        ("free_arm_out_pct", "free arm out"),
        ("free_arm_lifted_pct", "free hand held up"),
        ("wide_stance_pct", "wide stance"),
    ]
    vals = [agg.get(k, np.nan) for k, _ in names]
    a.barh([n for _, n in names][::-1], vals[::-1], color="#4a7fb5")
    a.set_xlim(0, 100)
    a.set_xlabel("% of kept samples")
    b.hist(reba, bins=np.arange(0.5, 16.5, 1.0), color="#d98c3a")
    b.set_xlabel("REBA score (1 negligible .. 15 very high risk)")
    b.set_ylabel("samples")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
