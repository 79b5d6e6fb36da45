"""Choosing priors from the configuration: released files with SMPL-X, clear errors."""

import pytest
import torch

from flexgrasp.config import Config
from flexgrasp.errors import ConfigError
from flexgrasp.models import load_body_model
from flexgrasp.priors import load_priors
from tests.synthetic_files import (
    write_grabnet,
    write_mano_pkl,
    write_mano_smplx_ids,
    write_pgp,
    write_smplx_npz,
    write_vposer_v2,
)


def test_released_priors_load_for_smplx(tmp_path, monkeypatch):
    write_smplx_npz(tmp_path / "SMPLX_NEUTRAL.npz")
    write_mano_pkl(tmp_path / "MANO_RIGHT.pkl")
    write_mano_smplx_ids(tmp_path / "ids.pkl")
    monkeypatch.setenv("FLEXGRASP_PGP_PATH", str(write_pgp(tmp_path / "pgp.pth")))
    cfg = Config().with_overrides(
        [
            "models.backend=smplx",
            f"models.smplx_path={tmp_path}",
            f"models.mano_path={tmp_path / 'MANO_RIGHT.pkl'}",
            f"models.mano_smplx_ids_path={tmp_path / 'ids.pkl'}",
            f"priors.vposer_path={write_vposer_v2(tmp_path / 'vposer')}",
            f"priors.grabnet_path={write_grabnet(tmp_path / 'grabnet')}",
        ]
    )
    body = load_body_model(cfg.models)
    pose_prior, pgp, grasp = load_priors(cfg, body)
    pose = pose_prior.decode(torch.zeros(2, 32))
    assert pose.shape == (2, body.num_body_joints, 3)
    assert pgp(pose).pitch.shape == (2,)
    assert grasp.hand.num_joints == len(body.hand_joint_names)
    # a whole (tiny) search runs on SMPL-X + MANO, finishing steps included, and saves the
    # parameters in smplx.create()'s own convention beside the interface's
    from flexgrasp.scene import DEMO_SCENE
    from flexgrasp.search import grasp as run_grasp

    small = cfg.with_overrides(
        [
            "search.latents=6",
            "search.iters=4",
            "search.prune_iters=[]",
            "search.keep=2",
            "geometry.sdf_voxel_m=0.03",
            "search.reach_steps=3",
            "search.contact_steps=3",
        ]
    )
    result = run_grasp(DEMO_SCENE, small)
    assert len(result) == 2 and result.arrays["smplx_transl"].shape == (2, 3)
    assert result.arrays["smplx_body_pose"].shape == (2, 63)
    assert {"reach_s", "contact_s"} <= set(result.info["timings"])


def test_missing_released_priors_are_named(tmp_path):
    cfg = Config().with_overrides(["models.backend=smplx"])
    with pytest.raises(ConfigError, match="priors.vposer_path"):
        load_priors(cfg, _FakeBody())


def test_released_priors_refused_with_anny(anny_body):
    cfg = Config().with_overrides(["priors.vposer_path=/somewhere"])
    with pytest.raises(ConfigError, match="backend=smplx"):
        load_priors(cfg, anny_body)


class _FakeBody:
    def make_hand_model(self):
        return None
