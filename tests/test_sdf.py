import numpy as np
import pytest
import torch
import trimesh

import flexgrasp.geometry.sdf as sdf_module
from flexgrasp.geometry.sdf import ExactSDF, SDFGrid
from tests.conftest import cupboard_reference_sdf

MARGIN = 0.005


@pytest.fixture(scope="module")
def fields(cupboard_meshes):
    exact = ExactSDF(cupboard_meshes, margin_m=MARGIN)
    return exact, SDFGrid.from_exact(exact, voxel_m=0.01, padding_m=0.1)


def _points_near_surface(count=60_000, seed=0):
    rng = np.random.default_rng(seed)
    p = rng.uniform([-0.5, -0.3, -0.1], [0.5, 0.3, 1.9], size=(count * 8, 3))
    ref = cupboard_reference_sdf(p) - MARGIN
    keep = np.abs(ref) < 0.01
    return p[keep][:count], ref[keep][:count]


def test_sign_agreement_near_thin_walls(fields):
    exact, grid = fields
    p, ref = _points_near_surface()
    assert len(p) > 20_000
    sd_exact, _ = exact.query(p)
    sd_grid = grid(torch.tensor(p, dtype=torch.float32)).numpy()
    assert np.mean((sd_exact < 0) == (ref < 0)) >= 0.999
    assert np.mean((sd_grid < 0) == (ref < 0)) >= 0.999
    # values too, not only signs (reference exact outside the union of boxes)
    outside = ref > 0
    assert np.abs(sd_exact[outside] - ref[outside]).max() < 1e-6
    assert np.abs(sd_grid - ref).max() < 0.01


def test_margin_thickens_obstacles(cupboard_meshes):
    plain = ExactSDF(cupboard_meshes, margin_m=0.0)
    thick = ExactSDF(cupboard_meshes, margin_m=MARGIN)
    p = np.array([[0.0, 0.0, 0.614]])  # 4 mm above the middle shelf (top at 0.61)
    assert plain.query(p)[0][0] == pytest.approx(0.004, abs=1e-6)
    assert thick.query(p)[0][0] < 0


def test_far_points_outside_the_grid(fields):
    exact, grid = fields
    p = np.array([[3.0, 0.0, 0.9], [0.0, -2.0, 0.5], [0.0, 0.0, 3.0]])
    g = grid(torch.tensor(p, dtype=torch.float32)).numpy()
    e = exact.query(p)[0]
    assert (g > 0).all()
    assert np.allclose(g, e, rtol=0.05)


@pytest.mark.parametrize("which", ["exact", "grid"])
def test_gradients_match_finite_differences(fields, which):
    exact, grid = fields
    field = exact if which == "exact" else grid
    rng = np.random.default_rng(3)
    p = rng.uniform([-0.6, -0.5, -0.1], [0.6, 0.5, 1.9], size=(400, 3))
    p = p[np.abs(cupboard_reference_sdf(p)) > 0.03][:100]  # away from kinks and the band
    x = torch.tensor(
        p, dtype=torch.float64 if which == "exact" else torch.float32, requires_grad=True
    )
    field(x).sum().backward()
    h = 1e-4
    fd = np.zeros_like(p)
    for a in range(3):
        e = np.zeros(3)
        e[a] = h
        plus = field(torch.tensor(p + e, dtype=x.dtype)).detach().numpy()
        minus = field(torch.tensor(p - e, dtype=x.dtype)).detach().numpy()
        fd[:, a] = (plus - minus) / (2 * h)
    err = np.linalg.norm(x.grad.numpy() - fd, axis=1)
    assert np.median(err) < 1e-3 and np.mean(err < 0.05) > 0.95


