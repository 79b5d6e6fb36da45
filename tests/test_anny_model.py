import numpy as np
import pytest
import roma
import torch
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components


def test_hand_and_body_coincide_under_same_finger_pose(anny_body, anny_hand):
    gen = torch.Generator().manual_seed(0)
    body_pose = anny_body.limits.sample(6, gen) * 0.5
    hand_pose = anny_body.hand_limits.sample(6, gen)
    orient = torch.randn(6, 3, generator=gen)
    transl = torch.randn(6, 3, generator=gen)
    out = anny_body(body_pose, orient, transl, hand_pose)
    R, t = anny_body.right_wrist_frame(out)
    hand = anny_hand(hand_pose, R, t)
    vs = anny_body.vertex_sets
    gap = (out.vertices[:, vs.right_hand] - hand.vertices[:, vs.hand_vertex_ids]).norm(dim=-1)
    away = np.setdiff1d(np.arange(len(vs.right_hand)), vs.wrist)
    assert len(vs.right_hand) == anny_hand.num_vertices == 1609
    assert gap[:, away].max() < 1e-3  # < 1 mm away from the wrist boundary
    assert 0 < len(vs.wrist) < 0.2 * len(vs.right_hand)
    # a different finger pose on the hand must break the match: the test can fail
    other = anny_hand(hand_pose.flip(0), R, t)
    gap2 = (out.vertices[:, vs.right_hand] - other.vertices[:, vs.hand_vertex_ids]).norm(dim=-1)
    assert gap2[:, away].max() > 5e-3


def test_fast_path_equals_full_evaluation(anny_body):
    gen = torch.Generator().manual_seed(1)
    pose = anny_body.limits.sample(3, gen)
    hand = anny_body.hand_limits.sample(3, gen)
    ids = torch.tensor(anny_body.vertex_sets.subsampled.vertex_ids)
    full = anny_body(pose, right_hand_pose=hand).vertices
    sub = anny_body(pose, right_hand_pose=hand, vertex_ids=ids).vertices
    assert sub.shape == (3, len(ids), 3)
    assert torch.allclose(full[:, ids], sub, atol=1e-5)


def test_global_orient_and_transl(anny_body):
    pose = torch.zeros(2, anny_body.num_body_joints, 3)
    base = anny_body(pose)
    yaw = torch.tensor([[0.0, 0.0, np.pi / 2], [0.0, 0.0, 0.0]])
    moved = anny_body(pose, yaw, torch.tensor([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]]))
    v0, v1 = base.vertices[0], moved.vertices[0]
    # rotation about z by 90 degrees: (x, y) -> (-y, x), then translation
    expected = torch.stack([-v0[:, 1] + 1.0, v0[:, 0] + 2.0, v0[:, 2] + 3.0], -1)
    assert torch.allclose(v1, expected, atol=1e-5)
    assert torch.allclose(moved.vertices[1], base.vertices[1])
    # a posed body under any placement: vertices, joints and bone frames are R x + t of the
    # unplaced ones (the placement's rotation enters the chain at its root)
    gen = torch.Generator().manual_seed(3)
    pose = 0.3 * torch.randn(3, anny_body.num_body_joints, 3, generator=gen)
    orient, transl = torch.randn(3, 3, generator=gen), torch.randn(3, 3, generator=gen)
    base, moved = anny_body(pose), anny_body(pose, orient, transl)
    R = roma.rotvec_to_rotmat(orient)
    expected = base.vertices @ R.transpose(1, 2) + transl[:, None]
    assert torch.allclose(moved.vertices, expected, atol=2e-5)
    joints = base.joints @ R.transpose(1, 2) + transl[:, None]
    assert torch.allclose(moved.joints, joints, atol=2e-5)
    assert torch.allclose(moved.joint_frames, R[:, None] @ base.joint_frames, atol=2e-5)


def test_gradients_flow_to_all_inputs(anny_body):
    pose = torch.zeros(2, anny_body.num_body_joints, 3, requires_grad=True)
    hand = torch.zeros(2, len(anny_body.hand_joint_names), 3, requires_grad=True)
    orient = torch.zeros(2, 3, requires_grad=True)
    transl = torch.zeros(2, 3, requires_grad=True)
    ids = torch.tensor(anny_body.vertex_sets.right_hand)
    out = anny_body(pose, orient, transl, hand, vertex_ids=ids)
    out.vertices[..., 0].sum().backward()
    for g in (pose.grad, hand.grad, orient.grad, transl.grad):
        assert g is not None and torch.isfinite(g).all() and g.abs().sum() > 0


