import numpy as np
import pytest
import torch

from flexgrasp.config import ModelsConfig
from flexgrasp.errors import ModelFileError
from flexgrasp.models import load_body_model
from tests.synthetic_files import write_mano_pkl, write_mano_smplx_ids, write_smplx_npz


@pytest.fixture(scope="module")
def licensed_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("licensed")
    write_smplx_npz(d / "SMPLX_NEUTRAL.npz")
    write_mano_pkl(d / "MANO_RIGHT.pkl")
    write_mano_smplx_ids(d / "MANO_SMPLX_vertex_ids.pkl")
    return d


@pytest.fixture(scope="module")
def smplx_body(licensed_dir):
    cfg = ModelsConfig(
        backend="smplx",
        smplx_path=str(licensed_dir),  # a folder works like the file
        mano_path=str(licensed_dir / "MANO_RIGHT.pkl"),
        mano_smplx_ids_path=str(licensed_dir / "MANO_SMPLX_vertex_ids.pkl"),
    )
    return load_body_model(cfg)


def test_loads_and_poses(smplx_body):
    assert smplx_body.num_body_joints == 21 and len(smplx_body.hand_joint_names) == 15
    gen = torch.Generator().manual_seed(0)
    pose = (0.3 * torch.randn(2, 21, 3, generator=gen)).requires_grad_()
    hand = 0.3 * torch.randn(2, 15, 3, generator=gen)
    out = smplx_body(pose, torch.zeros(2, 3), torch.tensor([[0.0, 0.0, 1.0]] * 2), hand)
    assert out.vertices.shape == (2, 10475, 3) and out.joints.shape[:2] == (2, 55)
    assert torch.isfinite(out.vertices).all()
    assert torch.allclose(out.joints[:, 0], torch.tensor([0.0, 0.0, 1.0]), atol=1e-5)
    out.vertices.sum().backward()
    assert pose.grad.abs().sum() > 0


def test_matches_the_smplx_package_in_the_z_up_world(smplx_body):
    gen = torch.Generator().manual_seed(1)
    pose = 0.3 * torch.randn(1, 21, 3, generator=gen)
    hand = 0.3 * torch.randn(1, 15, 3, generator=gen)
    ref = smplx_body.smplx(body_pose=pose.reshape(1, 63), right_hand_pose=hand.reshape(1, 45))
    root = ref.joints[0, 0]
    fix = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    expected = (ref.vertices[0] - root) @ fix.T
    ours = smplx_body(pose, right_hand_pose=hand).vertices[0]
    assert torch.allclose(ours, expected, atol=1e-4)
    ids = torch.tensor([5, 77, 10000])
    sub = smplx_body(pose, right_hand_pose=hand, vertex_ids=ids).vertices[0]
    assert torch.allclose(sub, expected[ids], atol=1e-4)


def test_vertex_sets_and_hand(smplx_body):
    vs = smplx_body.vertex_sets
    assert vs.right_hand.shape == (778,) and vs.hand_vertex_ids.shape == (778,)
    assert 600 <= len(vs.subsampled.vertex_ids) <= 1300
    assert vs.head_back != vs.head_front and len(vs.soles) > 0
    hand = smplx_body.make_hand_model()
    out = hand(torch.zeros(2, 15, 3), torch.zeros(2, 3), torch.tensor([[0.1, 0.2, 0.3]] * 2))
    assert out.vertices.shape == (2, 778, 3)
    assert torch.allclose(out.joints[:, 0], torch.tensor([0.1, 0.2, 0.3]), atol=1e-6)


def test_missing_and_malformed_files(licensed_dir, tmp_path):
    from flexgrasp.models.smplx_model import SmplxBody, load_mano_smplx_ids

    with pytest.raises(ModelFileError, match="FLEXGRASP_SMPLX_PATH"):
        SmplxBody(None, None, None)
    with pytest.raises(ModelFileError, match="file not found"):
        SmplxBody(str(tmp_path / "nothing.npz"), str(licensed_dir), str(licensed_dir))
    import pickle

    with open(tmp_path / "ids.pkl", "wb") as f:
        pickle.dump({"right_hand": np.arange(10)}, f)
    with pytest.raises(ModelFileError, match="778"):
        load_mano_smplx_ids(tmp_path / "ids.pkl")
    (tmp_path / "SMPLX_NEUTRAL.npz").write_bytes(b"not a zip")
    with pytest.raises(ModelFileError, match="could not be loaded as SMPL-X|not a readable .npz"):
        SmplxBody(
            str(tmp_path / "SMPLX_NEUTRAL.npz"),
            str(licensed_dir / "MANO_RIGHT.pkl"),
            str(licensed_dir / "MANO_SMPLX_vertex_ids.pkl"),
        )


def test_models_without_joint_limits_say_who_needs_them(smplx_body):
    from flexgrasp.errors import ConfigError
    from flexgrasp.models.base import joint_limits_of

    hand = smplx_body.make_hand_model()
    assert smplx_body.limits is None and hand.limits is None
    with pytest.raises(ConfigError, match="the pose-prior training needs joint limits"):
        joint_limits_of(smplx_body, "the pose-prior training")
    # GrabNet's translation is MANO's, which moves the template: the wrist joint is the offset
    wrist = hand.template_wrist()
    posed = hand(torch.zeros(1, 15, 3), torch.eye(3)[None], torch.zeros(1, 3))
    raw = hand.mano(hand_pose=torch.zeros(1, 45), global_orient=torch.zeros(1, 3))
    assert torch.allclose(raw.joints[0, 0], wrist, atol=1e-6)
    assert torch.allclose(posed.vertices, raw.vertices - wrist, atol=1e-6)


def test_native_parameters_feed_the_smplx_package(smplx_body):
    """The saved parameters in ``smplx.create()``'s own convention give the same bodies: its
    y-up output turned to z-up is this backend's output (world orientation and position
    included)."""
    gen = torch.Generator().manual_seed(2)
    pose = 0.3 * torch.randn(2, 21, 3, generator=gen)
    hand = 0.3 * torch.randn(2, 15, 3, generator=gen)
    orient = torch.tensor([[0.1, -0.2, 1.3], [0.0, 0.4, -2.0]])
    transl = torch.tensor([[0.5, -1.0, 0.9], [-2.0, 0.3, 0.7]])
    ours = smplx_body(pose, orient, transl, hand).vertices
    params = smplx_body.native_parameters(pose, orient, transl, hand)
    assert {"betas", "global_orient", "body_pose", "right_hand_pose", "transl"} <= set(params)
    ref = smplx_body.smplx(**params).vertices
    fix = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    assert torch.allclose(ref @ fix.T, ours, atol=1e-4)