def test_non_watertight_and_multi_part_sign():
    box = trimesh.creation.box(extents=(0.2, 0.2, 0.2))
    holed = trimesh.Trimesh(box.vertices, box.faces[2:], process=False)  # one side missing
    other = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    other.apply_translation((0.5, 0, 0))
    sdf = ExactSDF([holed, other], margin_m=0.0)
    inside = np.array([[0.0, 0.0, 0.0], [0.05, 0.05, -0.05], [0.5, 0.0, 0.0]])
    outside = np.array([[0.3, 0.0, 0.0], [0.0, 0.0, 0.5], [0.7, 0.0, 0.0]])
    assert (sdf.query(inside)[0] < 0).all()
    assert (sdf.query(outside)[0] > 0).all()


def test_grid_too_large_coarsens_with_warning(cupboard_meshes):
    exact = ExactSDF(cupboard_meshes, margin_m=MARGIN)
    with pytest.warns(UserWarning, match="voxels"):
        grid = SDFGrid.from_exact(exact, voxel_m=0.01, max_voxels=100_000)
    assert grid.voxel > 0.01 and grid.values.numel() <= 110_000


def test_fused_kernel_matches_torch_reference():
    """The Warp CPU kernel and the torch reference read the same values and gradients,
    inside the lattice, on its faces and far outside it."""
    from flexgrasp.geometry.sdf import _trilinear
    from flexgrasp.geometry.warp_kernels import trilinear_value_grad, warp_available

    if not warp_available():
        pytest.skip("warp is not importable here")
    gen = torch.Generator().manual_seed(0)
    grid = SDFGrid(torch.randn(9, 11, 13, generator=gen), np.array([-0.1, -0.2, 0.3]), 0.02)
    inside = torch.rand(2000, 3, generator=gen) * torch.tensor([0.24, 0.2, 0.16])
    outside = (torch.rand(2000, 3, generator=gen) - 0.5) * 2.0
    corners = torch.tensor([[0.0, 0.0, 0.0], [0.24, 0.2, 0.16], [0.24, 0.0, 0.1]])
    points = torch.cat([inside, outside, corners]) + grid.origin
    value, grad = trilinear_value_grad(grid.values[0, 0], grid.origin, grid.voxel, points)
    ref_value, ref_grad = _trilinear(grid, points)
    assert torch.allclose(value, ref_value, atol=1e-5)
    assert torch.allclose(grad, ref_grad, atol=1e-4)
    # split over the cores (large launches are): the same values bit for bit
    from flexgrasp.geometry import warp_kernels

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(warp_kernels, "_SPLIT_MIN", 100)
        split = trilinear_value_grad(grid.values[0, 0], grid.origin, grid.voxel, points)
    assert torch.equal(split[0], value) and torch.equal(split[1], grad)
    # 0.5 m beyond the +x face: the face's value plus the distance, gradient +x
    face = grid.origin + torch.tensor([0.24, 0.1, 0.08])
    far = face + torch.tensor([0.5, 0.0, 0.0])
    v, g = trilinear_value_grad(
        grid.values[0, 0], grid.origin, grid.voxel, torch.stack([face, far])
    )
    assert float(v[1] - v[0]) == pytest.approx(0.5, abs=1e-5)
    assert torch.allclose(g[1], torch.tensor([1.0, g[0, 1], g[0, 2]]))


