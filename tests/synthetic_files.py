"""Small files of the licensed formats (same keys, shapes, dtypes; random values).

They go through exactly the loaders a user's real files go through.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import scipy.sparse as sp

SMPLX_PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19,
                 15, 15, 15, 20, 25, 26, 20, 28, 29, 20, 31, 32, 20, 34, 35, 20, 37, 38,
                 21, 40, 41, 21, 43, 44, 21, 46, 47, 21, 49, 50, 21, 52, 53]  # fmt: skip
MANO_PARENTS = [-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14]
SMPLX_VERTICES, SMPLX_FACES, SMPLX_JOINTS = 10475, 20908, 55
MANO_VERTICES, MANO_FACES = 778, 1538


def _kintree(parents: list[int]) -> np.ndarray:
    p = np.array(parents, dtype=np.int64)
    p[0] = 4294967295  # as stored in the released files
    return np.stack([p, np.arange(len(parents))]).astype(np.int64)


def _faces(rng, n_vertices: int, n_faces: int) -> np.ndarray:
    f = np.stack([rng.choice(n_vertices, 3, replace=False) for _ in range(n_faces)])
    return f.astype(np.uint32)


def _weights(rng, n_vertices: int, n_joints: int) -> np.ndarray:
    w = rng.random((n_vertices, n_joints)) ** 8
    return w / w.sum(1, keepdims=True)


def _regressor(rng, n_joints: int, n_vertices: int) -> np.ndarray:
    r = rng.random((n_joints, n_vertices)) * (rng.random((n_joints, n_vertices)) < 0.01)
    r[:, 0] += 1e-6
    return r / r.sum(1, keepdims=True)


def write_smplx_npz(path: Path, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(SMPLX_VERTICES, 3)) * np.array([0.2, 0.5, 0.1])
    np.savez(
        path,
        v_template=v,
        f=_faces(rng, SMPLX_VERTICES, SMPLX_FACES),
        J_regressor=_regressor(rng, SMPLX_JOINTS, SMPLX_VERTICES),
        kintree_table=_kintree(SMPLX_PARENTS),
        weights=_weights(rng, SMPLX_VERTICES, SMPLX_JOINTS),
        posedirs=rng.normal(scale=1e-3, size=(SMPLX_VERTICES, 3, 486)),
        shapedirs=rng.normal(scale=1e-2, size=(SMPLX_VERTICES, 3, 20)),
        hands_componentsl=rng.normal(size=(45, 45)),
        hands_componentsr=rng.normal(size=(45, 45)),
        hands_meanl=rng.normal(scale=0.1, size=45),
        hands_meanr=rng.normal(scale=0.1, size=45),
        lmk_faces_idx=rng.integers(0, SMPLX_FACES, 51).astype(np.int64),
        lmk_bary_coords=rng.dirichlet(np.ones(3), 51),
        dynamic_lmk_faces_idx=rng.integers(0, SMPLX_FACES, (79, 17)).astype(np.int64),
        dynamic_lmk_bary_coords=rng.dirichlet(np.ones(3), (79, 17)),
    )
    return path


def write_mano_pkl(path: Path, seed: int = 1) -> Path:
    rng = np.random.default_rng(seed)
    data = {
        "v_template": rng.normal(size=(MANO_VERTICES, 3)) * 0.04,
        "f": _faces(rng, MANO_VERTICES, MANO_FACES).astype(np.int64),
        "J_regressor": sp.csc_matrix(_regressor(rng, 16, MANO_VERTICES)),
        "kintree_table": _kintree(MANO_PARENTS),
        "weights": _weights(rng, MANO_VERTICES, 16),
        "posedirs": rng.normal(scale=1e-3, size=(MANO_VERTICES, 3, 135)),
        "shapedirs": rng.normal(scale=1e-3, size=(MANO_VERTICES, 3, 10)),
        "hands_components": rng.normal(size=(45, 45)),
        "hands_mean": rng.normal(scale=0.1, size=45),
        "hands_coeffs": rng.normal(size=(1554, 45)),
        "J": rng.normal(size=(16, 3)) * 0.04,
        "bs_style": "lbs",
        "bs_type": "lrotmin",
    }
    with open(path, "wb") as f:
        pickle.dump(data, f, protocol=2)
    return path


def write_mano_smplx_ids(path: Path, seed: int = 2) -> Path:
    rng = np.random.default_rng(seed)
    ids = {
        "right_hand": rng.choice(SMPLX_VERTICES, MANO_VERTICES, replace=False).astype(np.int64),
        "left_hand": rng.choice(SMPLX_VERTICES, MANO_VERTICES, replace=False).astype(np.int64),
    }
    with open(path, "wb") as f:
        pickle.dump(ids, f, protocol=2)
    return path
