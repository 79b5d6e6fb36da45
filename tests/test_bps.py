import numpy as np
import pytest
import torch

from flexgrasp.errors import ModelFileError
from flexgrasp.geometry.bps import (
    bps_encode,
    bps_encode_torch,
    load_bps_basis,
    make_bps_basis,
    save_bps_basis,
)


def test_seeded_basis_in_ball():
    a, b = make_bps_basis(seed=3), make_bps_basis(seed=3)
    assert a.shape == (4096, 3) and a.dtype == np.float64
    assert np.array_equal(a, b) and not np.array_equal(a, make_bps_basis(seed=4))
    r = np.linalg.norm(a, axis=1)
    assert r.max() <= 0.15 and np.median(r) > 0.1  # uniform in volume


def test_grabnet_file_roundtrip_and_errors(tmp_path):
    basis = make_bps_basis(seed=1)
    save_bps_basis(tmp_path / "bps.npz", basis)
    assert np.array_equal(load_bps_basis(tmp_path / "bps.npz"), basis)
    with pytest.raises(ModelFileError, match="not found"):
        load_bps_basis(tmp_path / "missing.npz")
    np.savez(tmp_path / "wrong.npz", points=basis)
    with pytest.raises(ModelFileError, match="no 'basis'"):
        load_bps_basis(tmp_path / "wrong.npz")


def test_encoding_exact_and_differentiable():
    basis = make_bps_basis(256, seed=0)
    pts = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]])
    d = bps_encode(pts, basis)
    expected = np.minimum(np.linalg.norm(basis, axis=1), np.linalg.norm(basis - pts[1], axis=1))
    assert np.allclose(d, expected)
    x = torch.tensor(pts[None], requires_grad=True)
    dt = bps_encode_torch(x, torch.tensor(basis), chunk=100)
    assert np.allclose(dt.detach().numpy()[0], d)
    dt.sum().backward()
    assert torch.isfinite(x.grad).all() and x.grad.abs().sum() > 0
