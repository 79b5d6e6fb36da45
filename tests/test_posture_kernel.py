"""The fused posture kernel (flexgrasp/search/posture_kernel.py) against the torch reference
(GraspProblem._posture_terms_reference: the functions of search/losses.py and posture.py):
the same eight terms and the same gradients, on searched bodies and on made-up ones that
reach the kernel's corner cases."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from flexgrasp.config import Config
from flexgrasp.geometry.warp_kernels import warp_available
from flexgrasp.search import flex
from flexgrasp.search.problem import GraspProblem, _Rows

pytestmark = pytest.mark.skipif(
    not warp_available(), reason="no Warp here: the reference is the only path"
)


@pytest.fixture(scope="module")
def problem(models, demo_scene):
    torch.manual_seed(0)
    return GraspProblem(demo_scene, models, Config().with_preset("fast"))


def _leaves(rows: _Rows, joints: torch.Tensor):
    """Leaf copies of what the posture terms read, and rows / joints built from them."""
    leaf = {
        "centres": rows.centres.detach().clone().requires_grad_(True),
        "floor": rows.floor.detach().clone().requires_grad_(True),
        "joints": joints.detach().clone().requires_grad_(True),
    }
    heels = None
    if rows.heels is not None:
        heels = [h.detach().clone().requires_grad_(True) for h in rows.heels]
        leaf |= {"heel_l": heels[0], "heel_r": heels[1]}
    return (
        leaf,
        dataclasses.replace(rows, centres=leaf["centres"], floor=leaf["floor"], heels=heels),
        leaf["joints"],
    )


def _terms_and_grads(problem, rows, joints, fused: bool):
    """Both paths take the bodies' rows as the search lays them out (vertex-major)."""
    leaf, r, j = _leaves(rows, joints)
    # the search hands the kernel vertex-major rows: transposed views of (n, B, 3) tensors
    r = dataclasses.replace(
        r,
        centres=r.centres.transpose(0, 1).contiguous().transpose(0, 1),
        floor=r.floor.transpose(0, 1).contiguous().transpose(0, 1),
        heels=None
        if r.heels is None
        else [h.transpose(0, 1).contiguous().transpose(0, 1) for h in r.heels],
    )
    of = problem._posture_terms_of if fused else problem._posture_terms_reference
    terms = of(r, j)
    # each term's own gradient: a term's error is not hidden by a larger one's scale
    grads = {}
    for name, value in terms.items():
        if not value.requires_grad:
            continue
        got = torch.autograd.grad(
            value.sum(), list(leaf.values()), retain_graph=True, allow_unused=True
        )
        grads[name] = {
            k: torch.zeros_like(v) if g is None else g
            for (k, v), g in zip(leaf.items(), got, strict=True)
        }
    return {k: v.detach() for k, v in terms.items()}, grads


def _assert_close(problem, rows, joints):
    fused = _terms_and_grads(problem, rows, joints, fused=True)
    ref = _terms_and_grads(problem, rows, joints, fused=False)
    for k in ref[0]:
        torch.testing.assert_close(fused[0][k], ref[0][k], rtol=1e-5, atol=1e-6, msg=k)
    for term, by_input in ref[1].items():
        for k, want in by_input.items():
            got = fused[1].get(term, {}).get(k, torch.zeros_like(want))
            scale = float(want.abs().max()) + 1e-3
            torch.testing.assert_close(
                got, want, rtol=1e-4, atol=1e-5 * scale, msg=f"d {term} / d {k}"
            )
    return fused, ref


def _captured(problem, full: bool, count: int = 32):
    """The rows and joints of ``count`` starting candidates as evaluate passes them."""
    got = {}
    of = GraspProblem._posture_terms_of

    def grab(self, rows, joints):
        got["rows"], got["joints"] = rows, joints
        return of(self, rows, joints)

    track = flex._track(problem)
    c = track.candidates().index(slice(0, count))
    GraspProblem._posture_terms_of = grab
    try:
        with torch.no_grad():
            problem.evaluate(c, full=full)
    finally:
        GraspProblem._posture_terms_of = of
    return got["rows"], got["joints"]


@pytest.mark.parametrize("full", [False, True])
@pytest.mark.parametrize("flat_feet", [False, True])
def test_the_kernel_gives_the_reference_terms_and_gradients(problem, full, flat_feet, monkeypatch):
    monkeypatch.setattr(problem, "flat_feet_reach", flat_feet)
    rows, joints = _captured(problem, full)
    fused, _ = _assert_close(problem, rows, joints)
    # the bodies exercise the terms: most of them cost something for some body
    active = [k for k, v in fused[0].items() if (v > 0).any()]
    assert {"free_arm", "balance", "effort", "crouch"} <= set(active)
    if not flat_feet:
        assert not fused[0]["flat_feet"].any()


def test_corner_cases_match_the_reference(problem, monkeypatch):
    """No contact at all (balance at its large constant, no gradient), contacts beyond the
    kernel's list of 512 (every point scanned), heels tied at their lowest vertex (the
    gradient shared), an arm of zero length."""
    monkeypatch.setattr(problem, "flat_feet_reach", True)
    rows, joints = _captured(problem, False, count=4)
    gen = torch.Generator().manual_seed(3)
    floor = rows.floor.detach().clone()
    floor[0, :, 2] += 0.5  # body 0: nothing within the band
    heels = [h.detach().clone() for h in rows.heels]
    heels[0][1, :, 2] = 0.05  # body 1: every left-heel vertex at one height, as the right's
    heels[1][1, :, 2] = 0.05
    joints = joints.detach().clone()
    sk = problem.body.skeleton
    joints[2, sk.joints["elbow.L"]] = joints[2, sk.joints["shoulder.L"]]  # body 2: no upper arm
    rows = dataclasses.replace(rows, floor=floor, heels=heels)
    fused, _ = _assert_close(problem, rows, joints)
    assert float(fused[0]["balance"][0]) == pytest.approx(1.02, abs=1e-6)
    # body 3 on a floor of 600 points that all touch (more than the kernel lists)
    many = torch.rand(4, 600, 3, generator=gen) * torch.tensor([0.6, 0.4, 0.015])
    rows = dataclasses.replace(
        rows,
        floor=many,
        height=torch.zeros(4, rows.height.shape[1]),
    )
    _assert_close(problem, rows, joints)


def test_a_search_step_matches_the_reference_total(problem):
    """The whole loss of a step, with its gradient into the latents, on both paths."""
    track = flex._track(problem)
    totals, grads = [], []
    for fused in (True, False):
        z = track.z.detach().clone().requires_grad_(True)
        track_z, track.z = track.z, z
        if not fused:
            saved = GraspProblem._posture_terms_of
            GraspProblem._posture_terms_of = GraspProblem._posture_terms_reference
        try:
            ev = problem.evaluate(track.candidates())
            ev.total.sum().backward()
        finally:
            track.z = track_z
            if not fused:
                GraspProblem._posture_terms_of = saved
        totals.append(ev.total.detach())
        grads.append(z.grad)
    torch.testing.assert_close(totals[0], totals[1], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(
        grads[0], grads[1], rtol=1e-3, atol=1e-4 * float(grads[1].abs().max())
    )