def test_shape_is_the_mean_adult_and_configurable(anny_body):
    from flexgrasp.models.anny_model import AnnyBody

    v = anny_body(torch.zeros(1, anny_body.num_body_joints, 3)).vertices[0]
    height = float(v[:, 2].max() - v[:, 2].min())
    assert 1.6 < height < 1.75  # A-pose, mean adult 1.69 m
    tall = AnnyBody({"height": 0.9, "age": 0.786})
    vt = tall(torch.zeros(1, tall.num_body_joints, 3)).vertices[0]
    assert float(vt[:, 2].max() - vt[:, 2].min()) > height + 0.05
    with pytest.raises(ValueError, match="unknown anny phenotype"):
        AnnyBody({"heigth": 0.5})
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        AnnyBody({"height": 1.5})


def test_vertex_sets(anny_body):
    vs = anny_body.vertex_sets
    v = anny_body(torch.zeros(1, anny_body.num_body_joints, 3)).vertices[0].numpy()
    # gaze: front of the head is in front (-y) of the back, both at head height
    assert v[vs.head_front, 1] < v[vs.head_back, 1] - 0.12
    assert v[vs.head_front, 2] > 0.55 and v[vs.head_back, 2] > 0.55
    # soles are the lowest vertices, on both feet
    assert v[vs.soles, 2].max() < v[:, 2].min() + 0.016
    assert (v[vs.soles, 0] > 0).any() and (v[vs.soles, 0] < 0).any()
    # right hand on the right side (-x)
    assert (v[vs.right_hand, 0] < -0.3).all()
    # subsampled mesh: 600-1300 body vertices, one connected graph
    sub = vs.subsampled
    assert 600 <= len(sub.vertex_ids) <= 1300 and len(np.unique(sub.vertex_ids)) == len(
        sub.vertex_ids
    )
    n = len(sub.vertex_ids)
    a = coo_matrix((np.ones(len(sub.edges)), (sub.edges[:, 0], sub.edges[:, 1])), shape=(n, n))
    assert connected_components(a, directed=False)[0] == 1
    assert sub.faces.max() < n and len(sub.faces) > n


def test_bad_pose_shape_is_a_clear_error(anny_body, anny_hand):
    with pytest.raises(ValueError, match="body_pose must be"):
        anny_body(torch.zeros(1, 5, 3))
    with pytest.raises(ValueError, match="hand_pose must be"):
        anny_hand(torch.zeros(1, 3, 3), torch.zeros(1, 3), torch.zeros(1, 3))


def test_vertex_sets_do_not_depend_on_the_hash_seed(anny_body):
    """Two processes with different PYTHONHASHSEED pick the same vertex sets (a set of bone
    names once ordered the wrist weights' sum, and the seed-0 search differed between runs)."""
    import os
    import subprocess
    import sys

    code = (
        "import hashlib\n"
        "from flexgrasp.models.anny_model import AnnyBody\n"
        "s = AnnyBody().vertex_sets\n"
        "ids = [s.right_hand, s.wrist, s.soles, [s.head_back, s.head_front]]\n"
        "print(hashlib.sha1(repr([list(map(int, x)) for x in ids]).encode()).hexdigest())\n"
    )
    digests = []
    for seed in ("1", "2"):
        env = {**os.environ, "PYTHONHASHSEED": seed}
        out = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env
        )
        digests.append(out.stdout.strip().splitlines()[-1])
    assert digests[0] == digests[1]


