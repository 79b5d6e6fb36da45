import numpy as np
import pytest

from flexgrasp.geometry.graph import batched_components


def _chain(n):
    return np.stack([np.arange(n - 1), np.arange(1, n)], 1)


def test_constructed_cases():
    edges = _chain(10)
    keep = np.ones((4, 10), dtype=bool)
    keep[1, 4] = False  # cut in the middle: 0-3 and 5-9
    keep[2, [2, 6]] = False  # three pieces: 0-1, 3-5, 7-9
    keep[3, :] = False  # nothing left
    labels, largest = batched_components(edges, keep)
    n_comp = [len(np.unique(lab[lab >= 0])) for lab in labels]
    assert n_comp == [1, 2, 3, 0]
    assert largest[0].all()
    assert largest[1].tolist() == [False] * 5 + [True] * 5
    assert largest[2].sum() == 3 and not largest[2, [0, 1]].any()
    assert not largest[3].any()
    assert (labels[1, 4] == -1) and (labels[3] == -1).all()


def test_two_limbs_through_a_wall():
    # a "body": torso 0-4, arm 5-9 attached at 2; the wall removes vertices 6 and 7
    edges = np.vstack([_chain(5), [[2, 5]], _chain(5) + 5])
    keep = np.ones((1, 10), dtype=bool)
    keep[0, [6, 7]] = False
    _, largest = batched_components(edges, keep)
    assert largest[0].tolist() == [True] * 6 + [False] * 4


def test_many_bodies_match_one_at_a_time():
    rng = np.random.default_rng(0)
    edges = np.unique(np.sort(rng.integers(0, 60, (150, 2)), 1), axis=0)
    edges = edges[edges[:, 0] != edges[:, 1]]
    keep = rng.random((50, 60)) > 0.3
    labels, largest = batched_components(edges, keep)
    for b in range(0, 50, 7):
        l1, g1 = batched_components(edges, keep[b : b + 1])
        assert np.array_equal(g1[0], largest[b])
        assert len(np.unique(l1[0][l1[0] >= 0])) == len(np.unique(labels[b][labels[b] >= 0]))


def test_components_kernel_matches_scipy():
    from flexgrasp.geometry.graph import largest_components

    rng = np.random.default_rng(1)
    edges = np.unique(np.sort(rng.integers(0, 80, (200, 2)), 1), axis=0)
    edges = edges[edges[:, 0] != edges[:, 1]]
    for p_removed in (0.05, 0.3, 0.7):
        keep = rng.random((300, 80)) > p_removed
        keep[0] = False  # a copy with nothing left
        _, expected = batched_components(edges, keep)
        assert np.array_equal(largest_components(edges, keep), expected)
    # ties between equal components go to the one holding the lowest vertex, in both
    keep = np.ones((1, 10), dtype=bool)
    keep[0, 4] = False
    halves = np.stack([np.r_[0:3, 5:8], np.r_[1:4, 6:9]], 1)
    _, expected = batched_components(halves, keep[:, :9])
    assert np.array_equal(largest_components(halves, keep[:, :9]), expected)
    assert expected[0, :4].all() and not expected[0, 5:].any()
    # a connected mesh-like graph (a 12 x 12 grid) cut by removed bands and blobs, as bodies
    # passing through boards are
    ij = np.arange(144).reshape(12, 12)
    across = np.stack([ij[:, :-1], ij[:, 1:]], -1).reshape(-1, 2)
    down = np.stack([ij[:-1], ij[1:]], -1).reshape(-1, 2)
    grid = rng.permutation(np.concatenate([across, down]))
    keep = rng.random((200, 144)) > 0.15
    keep[:50, 60:72] = False  # a band across: two halves
    _, expected = batched_components(grid, keep)
    assert np.array_equal(largest_components(grid, keep), expected)


def test_components_refuse_edges_beyond_the_vertices():
    from flexgrasp.geometry.graph import largest_components
    from flexgrasp.geometry.warp_kernels import warp_available

    if not warp_available():
        pytest.skip("the check belongs to the Warp kernel's adjacency")
    with pytest.raises(ValueError, match="outside 0..4"):
        largest_components(np.array([[0, 1], [3, 9]]), np.ones((2, 5), dtype=bool))
