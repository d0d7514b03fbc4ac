"""Route arc-length queries against hand-computed values."""

import numpy as np
import pytest

from scannav.world.route import Route

PTS = np.array([[0, 0, 1], [4, 0, 1], [4, 3, 1], [4, 3, 4]], dtype=float)


def test_length_and_point_at():
    r = Route(PTS)
    assert r.length_m == pytest.approx(10.0)
    np.testing.assert_allclose(r.point_at(2.0), [2, 0, 1])
    np.testing.assert_allclose(r.point_at(5.5), [4, 1.5, 1])
    np.testing.assert_allclose(r.point_at(8.0), [4, 3, 2])
    np.testing.assert_allclose(r.point_at(99.0), [4, 3, 4])  # clipped


def test_project_nearest_point():
    r = Route(PTS)
    assert r.project(np.array([1.0, 0.4, 1.2])) == pytest.approx(1.0)
    np.testing.assert_allclose(r.project(np.array([[3.0, 2.0, 1.0], [-5, 0, 1]])), [6.0, 0.0])


def test_heading_vertical_segment_inherits():
    r = Route(PTS)
    assert r.heading_at(1.0) == pytest.approx(0.0)
    assert r.heading_at(5.0) == pytest.approx(np.pi / 2)
    assert r.heading_at(9.0) == pytest.approx(np.pi / 2)  # vertical climb keeps the last horizontal heading


def test_bad_route():
    with pytest.raises(ValueError, match="shape"):
        Route(np.zeros((1, 3)))
    with pytest.raises(ValueError, match="repeated"):
        Route(np.array([[0, 0, 0], [0, 0, 0.0]]))
