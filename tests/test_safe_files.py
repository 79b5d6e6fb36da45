"""Crafted model files whose unpickling would run code: every loader refuses them with an
error naming the file, and the code never runs (the marker file is never written)."""

import pickle
from pathlib import Path

import numpy as np
import pytest
import torch

from flexgrasp.errors import ModelFileError


class _Payload:
    """Unpickling it calls exec: it would write the marker file."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (exec, (f"open({str(self.marker)!r}, 'w').write('ran')",))


@pytest.fixture
def marker(tmp_path):
    path = tmp_path / "code_ran"
    yield path
    assert not path.exists(), "code from a crafted file ran"


def test_the_payload_does_run_when_unpickled_plainly(tmp_path):
    # the control: without the guards this file runs its code
    m = tmp_path / "control"
    pickle.loads(pickle.dumps(_Payload(m)))
    assert m.exists()


def test_torch_files_load_weights_only(tmp_path, marker):
    from flexgrasp.priors.pose_ground import PoseGroundMLP
    from flexgrasp.safe_files import load_torch_file

    evil = tmp_path / "pgp.pt"
    torch.save({"state_dict": {"w": torch.zeros(2)}, "meta": _Payload(marker)}, evil)
    with pytest.raises(ModelFileError, match="beyond weights") as err:
        load_torch_file(evil)
    assert str(evil) in str(err.value)
    with pytest.raises(ModelFileError, match="beyond weights"):
        PoseGroundMLP.from_file(evil)
    plain = tmp_path / "plain.pt"
    torch.save({"state_dict": {"w": torch.ones(2)}, "meta": {"seed": 0, "name": "x"}}, plain)
    assert load_torch_file(plain)["state_dict"]["w"].sum() == 2


@pytest.mark.parametrize("protocol", [2, 4])
def test_pkl_files_are_restricted(tmp_path, marker, protocol):
    from flexgrasp.models.smplx_model import ManoHand, load_mano_smplx_ids
    from flexgrasp.safe_files import check_pickle_file

    evil = tmp_path / "MANO_SMPLX_vertex_ids.pkl"
    evil.write_bytes(pickle.dumps({"right_hand": _Payload(marker)}, protocol=protocol))
    with pytest.raises(ModelFileError, match="not a loadable pickle") as err:
        load_mano_smplx_ids(evil)
    assert ".exec" in str(err.value) and str(evil) in str(err.value)  # (__)builtin(s)
    mano = tmp_path / "MANO_RIGHT.pkl"
    data = {"v_template": np.zeros((3, 3)), "x": _Payload(marker)}
    mano.write_bytes(pickle.dumps(data, protocol=protocol))
    with pytest.raises(ModelFileError, match=r"builtin\w*\.exec"):
        ManoHand(mano)  # refused before the smplx package unpickles it
    ok = tmp_path / "ok.pkl"
    ok.write_bytes(pickle.dumps({"a": np.arange(3), "b": [1, "x"]}, protocol=protocol))
    check_pickle_file(ok)


def test_npz_object_arrays_are_checked(tmp_path, marker):
    from flexgrasp.benchmark.replicagrasp import BenchmarkError, ReplicaGraspSet
    from flexgrasp.safe_files import check_npz_file

    folder = tmp_path / "bench"
    folder.mkdir()
    payload = np.empty(1, dtype=object)
    payload[0] = _Payload(marker)
    np.savez(folder / "dset_info.npz", key=payload)
    np.savez(folder / "receptacles.npz", table=np.zeros(3))
    with pytest.raises(ModelFileError, match="builtins.exec"):
        check_npz_file(folder / "dset_info.npz")
    with pytest.raises(BenchmarkError, match="builtins.exec"):
        ReplicaGraspSet(folder)
    fine = np.empty(2, dtype=object)
    fine[0], fine[1] = np.arange(3), {"a": 1.0}
    np.savez(tmp_path / "fine.npz", a=fine, b=np.ones(4))
    check_npz_file(tmp_path / "fine.npz")
