import numpy as np
import torch

from flexgrasp.models.joint_limits import JointLimits, anny_limits_deg


def test_clamp_puts_every_pose_within_limits(anny_body):
    lim = anny_body.limits
    pose = torch.randn(64, anny_body.num_body_joints, 3) * 2.0
    assert not lim.within(pose).all()
    clamped = lim.clamp(pose)
    assert lim.within(clamped).all()
    assert torch.all(lim.penalty(clamped) == 0)
    inside = lim.sample(16)
    assert torch.equal(lim.clamp(inside), inside)


def test_penalty_is_differentiable_and_grows_outside():
    lim = JointLimits(["a"], torch.tensor([[-1.0, -0.5, 0.0]]), torch.tensor([[1.0, 0.5, 0.2]]))
    pose = torch.tensor([[[1.5, 0.0, -0.1]]], requires_grad=True)
    p = lim.penalty(pose)
    assert torch.allclose(p, torch.tensor([0.25 + 0.01]))
    p.sum().backward()
    assert torch.allclose(pose.grad, torch.tensor([[[1.0, 0.0, -0.2]]]))


def test_left_side_mirrors_right():
    r, l = anny_limits_deg("upperarm01.R"), anny_limits_deg("upperarm01.L")
    assert np.allclose(r[0], l[0])
    assert np.allclose(r[1:], -l[1:, ::-1])


def _displacement(body, bone: str, axis: int, angle: float) -> np.ndarray:
    """Mean displacement of the vertices skinned mostly to the bone's children."""
    names = body.body_joint_names
    pose = torch.zeros(1, len(names), 3)
    pose[0, names.index(bone), axis] = angle
    layer = body.layer
    idx = layer.bone_labels.index(bone)
    children = [i for i, p in enumerate(layer.bone_parents) if p == idx]
    dom = layer.skin_weights.argmax(1)
    mask = torch.isin(dom, torch.tensor(children or [idx]))
    v0 = body(torch.zeros_like(pose)).vertices[0, mask].mean(0)
    v1 = body(pose).vertices[0, mask].mean(0)
    return (v1 - v0).numpy()


def test_axis_semantics_documented_in_the_module(anny_body):
    # world: facing -y, up +z, right side at -x
    assert _displacement(anny_body, "lowerleg01.R", 0, 0.6)[1] > 0.02  # knee flexion: foot back
    assert _displacement(anny_body, "upperleg01.R", 0, -0.6)[1] < -0.02  # hip flexion: forward
    assert _displacement(anny_body, "lowerarm01.R", 0, 0.6)[2] > 0.02  # elbow flexion: hand up
    assert _displacement(anny_body, "upperleg01.R", 2, 0.4)[0] < -0.02  # R hip abduction: -x
    assert _displacement(anny_body, "upperleg01.L", 2, -0.4)[0] > 0.02  # L hip abduction: +x