@pytest.mark.parametrize("part", ["body", "hand"])
def test_fused_chain_matches_the_level_order_reference(anny_body, anny_hand, part):
    from flexgrasp.geometry.rotations import as_rotmat
    from flexgrasp.geometry.warp_kernels import tree_transforms

    layer = (anny_body if part == "body" else anny_hand).layer
    n = len(layer.bone_labels)
    gen = torch.Generator().manual_seed(3)
    rotvec = (0.6 * torch.randn(70, n, 3, generator=gen)).requires_grad_()
    weight_r, weight_t = (
        torch.randn(70, n, 3, 3, generator=gen),
        torch.randn(70, n, 3, generator=gen),
    )

    def chain(fused: bool):
        rot = as_rotmat(rotvec, 3)
        if fused:
            out = tree_transforms(rot, layer._parent_index, layer._k_rot, layer._k_t)
            if out is None:
                pytest.skip("warp is not importable here")
        else:
            out = layer._kinematics_level_order(rot.index_select(1, layer._level_order))
        ((out[0] * weight_r).sum() + (out[1] * weight_t).sum()).backward()
        grad, rotvec.grad = rotvec.grad, None
        return out[0].detach(), out[1].detach(), grad

    ref, fused = chain(False), chain(True)
    assert torch.allclose(fused[0], ref[0], atol=1e-5)
    assert torch.allclose(fused[1], ref[1], atol=1e-5)
    assert torch.allclose(fused[2], ref[2], atol=1e-4, rtol=1e-4)
    assert ref[2].abs().max() > 1.0  # the gradient is not trivially zero


def test_sparse_skinning_matches_dense(anny_body):
    from flexgrasp.models.anny_model import _SkinningMatrix

    _, g = anny_body.layer._skinning_matrix(None)
    assert isinstance(g, _SkinningMatrix) and g.sparse is not None
    t = torch.randn(g.dense.shape[1], 3 * 64, generator=torch.Generator().manual_seed(0))
    t.requires_grad_()
    weight = torch.randn(len(g), 3 * 64, generator=torch.Generator().manual_seed(1))
    out = []
    for product in (lambda x: g.dense @ x, g.matmul):
        value = product(t)
        (value * weight).sum().backward()
        out.append((value.detach(), t.grad))
        t.grad = None
    assert torch.allclose(out[0][0], out[1][0], atol=1e-5)
    # the gradient sums over thousands of vertices: float32 orders of summation differ
    assert torch.allclose(out[0][1], out[1][1], rtol=1e-4, atol=1e-3)


def test_posed_body_matches_anny_s_own_forward(anny_body):
    """The baked layer (fused chain, rest frames folded into the skinning matrix) poses the
    body as the anny package itself does."""
    from flexgrasp.models.anny_model import MEAN_ADULT_PHENOTYPE, _load_anny

    model = _load_anny("anny", "anny")
    gen = torch.Generator().manual_seed(0)
    pose = 0.4 * torch.randn(2, anny_body.num_body_joints, 3, generator=gen)
    frames = torch.eye(4).repeat(2, len(anny_body.layer.bone_labels), 1, 1)
    frames[:, anny_body._body_idx, :3, :3] = roma.rotvec_to_rotmat(pose)
    with torch.no_grad():
        ref = model(pose_parameters=frames, phenotype_kwargs=dict(MEAN_ADULT_PHENOTYPE))
    ours = anny_body(pose).vertices
    assert (ref["vertices"] - ours).norm(dim=-1).max() < 1e-5  # metres


@pytest.mark.filterwarnings("ignore:Sparse CSR tensor support is in beta")
@pytest.mark.parametrize("split_from", [0, None])
def test_the_csr_kernel_is_torch_s_sparse_product(split_from, monkeypatch):
    """The skinning GEMM's sparse product, one C++ loop over the rows: the same values as
    torch's CSR product, bit for bit, split over the cores (from any size) or not (at the
    default threshold, beyond these products), empty rows included."""
    from flexgrasp.geometry import warp_kernels
    from flexgrasp.geometry.warp_kernels import csr_matmul, warp_available

    if split_from is not None:
        monkeypatch.setattr(warp_kernels, "_CSR_SPLIT_WORK", split_from)

    if not warp_available():
        pytest.skip("warp is not importable here")
    gen = torch.Generator().manual_seed(6)
    dense = torch.randn(300, 40, generator=gen) * (torch.rand(300, 40, generator=gen) < 0.1)
    dense[7] = 0.0  # a row without entries
    sparse = dense.to_sparse_csr()
    parts = (
        sparse.crow_indices().to(torch.int32),
        sparse.col_indices().to(torch.int32),
        sparse.values(),
    )
    for n in (1, 384):
        t = torch.randn(40, n, generator=gen)
        got = csr_matmul(*parts, t)
        assert torch.equal(got, sparse @ t)
        assert torch.allclose(got, dense @ t, atol=1e-5)
    assert csr_matmul(*parts, torch.randn(40, 3, dtype=torch.float64)) is None
