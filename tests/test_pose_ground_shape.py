"""The pose-ground prior's shape correction: zero at the mean adult, applied to other anny
shapes by the search and the pose-prior evaluation, trained by its own command."""

import dataclasses

import pytest
import torch

from flexgrasp.config import MEAN_ADULT_PHENOTYPE, Config
from flexgrasp.data import POSE_GROUND_FILE, POSE_GROUND_SHAPE_FILE, POSE_PRIOR_FILE
from flexgrasp.priors import anny_pose_ground
from flexgrasp.priors.pose_ground import (
    SHAPE_KEYS,
    PoseGroundMLP,
    ShapeCorrectionMLP,
    ShapedPoseGround,
    sliders_of,
)
from flexgrasp.priors.vposer import PoseVAE
from flexgrasp.train.pose_ground_shape import (
    ShapeCorrectionTraining,
    fit_correction,
    stood_samples,
    training_shapes,
)

CHILD = {**MEAN_ADULT_PHENOTYPE, "age": 0.3, "height": 0.5}


@pytest.fixture(scope="module")
def base():
    return PoseGroundMLP.from_file(POSE_GROUND_FILE)


def _poses(n: int, seed: int = 0) -> torch.Tensor:
    return 0.3 * torch.randn(n, 33, 3, generator=torch.Generator().manual_seed(seed))


def test_the_correction_vanishes_at_the_mean_adult(base):
    torch.manual_seed(0)
    correction = ShapeCorrectionMLP(33, MEAN_ADULT_PHENOTYPE)  # random weights
    pose = _poses(8)
    assert torch.equal(correction(pose, sliders_of(MEAN_ADULT_PHENOTYPE)[None]), torch.zeros(8, 3))
    at_mean = ShapedPoseGround(base, correction, MEAN_ADULT_PHENOTYPE)(pose)
    assert torch.equal(at_mean.pitch, base(pose).pitch)
    # another shape moves the prediction
    assert not torch.allclose(ShapedPoseGround(base, correction, CHILD)(pose).pitch, at_mean.pitch)


def test_the_shipped_prior_is_wrapped_only_off_the_mean_adult(base):
    assert isinstance(anny_pose_ground(MEAN_ADULT_PHENOTYPE), PoseGroundMLP)
    shaped = anny_pose_ground(CHILD)
    assert isinstance(shaped, ShapedPoseGround)
    assert shaped.correction.meta["seed"] == 0  # trained by `flexgrasp train pose-ground-shape`
    with pytest.raises(ValueError, match="lacks the sliders"):
        sliders_of({"age": 0.5})


def test_the_search_loads_the_shaped_prior_for_a_child():
    from flexgrasp.models import load_body_model
    from flexgrasp.priors import load_priors

    cfg = Config()
    cfg.set("body.age_years", 6.0, "test")
    body = load_body_model(cfg.models, cfg.body)
    _, ground, _ = load_priors(cfg, body)
    assert isinstance(ground, ShapedPoseGround)
    assert torch.equal(ground.sliders[0], sliders_of(body.phenotype))


def test_file_round_trip(tmp_path):
    torch.manual_seed(1)
    model = ShapeCorrectionMLP(33, MEAN_ADULT_PHENOTYPE, hidden=16)
    model.to_file(tmp_path / "c.pt", seed=3)
    again = ShapeCorrectionMLP.from_file(tmp_path / "c.pt")
    pose, s = _poses(4), sliders_of(CHILD)[None]
    assert torch.equal(model(pose, s), again(pose, s)) and again.meta["seed"] == 3
    with pytest.raises(Exception, match="not a flexgrasp shape correction"):
        ShapeCorrectionMLP.from_file(POSE_GROUND_FILE)


def test_shapes_are_seeded_and_span_the_sliders():
    a, b = training_shapes(32, seed=0), training_shapes(32, seed=0)
    assert a == b and a != training_shapes(32, seed=1)
    for key in SHAPE_KEYS:
        values = [p[key] for p in a]
        assert 0.0 <= min(values) and max(values) <= 1.0 and max(values) - min(values) > 0.5


def test_the_fit_learns_a_shape_dependent_offset(base):
    """Targets = the base's prediction + a pitch offset that grows with the height slider: the
    fitted correction reproduces it, and is still zero at the mean adult."""
    n = 2048
    pose = _poses(n, seed=2)
    sliders = torch.rand(n, len(SHAPE_KEYS), generator=torch.Generator().manual_seed(3))
    g = base(pose)
    offset = 0.2 * (sliders[:, SHAPE_KEYS.index("height")] - MEAN_ADULT_PHENOTYPE["height"])
    data = {"pose": pose, "sliders": sliders, "pitch": g.pitch + offset}
    data |= {"roll": g.roll, "height": g.height}
    cfg = dataclasses.replace(ShapeCorrectionTraining(), epochs=40, hidden=64)
    model = fit_correction(base, data, cfg, log=lambda _: None)
    with torch.no_grad():
        err = (model(pose, sliders)[:, 0] - offset).abs().mean()
    assert err < 0.25 * offset.abs().mean(), (err, offset.abs().mean())


def test_stood_samples_give_floors_at_each_shape():
    vae = PoseVAE.from_file(POSE_PRIOR_FILE)
    cfg = dataclasses.replace(ShapeCorrectionTraining(), samples_per_shape=24)
    data = stood_samples(vae, [CHILD], cfg, log=lambda _: None)
    n = len(data["pose"])
    assert 12 <= n <= 24  # most prior samples stand
    assert torch.equal(data["sliders"], sliders_of(CHILD).expand(n, -1))
    assert data["height"].min() > 0.2 and data["pitch"].abs().max() < 1.6


def test_the_shipped_correction_file_exists():
    assert POSE_GROUND_SHAPE_FILE.is_file()
