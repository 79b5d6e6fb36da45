"""Grasp prior: GrabNet-compatible networks and loaders, the rotated-object encoding, the
grasp synthesizer and the hold test."""

import numpy as np
import pytest
import roma
import torch
import trimesh
from scipy.spatial import cKDTree

from flexgrasp.errors import ModelFileError
from flexgrasp.priors.grabnet import ObjectCode, ResBlock, load_grabnet
from tests.synthetic_files import write_grabnet, write_mano_pkl


def test_resblock_matches_grabnet_definition():
    torch.manual_seed(0)
    block = ResBlock(10, 6, 8).eval()
    for bn in (block.bn1, block.bn2):
        bn.running_mean.uniform_(-0.1, 0.1)
        bn.running_var.uniform_(0.5, 1.5)
    x = torch.randn(4, 10)

    def bn(m, h):
        return (h - m.running_mean) / torch.sqrt(m.running_var + m.eps) * m.weight + m.bias

    def lrelu(h):
        return torch.where(h > 0, h, 0.2 * h)

    h = bn(block.bn2, block.fc2(lrelu(bn(block.bn1, block.fc1(x)))))
    ref = lrelu(lrelu(block.fc3(x)) + h)
    assert torch.allclose(block(x), ref, atol=1e-5)


@pytest.fixture(scope="module")
def grabnet(tmp_path_factory):
    from flexgrasp.models.smplx_model import ManoHand

    d = tmp_path_factory.mktemp("grabnet")
    write_grabnet(d / "grabnet")
    hand = ManoHand(write_mano_pkl(d / "MANO_RIGHT.pkl"))
    return load_grabnet(d / "grabnet", hand), d


def test_grabnet_loader_decodes_mano_grasps(grabnet):
    prior, _ = grabnet
    assert prior.latent_dim == 16 and prior.basis.shape == (4096, 3)
    box = trimesh.creation.box((0.06, 0.06, 0.1))
    code = prior.prepare(box.vertices, box.faces)
    alpha = torch.tensor([[0.0, 0.0, 0.0], [0.3, -0.2, 1.0]], requires_grad=True)
    g = prior.decode(torch.zeros(2, 16), alpha, code)
    assert g.vertices.shape == (2, 778, 3) and g.hand_pose.shape == (2, 15, 3)
    assert torch.isfinite(g.vertices).all()
    g.vertices.sum().backward()
    assert alpha.grad is not None and alpha.grad.abs().sum() > 0


def test_grabnet_loader_errors(grabnet, tmp_path):
    prior, d = grabnet
    with pytest.raises(ModelFileError, match="missing"):
        load_grabnet(tmp_path, prior.hand)
    bad = tmp_path / "bad"
    write_grabnet(bad)
    sd = torch.load(bad / "coarsenet.pt")
    sd["dec_pose.weight"] = torch.zeros(90, 512)
    torch.save(sd, bad / "coarsenet.pt")
    with pytest.raises(ModelFileError, match="layout"):
        load_grabnet(bad, prior.hand)


def test_rotated_basis_encoding_equals_rotated_object():
    """BPS of the object rotated by alpha^-1 == distances at the basis rotated by alpha."""
    mesh = trimesh.creation.icosphere(3, 0.04)
    mesh.apply_scale((1.0, 1.5, 0.7))
    code = ObjectCode.build(mesh.vertices, None, voxel_m=0.003)
    basis = torch.randn(256, 3, generator=torch.Generator().manual_seed(0)) * 0.06
    basis = basis[basis.norm(dim=1) < 0.15]  # inside the BPS ball, as GrabNet's basis
    A = roma.rotvec_to_rotmat(torch.tensor([0.4, -0.9, 0.3]))
    ours = code.distance(basis @ A.T)
    rotated = (mesh.vertices - code.center.numpy()) @ A.numpy()  # alpha^-1 applied
    ref, _ = cKDTree(rotated).query(basis.numpy())
    err = np.abs(ours.numpy() - ref)
    assert err.max() < 0.004 and err.mean() < 0.002  # trilinear error at 3 mm voxels


def test_synthesized_grasps_touch_with_thumb_and_finger(anny_hand):
    from flexgrasp.geometry.rotations import approach_frames
    from flexgrasp.models.hand_regions import HandRegions
    from flexgrasp.train.grasp_synthesis import GraspSynthesis, object_sdf, synthesize

    cube = trimesh.creation.box((0.05, 0.05, 0.05))
    regions = HandRegions(anny_hand)
    gen = torch.Generator().manual_seed(0)
    d = torch.tensor([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.6, 0.6, 0.5]])
    alpha = approach_frames(d, torch.zeros(4))
    out = synthesize(
        anny_hand, regions, cube, object_sdf(cube, 0.003), alpha, GraspSynthesis(iters=200), gen
    )
    assert out["keep"].sum() >= 3, out
    kept = out["keep"]
    assert (out["contact_m"][kept, 0] < 0.004).all()  # thumb
    assert (out["max_penetration_m"][kept] < 0.005).all()
    assert (out["approach_deg"][kept] < 35).all()
    res = out["closure_residual"]
    assert res.shape == (4,) and ((res >= 0) & (res <= 1.0 + 1e-6)).all()


