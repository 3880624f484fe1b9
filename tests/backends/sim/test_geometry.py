"""Ray casting, clearance and rasterization against hand-computed values and a NumPy reference."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from amigo_env.state import Pose
from backends.sim.geometry import Geometry
from backends.sim.worlds import load_world


def reference_cast(
    segments: np.ndarray, origins: np.ndarray, angles: np.ndarray, max_range: float
) -> tuple[np.ndarray, np.ndarray]:
    """Every ray against every segment, as plain array maths."""
    d = np.stack([np.cos(angles), np.sin(angles)], axis=1)[:, None, :]
    a = segments[None, :, :2] - origins[:, None, :]
    e = (segments[:, 2:] - segments[:, :2])[None, :, :]
    denom = d[..., 0] * e[..., 1] - d[..., 1] * e[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (a[..., 0] * e[..., 1] - a[..., 1] * e[..., 0]) / denom
        u = (a[..., 0] * d[..., 1] - a[..., 1] * d[..., 0]) / denom
    ok = (denom != 0) & (t > 1e-9) & (t < max_range) & (u >= 0) & (u <= 1)
    t = np.where(ok, t, np.inf)
    best = np.argmin(t, axis=1)
    rows = np.arange(len(angles))
    ranges = t[rows, best]
    lengths = np.hypot(e[0, :, 0], e[0, :, 1])
    cos_inc = np.abs(denom[rows, best]) / lengths[best]
    return ranges, np.where(np.isfinite(ranges), cos_inc, 0.0)


def random_segments(rng: np.random.Generator, n: int, size: float, length: float) -> np.ndarray:
    start = rng.uniform(0, size, (n, 2))
    return np.hstack([start, start + rng.uniform(-length, length, (n, 2))])


WALL = np.array([[1000.0, -500.0, 1000.0, 500.0]])


@pytest.mark.parametrize("use_index", [False, True])
def test_cast_hand_computed(use_index: bool) -> None:
    g = Geometry(WALL)
    angles = np.radians([0.0, 20.0, -20.0, 90.0, 180.0])
    ranges, cos_inc = g.cast(np.zeros(2), angles, 5000.0, use_index=use_index)
    expected = [1000.0, 1000.0 / math.cos(math.radians(20)), 1000.0 / math.cos(math.radians(20))]
    np.testing.assert_allclose(ranges[:3], expected, rtol=1e-12)
    np.testing.assert_allclose(
        cos_inc[:3], [1.0, math.cos(math.radians(20)), math.cos(math.radians(20))]
    )
    # Parallel to the wall and away from it: no hit.
    assert np.isinf(ranges[3:]).all() and (cos_inc[3:] == 0).all()


@pytest.mark.parametrize("use_index", [False, True])
def test_cast_end_points_max_range_and_origin_outside(use_index: bool) -> None:
    g = Geometry(WALL)
    # A ray through the wall's end point hits it; one just past it misses.
    ranges, _ = g.cast(np.zeros(2), np.array([math.atan2(500, 1000)]), 5000.0, use_index=use_index)
    assert ranges[0] == pytest.approx(math.hypot(1000, 500))
    ranges, _ = g.cast(np.zeros(2), np.array([math.atan2(501, 1000)]), 5000.0, use_index=use_index)
    assert np.isinf(ranges[0])
    # Beyond max_range: nothing.
    ranges, _ = g.cast(np.zeros(2), np.array([0.0]), 999.0, use_index=use_index)
    assert np.isinf(ranges[0])
    # An origin far outside the walls' bounds (and the index grid) still finds the wall.
    ranges, _ = g.cast(np.array([-3000.0, 0.0]), np.array([0.0]), 5000.0, use_index=use_index)
    assert ranges[0] == pytest.approx(4000.0)


def test_cast_from_a_wall_does_not_see_that_wall() -> None:
    g = Geometry(WALL)
    ranges, _ = g.cast(np.array([1000.0, 0.0]), np.array([0.0, math.pi]), 5000.0)
    assert np.isinf(ranges).all()


def test_cast_circles() -> None:
    g = Geometry(WALL)
    circles = np.array([[500.0, 0.0, 100.0], [0.0, 0.0, 300.0]])
    # The second circle contains the origin: it is not seen; the first is, before the wall.
    ranges, cos_inc = g.cast(np.zeros(2), np.array([0.0]), 5000.0, circles)
    assert ranges[0] == pytest.approx(400.0)
    assert cos_inc[0] == pytest.approx(1.0)
    # A ray grazing the circle at offset 60 mm: t = 500 - sqrt(100^2 - 60^2), |cos| = 0.8.
    angle = math.asin(60.0 / 500.0)
    ranges, cos_inc = g.cast(np.zeros(2), np.array([angle]), 5000.0, circles)
    tc = math.sqrt(500.0**2 - 60.0**2)
    assert ranges[0] == pytest.approx(tc - 80.0)
    assert cos_inc[0] == pytest.approx(0.8)
    # Skipping circle 0 for that ray lets it reach the wall.
    ranges, _ = g.cast(np.zeros(2), np.array([0.0]), 5000.0, circles, skip=np.array([0]))
    assert ranges[0] == pytest.approx(1000.0)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 120))
def test_cast_matches_reference(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    segments = random_segments(rng, n, 6000.0, 2000.0)
    g = Geometry(segments, cell_mm=float(rng.uniform(150, 1500)))
    origins = rng.uniform(-1000, 7000, (200, 2))
    angles = rng.uniform(-4, 4, 200)
    expected, expected_cos = reference_cast(g.segments, origins, angles, 4000.0)
    for use_index in (False, True):
        ranges, cos_inc = g.cast(origins, angles, 4000.0, use_index=use_index)
        np.testing.assert_allclose(ranges, expected, rtol=1e-9)
        np.testing.assert_allclose(cos_inc, expected_cos, rtol=1e-6, atol=1e-9)


def test_grid_index_matches_brute_force_on_a_big_map() -> None:
    rng = np.random.default_rng(7)
    # Axis-aligned walls on a 50 mm lattice: many rays pass exactly through cell corners and
    # along cell borders, the cases a grid walk gets wrong first.
    lattice = np.round(random_segments(rng, 3000, 60_000.0, 3000.0) / 50.0) * 50.0
    lattice[: len(lattice) // 2, 3] = lattice[: len(lattice) // 2, 1]
    lattice[len(lattice) // 2 :, 2] = lattice[len(lattice) // 2 :, 0]
    segments = np.vstack([lattice, random_segments(rng, 3000, 60_000.0, 3000.0)])
    g = Geometry(segments, cell_mm=500.0)
    assert g.use_index
    origins = np.round(rng.uniform(0, 60_000, (20_000, 2)) / 50.0) * 50.0
    angles = np.concatenate(
        [rng.uniform(-4, 4, 10_000), rng.integers(-4, 5, 10_000) * (math.pi / 4)]
    )
    grid_ranges, grid_cos = g.cast(origins, angles, 5000.0, use_index=True)
    brute_ranges, brute_cos = g.cast(origins, angles, 5000.0, use_index=False)
    np.testing.assert_array_equal(grid_ranges, brute_ranges)
    # Two walls crossing at the hit point may tie; their cosines may then differ.
    same = np.isclose(grid_cos, brute_cos)
    assert same.mean() > 0.999
    assert 0.3 < np.isfinite(grid_ranges).mean() < 1.0


def test_clearance() -> None:
    g = Geometry(np.array([[0.0, 0.0, 1000.0, 0.0], [2000.0, -500.0, 2000.0, 500.0]]))
    assert g.clearance((500.0, 300.0)) == pytest.approx(300.0)
    assert g.clearance((-300.0, -400.0)) == pytest.approx(500.0)  # nearest is the end point
    assert g.clearance((1800.0, 0.0)) == pytest.approx(200.0)
    rng = np.random.default_rng(3)
    segments = random_segments(rng, 50, 5000.0, 1000.0)
    g = Geometry(segments)
    points = rng.uniform(0, 5000, (100, 2))
    # Reference: dense samples along every segment overestimate the distance by < 1 mm.
    u = np.linspace(0, 1, 2001)[:, None, None]
    samples = segments[None, :, :2] + u * (segments[None, :, 2:] - segments[None, :, :2])
    samples = samples.reshape(-1, 2)
    dense = np.min(np.hypot(*(points[:, None, :] - samples[None, :, :]).transpose(2, 0, 1)), axis=1)
    got = g.clearances(points)
    assert np.all(got <= dense + 1e-9) and np.all(dense - got < 1.0)


def test_rasterize_box_and_diagonal() -> None:
    box = Geometry(
        np.array([[0, 0, 400, 0], [400, 0, 400, 300], [400, 300, 0, 300], [0, 300, 0, 0]])
    )
    image = box.rasterize(100.0)
    assert image.shape == (4, 5)  # walls on the far borders are inside the image
    expected = np.zeros((4, 5), bool)
    expected[[0, -1], :] = True
    expected[:, [0, -1]] = True
    np.testing.assert_array_equal(image, expected)
    rng = np.random.default_rng(11)
    segments = random_segments(rng, 30, 3000.0, 1500.0)
    g = Geometry(segments)
    xmin, ymin, _, _ = g.bounds
    cell = 70.0
    image = g.rasterize(cell)
    # Every point along every segment falls in a True cell, and no True cell is far from a wall.
    u = np.linspace(0, 1, 5001)[:, None, None]
    samples = (segments[None, :, :2] + u * (segments[None, :, 2:] - segments[None, :, :2])).reshape(
        -1, 2
    )
    cols = ((samples[:, 0] - xmin) // cell).astype(int)
    rows = ((samples[:, 1] - ymin) // cell).astype(int)
    assert image[rows, cols].all()
    r, c = np.nonzero(image)
    centres = np.column_stack([xmin + (c + 0.5) * cell, ymin + (r + 0.5) * cell])
    assert np.all(g.clearances(centres) <= cell * math.sqrt(0.5) + 1e-6)


def test_rasterize_with_bounds_clips() -> None:
    g = Geometry(np.array([[-1000.0, 50.0, 1000.0, 50.0]]))
    image = g.rasterize(100.0, bounds=(0.0, 0.0, 499.0, 299.0))
    assert image.shape == (3, 5)
    assert image[0].all() and not image[1:].any()


def test_bad_input() -> None:
    with pytest.raises(ValueError, match="shape"):
        Geometry(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="finite"):
        Geometry(np.array([[0.0, 0.0, np.nan, 1.0]]))
    g = Geometry(WALL)
    with pytest.raises(ValueError, match="origins"):
        g.cast(np.zeros((3, 2)), np.zeros(2), 100.0)
    with pytest.raises(ValueError, match="ray 1 is not finite"):
        g.cast(np.zeros(2), np.array([0.0, np.nan]), 100.0)
    with pytest.raises(ValueError, match="ray 0 is not finite"):
        g.cast(np.array([[np.inf, 0.0]]), np.zeros(1), 100.0)
    with pytest.raises(ValueError, match="max_range"):
        g.cast(np.zeros(2), np.zeros(2), -1.0)
    with pytest.raises(ValueError, match="cell_mm"):
        g.rasterize(0.0)
    with pytest.raises(ValueError, match="cell_mm"):
        Geometry(WALL, cell_mm=-5.0)
    with pytest.raises(ValueError, match="larger cell"):
        Geometry(WALL, cell_mm=0.001)
    with pytest.raises(ValueError, match="larger cell"):
        g.rasterize(1e-6)
    with pytest.raises(ValueError, match="point"):
        g.clearance((math.nan, 0.0))


def test_read_only_segments_bounds_and_empty() -> None:
    g = Geometry(np.array([[0.0, 0.0, 0.0, 0.0], [1.0, 2.0, 3.0, -4.0]]))
    assert len(g.segments) == 1  # the zero-length segment is dropped
    assert g.bounds == (1.0, -4.0, 3.0, 2.0)
    with pytest.raises(ValueError):
        g.segments[0, 0] = 5.0
    empty = Geometry(np.zeros((0, 4)))
    ranges, _ = empty.cast(np.zeros(2), np.zeros(3), 100.0, np.array([[50.0, 0.0, 10.0]]))
    np.testing.assert_allclose(ranges, 40.0)
    assert math.isinf(empty.clearance((0.0, 0.0)))


def test_room1_walls_around_the_start() -> None:
    world = load_world("room1")
    start: Pose = world.start_pose
    # Looking west from the start pose: the west wall at x = 0.
    ranges, cos_inc = world.geometry.cast(np.array([start.x, start.y]), np.array([math.pi]), 5000.0)
    assert ranges[0] == pytest.approx(start.x)
    assert cos_inc[0] == pytest.approx(1.0)


def test_clearance_with_index_matches_every_segment() -> None:
    rng = np.random.default_rng(21)
    g = Geometry(random_segments(rng, 4000, 50_000.0, 800.0), cell_mm=400.0)
    assert g.use_index
    # Points inside the map, on cell borders, and outside it (which skips the index).
    points = np.vstack(
        [rng.uniform(-2000, 52_000, (3000, 2)), np.round(rng.uniform(0, 50_000, (500, 2)), -2)]
    )
    with_index = g.clearances(points)
    g.use_index = False
    np.testing.assert_array_equal(with_index, g.clearances(points))
    # A sparse corner: the nearest wall many cells away is still found.
    sparse = Geometry(np.array([[0.0, 0.0, 10.0, 0.0], [20_000.0, 20_000.0, 20_010.0, 20_000.0]]))
    sparse_indexed = Geometry(sparse.segments, cell_mm=250.0)
    sparse_indexed.use_index = True
    assert sparse_indexed.clearance((3000.0, 4000.0)) == pytest.approx(math.hypot(2990.0, 4000.0))
