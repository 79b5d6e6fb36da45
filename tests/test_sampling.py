import numpy as np
import torch

from flexgrasp.geometry.sampling import farthest_point_sampling, fibonacci_sphere


def _reference_fps(points: np.ndarray, count: int) -> np.ndarray:
    """The definition, one (N, 3) pass a step, in float64 (in float32 its near-ties break
    otherwise)."""
    points = np.asarray(points, dtype=np.float64)
    chosen = [0]
    dist = np.linalg.norm(points - points[0], axis=1)
    for _ in range(1, count):
        chosen.append(int(np.argmax(dist)))
        dist = np.minimum(dist, np.linalg.norm(points - points[chosen[-1]], axis=1))
    return np.array(chosen)


def test_farthest_points_match_the_definition_on_the_body(anny_body):
    rest = anny_body(torch.zeros(1, anny_body.num_body_joints, 3)).vertices[0].numpy()
    assert np.array_equal(farthest_point_sampling(rest, 300), _reference_fps(rest, 300))
    square = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [0.5, 0.5, 0]], float)
    assert farthest_point_sampling(square, 3).tolist() == [0, 3, 1]  # ties: lowest index
    assert len(farthest_point_sampling(square, 10)) == 5


def test_sphere_directions_are_unit_and_spread():
    d = fibonacci_sphere(200)
    assert torch.allclose(d.norm(dim=1), torch.ones(200), atol=1e-6)
    assert d.mean(0).norm() < 0.02