def test_hold_test_squeeze_holds_and_no_hand_drops():
    from flexgrasp.physics import hold_test

    cube = trimesh.creation.box((0.04, 0.04, 0.04)).vertices
    # two jaws pressing 1 mm into opposite faces of the cube
    left = trimesh.creation.box((0.02, 0.06, 0.06)).vertices + [-0.029, 0, 0]
    right = trimesh.creation.box((0.02, 0.06, 0.06)).vertices + [0.029, 0, 0]
    verts = np.concatenate([left, right])
    parts = np.repeat([0, 1], len(left))
    held, moved = hold_test(verts, parts, [cube])
    assert held and moved < 0.01
    far = verts + [0.0, 0.0, 0.5]
    held, moved = hold_test(far, parts, [cube])
    assert not held and moved > 0.5


def test_new_refinenet_starts_as_the_identity(anny_hand):
    from flexgrasp.train.grasp_prior import GraspNetTraining, make_grasp_prior

    prior = make_grasp_prior(anny_hand, GraspNetTraining(n_bps=64, n_points=32)).eval()
    gen = torch.Generator().manual_seed(0)
    h2o, pose6d, transl = (torch.randn(4, n, generator=gen) for n in (32, 120, 3))
    p, t = prior.refine.step(h2o, pose6d, transl)
    assert torch.equal(p, pose6d) and torch.equal(t, transl)


def test_grasp_prior_training_is_reproducible(anny_hand, tmp_path):
    """Same seed, same weights, whatever the process did with the global RNG before."""
    from flexgrasp.train.grasp_prior import (
        GraspNetTraining,
        GraspPriorTraining,
        synthesize_dataset,
        train_grasp_prior,
    )
    from flexgrasp.train.grasp_synthesis import GraspSynthesis

    data = synthesize_dataset(
        anny_hand,
        GraspPriorTraining(
            objects=["spheresmall"],
            per_object=6,
            batch=6,
            synthesis=GraspSynthesis(
                iters=3, max_penetration_m=1.0, max_approach_deg=180.0, contact_m=1.0
            ),
        ),
        log=lambda *_: None,
    )
    assert len(data["object"]) == 6
    torch.save(data, tmp_path / "grasps.pt")
    nets = GraspNetTraining(
        n_bps=32,
        n_points=16,
        coarse_neurons=16,
        refine_neurons=16,
        epochs_coarse=1,
        epochs_refine=1,
        batch=4,
    )
    paths = []
    for run in ("a", "b"):
        torch.rand(int(run == "b") + 1)  # different global RNG use before each run
        paths.append(
            train_grasp_prior(
                anny_hand,
                GraspPriorTraining(),
                nets,
                tmp_path / run,
                log=lambda *_: None,
                grasps_path=tmp_path / "grasps.pt",
            )
        )
    a, b = (torch.load(p, weights_only=False) for p in paths)
    for part in ("coarse", "refine"):
        for key, value in a[part].items():
            assert torch.equal(value, b[part][key]), (part, key)
    assert a["refine_iters"] == 1 and a["meta"]["settings"]["networks"]["refine_iters"] == 2


def test_object_code_is_negative_inside_the_object_only():
    """With faces, the object's grid is negative exactly at the lattice points inside the
    mesh (its winding number's side), and the distance to the surface samples elsewhere."""
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    mesh.apply_scale((0.03, 0.05, 0.02))  # an ellipsoid: the axes cannot be mixed up
    mesh.apply_translation([0.3, -0.2, 0.9])  # the code centres it
    code = ObjectCode.build(mesh.vertices, mesh.faces, voxel_m=0.004)
    values = code.grid.values[0, 0].numpy()
    n = values.shape[0]
    axis = code.grid.origin[0].item() + 0.004 * np.arange(n)
    z, y, x = np.meshgrid(axis, axis, axis, indexing="ij")
    radius = np.sqrt((x / 0.03) ** 2 + (y / 0.05) ** 2 + (z / 0.02) ** 2)
    clear = np.abs(radius - 1.0) > 0.1  # off the faceted surface
    np.testing.assert_array_equal((values < 0)[clear], (radius < 1.0)[clear])
    assert (values < 0).sum() > 500