def test_warp_keeps_stdout_clean():
    """Warp's banner and module-load lines must not reach the user's stdout (JSON output)."""
    import subprocess
    import sys

    code = (
        "import torch\n"
        "from flexgrasp.geometry.sdf import SDFGrid\n"
        "g = SDFGrid(torch.zeros(4, 4, 4), [0.0, 0.0, 0.0], 0.1)\n"
        "print(float(g(torch.full((1, 3), 0.15))[0]))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "0.0"


def _open_shelf() -> list[trimesh.Trimesh]:
    """A shelf unit of thin panels with an open front and one side panel missing its back
    face (not watertight), the kind of mesh furniture libraries ship."""
    sides = [((0.02, 0.4, 1.0), (x, 0.2, 0.5)) for x in (-0.4, 0.4)]
    panels = [*sides, ((0.8, 0.02, 1.0), (0.0, 0.4, 0.5))]
    panels += [((0.8, 0.4, 0.02), (0.0, 0.2, z)) for z in (0.01, 0.5, 0.99)]
    meshes = []
    for extents, centre in panels:
        box = trimesh.creation.box(extents=extents)
        box.apply_translation(centre)
        meshes.append(box)
    meshes[0] = trimesh.Trimesh(meshes[0].vertices, meshes[0].faces[2:], process=False)
    return meshes


def test_bvh_queries_match_libigl():
    """The prebuilt hierarchy (Warp) gives libigl's distances, closest points and
    winding-number signs, on a non-watertight multi-part mesh; non-finite points give NaN
    instead of crashing the tree walk."""
    import igl

    sdf = ExactSDF(_open_shelf(), margin_m=0.0)
    assert sdf.bvh is not None
    rng = np.random.default_rng(3)
    p = rng.uniform([-0.6, -0.3, -0.1], [0.6, 0.6, 1.1], (20_000, 3))
    sd, closest = sdf.query(p)
    dist, _, near, _ = igl.signed_distance(
        p, sdf.vertices, sdf.faces, sign_type=igl.SIGNED_DISTANCE_TYPE_UNSIGNED
    )
    inside = igl.fast_winding_number(sdf.vertices, sdf.faces, p) > 0.5
    assert np.abs(np.abs(sd) - dist).max() < 1e-5
    assert np.abs(closest - near).max() < 1e-4
    assert np.mean((sd < 0) == inside) > 0.999
    assert np.allclose(sdf.unsigned_distance(p), dist, atol=1e-5)
    bad = np.array([[np.nan, 0.0, 0.0], [np.inf, 0.0, 0.0], [0.0, 0.2, 0.5]])
    sd_bad, _ = sdf.query(bad)
    assert np.isnan(sd_bad[:2]).all() and np.isfinite(sd_bad[2])


def test_grid_band_on_open_furniture():
    """The grid's band (signs carried from the coarse samples where a free ball allows)
    agrees with the exact field near the surface of an open, non-watertight shelf unit."""
    sdf = ExactSDF(_open_shelf(), margin_m=MARGIN)
    grid = SDFGrid.from_exact(sdf, voxel_m=0.01, padding_m=0.1)
    rng = np.random.default_rng(4)
    p = rng.uniform([-0.6, -0.3, -0.1], [0.6, 0.6, 1.1], (200_000, 3))
    exact = sdf.query(p)[0]
    near = np.abs(exact) < 0.01
    assert near.sum() > 5_000
    g = grid(torch.tensor(p, dtype=torch.float32)).numpy()
    assert np.mean((g[near] < 0) == (exact[near] < 0)) > 0.995
    # interpolation errs by millimetres at the corners of 2 cm panels (as without the band)
    assert np.quantile(np.abs(g[near] - exact[near]), 0.99) < 0.005


def test_exact_refinement_takes_the_side_from_the_lattice():
    """Near the surface the grid reads exact distances; the side comes from a lattice corner
    whose free ball meets the point's, else from the winding number: the values equal the
    exact field's wherever the sides agree, and the sides agree almost everywhere."""
    sdf = ExactSDF(_open_shelf(), margin_m=MARGIN)
    grid = SDFGrid.from_exact(sdf, voxel_m=0.01, padding_m=0.1)
    if sdf.bvh is None:
        pytest.skip("warp is not importable here")
    rng = np.random.default_rng(5)
    p = torch.tensor(rng.uniform([-0.6, -0.3, -0.1], [0.6, 0.6, 1.1], (300_000, 3)))
    p = p.float()
    grid.refine_m, refine = 0.0, grid.refine_m  # the lattice alone finds the points to refine
    band = torch.nonzero(grid.value_and_grad(p)[0].abs() < refine).squeeze(1)
    grid.refine_m = refine
    assert len(band) > 2_000
    value, grad, winding = sdf.bvh.signed_distance_near_grid(
        p[band], grid.values[0, 0], grid.origin, grid.voxel, MARGIN
    )
    exact, exact_grad = sdf.value_and_grad(p[band].numpy())
    same_side = np.sign(value.numpy() + MARGIN) == np.sign(exact + MARGIN)
    assert same_side.mean() > 0.98
    assert np.abs(value.numpy() - exact)[same_side].max() < 1e-5
    assert np.abs(grad.numpy() - exact_grad)[same_side].max() < 1e-3
    assert winding < 0.2 * len(band)  # the lattice decided most sides
    # the grid's own refinement is this one
    assert torch.allclose(grid.value_and_grad(p[band])[0], value)
    # a bound on the closest-point search changes nothing, whether it holds (the grid's) or
    # fails for most points (searched again without it)
    for within in (0.05, 1e-4):
        bounded = sdf.bvh.signed_distance_near_grid(
            p[band], grid.values[0, 0], grid.origin, grid.voxel, MARGIN, within
        )
        assert torch.equal(bounded[0], value) and torch.equal(bounded[1], grad)


def test_grid_carries_winding_numbers_across_triangles(monkeypatch):
    """The grid's samples take the winding number of a sample near them plus the signed
    count of the triangles between (coarse samples from the even ones, band samples from
    their coarse sample): on closed panels the grid is bit for bit the one every sample's
    own winding number gives, from under half the winding numbers; on the open shelf (a
    panel missing a face) at most 1 in 10,000 samples takes another side."""
    from flexgrasp.geometry.warp_kernels import MeshBVH

    inside_at, winding = ExactSDF.inside_at, MeshBVH.winding
    band_values = sdf_module._band_values
    for meshes, closed in ((_cabinet(True), True), (_open_shelf(), False)):
        sdf = ExactSDF(meshes, margin_m=MARGIN)
        if sdf.bvh is None:
            pytest.skip("warp is not importable here")
        counted: list[int] = []  # the samples given their own winding numbers
        monkeypatch.setattr(
            ExactSDF, "inside_at", lambda s, p, d, n=counted: n.append(len(p)) or inside_at(s, p, d)
        )
        monkeypatch.setattr(
            MeshBVH, "winding", lambda s, p, n=counted: n.append(len(p)) or winding(s, p)
        )
        carried = SDFGrid.from_exact(sdf, voxel_m=0.01).values
        n_carried, counted[:] = sum(counted), []
        # every sample its own: the coarse samples queried, the band's unsure ones by inside_at
        monkeypatch.setattr(
            sdf_module, "_lattice_values", lambda s, p, shape: s.query(p)[0].reshape(shape)
        )
        monkeypatch.setattr(
            sdf_module, "_band_values", lambda s, p, q, g, anchors=None: band_values(s, p, q, g)
        )
        own_values = SDFGrid.from_exact(sdf, voxel_m=0.01).values
        monkeypatch.undo()
        # the band's own winding numbers and those of the coarse samples' queries
        n_own = sum(counted) + int(np.prod([np.ceil((k - 1) / 3) + 1 for k in own_values.shape]))
        # (the open shelf's samples lie on its faces' planes, or near its open face's rim)
        assert n_carried < (0.5 if closed else 0.9) * n_own
        # a sample differs only by its side, its distance its own: d - m against -d - m
        differ = carried != own_values
        assert torch.allclose((carried + own_values)[differ], torch.tensor(-2 * MARGIN), atol=1e-6)
        assert differ.sum().item() <= (0 if closed else 1e-4 * own_values.numel())


def test_bounded_distances_are_the_unbounded_ones():
    """A bound the closest point is within starts the search there: the same distances, bit
    for bit; a bound too small is searched again without it."""
    sdf = ExactSDF(_open_shelf(), margin_m=0.0)
    if sdf.bvh is None:
        pytest.skip("warp is not importable here")
    p = np.random.default_rng(4).uniform([-0.6, -0.3, -0.1], [0.6, 0.6, 1.1], (20_000, 3))
    d = sdf.bvh.distance(p)
    assert np.array_equal(sdf.bvh.distance(p, d * (1 + 1e-5) + 1e-6), d)
    assert np.array_equal(sdf.bvh.distance(p, np.full(len(p), 1e-3)), d)


def test_segment_crossings_give_the_jumps_of_the_winding_number():
    """w(end) = w(start) + the signed count of crossed triangles on closed meshes (to the fast
    winding number's error); a segment through an edge or lying in a face's plane is unsure;
    closed meshes have no rims, an open box has the rim of its missing face."""
    from flexgrasp.geometry.warp_kernels import CROSSING_UNSURE

    box = trimesh.creation.box(extents=(0.4, 0.4, 0.4))
    sdf = ExactSDF([box, trimesh.creation.icosphere(3, 0.3)], margin_m=0.0)
    if sdf.bvh is None or sdf.bvh.crossings(np.zeros((1, 3)), np.ones((1, 3))) is None:
        pytest.skip("warp cannot compute crossings here")
    rng = np.random.default_rng(2)
    a = rng.uniform(-0.5, 0.5, (50_000, 3))
    step = rng.normal(size=a.shape)
    b = a + step / np.linalg.norm(step, axis=1, keepdims=True) * rng.uniform(0, 0.1, (len(a), 1))
    count = sdf.bvh.crossings(a, b)
    sure = count != CROSSING_UNSURE
    assert sure.mean() > 0.999 and (count[sure] != 0).sum() > 1_000
    jump = sdf.bvh.winding(b)[sure] - sdf.bvh.winding(a)[sure]
    assert np.abs(jump - count[sure]).max() < 0.02
    # into the box through its face (+1), out (-1); along an edge of it and in its plane: unsure
    lone = ExactSDF(box, margin_m=0.0).bvh
    starts = np.array([[0.05, 0.02, 0.5], [0.0, 0.0, 0.0], [0.2, 0.2, 0.5], [-0.5, 0.2, 0.1]])
    ends = np.array([[0.05, 0.02, 0.1], [0.5, 0.1, 0.0], [0.2, 0.2, 0.1], [0.5, 0.2, 0.1]])
    assert lone.crossings(starts, ends).tolist() == [1, -1, CROSSING_UNSURE, CROSSING_UNSURE]
    # rims: none on closed meshes (vertices repeated per face merge by position), the four
    # edges of the missing face on an open box
    split = trimesh.Trimesh(box.vertices[box.faces].reshape(-1, 3), np.arange(36).reshape(12, 3))
    assert ExactSDF(split).rims[0] is None
    side = np.all(box.vertices[box.faces][:, :, 0] == -0.2, axis=1)  # the -x face's two
    open_box = trimesh.Trimesh(box.vertices, box.faces[~side], process=False)
    tree, spacing = ExactSDF(open_box).rims
    assert side.sum() == 2 and np.all(tree.data[:, 0] == -0.2)  # all on the missing face's rim
    assert np.all(np.abs(tree.data[:, 1:]).max(axis=1) == pytest.approx(0.2))  # its edges
    assert len(tree.data) >= 4 * 0.4 / spacing


def _cabinet(front: bool) -> list[trimesh.Trimesh]:
    """A 60 x 50 x 80 cm cabinet of 18 mm panels standing on legs; with or without a front."""
    w, d, h, t = 0.6, 0.5, 0.8, 0.018
    panels = [
        ((0, 0, 0.1), (w, d, t)),
        ((0, 0, 0.1 + h), (w, d, t)),
        ((-w / 2, 0, 0.1 + h / 2), (t, d, h)),
        ((w / 2, 0, 0.1 + h / 2), (t, d, h)),
        ((0, d / 2, 0.1 + h / 2), (w, t, h)),
    ] + ([((0, -d / 2, 0.1 + h / 2), (w, t, h))] if front else [])
    meshes = []
    for centre, extents in panels:
        m = trimesh.creation.box(extents=extents)
        m.apply_translation(centre)
        meshes.append(m)
    return meshes


def test_enclosed_pockets_become_solid_and_open_shelves_stay_free():
    probe = torch.tensor([[0.0, 0.0, 0.5], [0.0, -0.4, 0.5]])  # inside, in front
    closed = SDFGrid.from_exact(ExactSDF(_cabinet(True), margin_m=0.005), voxel_m=0.01)
    before = closed(probe).clone()
    volume = closed.fill_enclosed(keep_points=np.array([[2.0, 0.0, 0.5]]))
    after = closed(probe)
    assert 0.15 < volume < 0.25  # the cabinet's inside, less the panels
    assert before[0] > 0.2 and after[0] < -0.2  # the front is 25 cm away: the way out
    assert after[1] == pytest.approx(before[1])  # outside unchanged
    # an open front, or the object inside, leaves the pocket free
    open_front = SDFGrid.from_exact(ExactSDF(_cabinet(False), margin_m=0.005), voxel_m=0.01)
    assert open_front.fill_enclosed(keep_points=np.zeros((0, 3))) == 0.0
    kept = SDFGrid.from_exact(ExactSDF(_cabinet(True), margin_m=0.005), voxel_m=0.01)
    assert kept.fill_enclosed(keep_points=np.array([[0.1, 0.0, 0.5]])) == 0.0
    assert kept(probe)[0] > 0.2


def test_a_base_on_the_floor_pushes_a_foot_out_of_its_front_or_top_not_into_the_floor():
    """Inside a 10 cm base standing on the floor, the exact field points down to its bottom
    face (the floor contact undoes that); with the floor solid it points to the front near
    the front and up elsewhere, and nothing outside changes. A floor slab is the floor."""
    base = trimesh.creation.box((0.7, 0.7, 0.10))
    base.apply_translation([0.0, 0.35, 0.05])  # its front at y = 0
    floor = trimesh.creation.box((3.0, 3.0, 0.02))
    floor.apply_translation([0.0, 0.0, -0.01])
    probe = torch.tensor([[0.004, 0.156, 0.024], [0.004, 0.026, 0.034], [0.004, -0.2, 0.05]])
    for meshes in ([base], [base, floor]):
        grid = SDFGrid.from_exact(ExactSDF(meshes, margin_m=MARGIN), voxel_m=0.01)
        before = grid.values.clone()
        probe_before = grid.value_and_grad(probe)
        assert probe_before[1][0, 2] < -0.9  # down, to the bottom face
        assert grid.solid_floor() > 0
        assert torch.equal(grid.values[before >= 0], before[before >= 0])
        value, grad = grid.value_and_grad(probe)
        assert grad[0, 2] > 0.9 and value[0] < probe_before[0][0] - 0.03  # up: the top face
        assert grad[1, 1] < -0.9  # 2.6 cm behind the front: out of the front
        assert value[2] == pytest.approx(float(probe_before[0][2]))  # outside: unchanged
    # a hanging cabinet does not stand on the floor: nothing to change
    wall = trimesh.creation.box((0.6, 0.4, 0.6))
    wall.apply_translation([0.0, 0.2, 1.6])
    assert SDFGrid.from_exact(ExactSDF([wall], margin_m=MARGIN), voxel_m=0.01).solid_floor() == 0


def test_one_closed_body_takes_the_cheaper_pseudo_normal_sign():
    """``sign="auto"``: a closed, consistently wound object takes its sides from the
    pseudo-normal, as the winding number gives them; open meshes, several meshes and an
    object whose parts run through each other (GRAB's teapot) keep the winding number."""
    from flexgrasp.data.objects import load_object

    with pytest.raises(ValueError, match="sign"):
        ExactSDF([trimesh.creation.box()], sign="normal")
    mug = load_object("mug")
    fast, full = ExactSDF([mug], margin_m=0.0, sign="auto"), ExactSDF([mug], margin_m=0.0)
    if fast.bvh is None:
        pytest.skip("warp is not importable here")
    assert fast.normal_sign and not full.normal_sign
    rng = np.random.default_rng(6)
    p = mug.sample(5000, seed=1) + rng.normal(0, 0.01, (5000, 3))
    (sd_fast, near_fast), (sd_full, near_full) = fast.query(p), full.query(p)
    off = np.abs(sd_full) > 1e-4  # on the surface either side is right
    assert np.array_equal(sd_fast[off] < 0, sd_full[off] < 0)
    assert np.allclose(np.abs(sd_fast), np.abs(sd_full)) and np.allclose(near_fast, near_full)
    assert 0.2 < np.mean(sd_full < 0) < 0.8
    top = np.flatnonzero(mug.triangles_center[:, 2] > mug.bounds[1, 2] - 0.01)
    for kept in (
        [trimesh.Trimesh(mug.vertices, np.delete(mug.faces, top, axis=0))],  # open
        [mug, mug.copy().apply_translation([0.3, 0, 0])],  # two meshes
        [load_object("teapot")],  # closed, yet its pseudo-normal errs 2 cm out
    ):
        sdf = ExactSDF(kept, margin_m=0.0, sign="auto")
        assert sdf.bvh is not None and not sdf.normal_sign


def test_inside_at_gives_the_side_query_gives(monkeypatch):
    # an open box (its top face removed) in two overlapping parts, a margin, and points on
    # its faces, its vertices and in free space, off and on the holes' rim
    box = trimesh.creation.box((1, 1, 1))
    open_box = trimesh.Trimesh(box.vertices, box.faces[box.face_normals[:, 2] < 0.5])
    other = trimesh.creation.box((0.6, 0.6, 0.6))
    other.apply_translation((0.4, 0.1, 0.0))
    sdf = ExactSDF([open_box, other], margin_m=0.005)
    rng = np.random.default_rng(3)
    on_faces, _ = trimesh.sample.sample_surface(open_box, 500, seed=3)
    pts = np.concatenate([rng.uniform(-0.8, 0.8, (3000, 3)), on_faces, open_box.vertices])
    expected = sdf.query(pts)[0] + sdf.margin_m < 0
    assert 0 < expected.sum() < len(pts)
    dist = sdf.unsigned_distance(pts)
    assert np.array_equal(sdf.inside_at(pts, dist), expected)
    # a Warp without the winding number alone: the full query answers
    import flexgrasp.geometry.warp_kernels as kernels

    monkeypatch.setattr(kernels, "_winding_kernel", lambda: None)
    assert np.array_equal(sdf.inside_at(pts, dist), expected)


@pytest.mark.parametrize("n", [(11, 7, 5), (12, 9, 16), (4, 4, 4)])
def test_band_samples_are_those_of_the_whole_grid(n):
    """The band found from the coarse samples near the surface is the one a test of every
    fine sample finds: the same samples, in ascending order, with the same values."""
    rng = np.random.default_rng(0)
    n, factor, voxel = np.array(n), 3, 0.01
    cn = np.ceil((n - 1) / factor).astype(int) + 1
    coarse = rng.normal(0.0, 0.05, tuple(cn[::-1]))  # (z, y, x) signed distances, metres
    shape = tuple(n[::-1])
    near_q = [
        np.minimum(np.rint(np.arange(k) / factor).astype(np.int64), c - 1)
        for k, c in zip(shape, coarse.shape, strict=True)
    ]
    offset = [voxel * (np.arange(k) - q * factor) for k, q in zip(shape, near_q, strict=True)]
    q_sd = coarse[np.ix_(*near_q)]
    gap = np.sqrt(
        offset[0][:, None, None] ** 2
        + offset[1][None, :, None] ** 2
        + offset[2][None, None, :] ** 2
    )
    want = np.nonzero(np.abs(q_sd) - gap <= 3 * voxel)
    flat, got_q, got_gap = sdf_module._band_samples(coarse, n, factor, voxel, 3 * voxel)
    assert 0 < len(flat) < np.prod(n)
    np.testing.assert_array_equal(flat, np.ravel_multi_index(want, shape))
    np.testing.assert_array_equal(coarse.reshape(-1)[got_q], q_sd[want])
    np.testing.assert_array_equal(got_gap, gap[want])


def test_distance_transform_is_scipys():
    from scipy.ndimage import distance_transform_edt

    rng = np.random.default_rng(1)
    for mask in (
        rng.random((9, 14, 11)) > 0.03,
        np.ones((3, 4, 5), bool),
        np.zeros((2, 2, 2), bool),
    ):
        np.testing.assert_array_equal(
            sdf_module._distance_transform(mask), distance_transform_edt(mask)
        )


def _sheet(centre: np.ndarray, rotation: np.ndarray) -> tuple[trimesh.Trimesh, np.ndarray]:
    """A square sheet of no thickness (two triangles), 40 cm across, and its normal."""
    u, w = rotation[:, 1] * 0.2, rotation[:, 2] * 0.2
    corners = [centre - u - w, centre + u - w, centre + u + w, centre - u + w]
    return trimesh.Trimesh(corners, [[0, 1, 2], [0, 2, 3]], process=False), rotation[:, 0]


def _sheet_points_read_outside(voxel: float, centre: np.ndarray, rotation: np.ndarray) -> float:
    """The share of points within 0.9 margins of a sheet that the grid reads outside."""
    sheet, normal = _sheet(centre, rotation)
    exact = ExactSDF([sheet], margin_m=MARGIN)
    box = np.array([[-0.25, -0.25, 0.25], [0.25, 0.25, 0.75]])  # the lattice stays put
    grid = SDFGrid.from_exact(exact, voxel_m=voxel, padding_m=0.05, bounds=box)
    rng = np.random.default_rng(0)
    along = rng.uniform(-0.15, 0.15, (2, 3000))
    p = (
        centre
        + along[0][:, None] * rotation[:, 1]
        + along[1][:, None] * rotation[:, 2]
        + rng.uniform(-0.9, 0.9, 3000)[:, None] * MARGIN * normal
    )
    return float((grid(torch.tensor(p, dtype=torch.float32)).numpy() >= 0).mean())


def _sheet_placements(voxel: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Sheets facing x at offsets across a cell of the lattice (samples at x = -0.3 + k voxel),
    mid-cell among them, and a few tilted ones."""
    rng = np.random.default_rng(3)
    out = [
        (np.array([-0.3 + (round(0.3 / voxel) + f) * voxel, 0.0, 0.5]), np.eye(3))
        for f in np.linspace(0.3, 0.7, 9)
    ]
    for _ in range(4):
        r = trimesh.transformations.random_rotation_matrix(rng.random(3))[:3, :3]
        out.append((np.array([0.0, 0.0, 0.5]) + rng.uniform(0, voxel, 3), r))
    return out


@pytest.mark.parametrize("voxel", [0.01, 0.015, 0.02, 0.025])
def test_a_sheet_of_no_thickness_stays_solid_at_any_offset_in_its_cell(voxel):
    assert (
        SDFGrid(
            torch.zeros(2, 2, 2),
            np.zeros(3),
            0.01,
            exact=ExactSDF([_sheet(np.zeros(3), np.eye(3))[0]], margin_m=MARGIN),
        ).refine_band_m
        == 0.0025
    )
    for centre, rotation in _sheet_placements(voxel):
        assert _sheet_points_read_outside(voxel, centre, rotation) == 0.0


def test_without_the_widened_band_the_fast_presets_voxels_lose_sheets(monkeypatch):
    monkeypatch.setattr(sdf_module, "_SHEET_SLACK_M", -1.0)  # the band: refine_m alone
    worst = max(_sheet_points_read_outside(0.015, c, r) for c, r in _sheet_placements(0.015))
    assert worst > 0.3
