"""The pure-pursuit follower drives a unicycle to the goal within tolerance and limits."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from slamstop.errors import ConfigError
from slamstop.explore import PurePursuit


def _arc(pose: np.ndarray, v: float, w: float, dt: float) -> np.ndarray:
    x, y, th = pose
    if abs(w) < 1e-12:
        return np.array([x + v * dt * math.cos(th), y + v * dt * math.sin(th), th])
    r = v / w
    return np.array([x + r * (math.sin(th + w * dt) - math.sin(th)),
                     y - r * (math.cos(th + w * dt) - math.cos(th)), th + w * dt])


def _drive(path: np.ndarray, pose: np.ndarray, t_max: float = 200.0, dt: float = 0.05, **kw):
    f = PurePursuit(path, **kw)
    cmds = []
    track = [pose[:2].copy()]
    t = 0.0
    while not f.reached(pose) and t < t_max:
        v, w = f.command(pose)
        cmds.append((v, w))
        pose = _arc(pose, v, w, dt)
        track.append(pose[:2].copy())
        t += dt
    return f, pose, np.array(cmds), np.array(track), t


def _densify(corners: list[tuple[float, float]], step: float = 0.05) -> np.ndarray:
    pts = [np.array(corners[0], float)]
    for a, b in itertools.pairwise(corners):
        a, b = np.array(a, float), np.array(b, float)
        n = max(1, int(math.ceil(np.linalg.norm(b - a) / step)))
        pts.extend(a + (b - a) * k / n for k in range(1, n + 1))
    return np.array(pts)


@pytest.mark.parametrize("tol", [0.1, 0.2])
def test_reaches_goal_of_an_l_shaped_path_within_limits(tol: float) -> None:
    path = _densify([(0.0, 0.0), (3.0, 0.0), (3.0, 2.0)])
    f, pose, cmds, track, t = _drive(path, np.array([0.0, 0.0, 0.0]), goal_tolerance=tol)
    assert math.hypot(pose[0] - 3.0, pose[1] - 2.0) <= tol
    assert np.all(np.abs(cmds[:, 0]) <= 0.2 + 1e-12) and np.all(np.abs(cmds[:, 1]) <= 0.8 + 1e-12)
    assert np.all(cmds[:, 0] >= 0.0)
    # it stays near the path (corner cutting bounded by the look-ahead)
    d = np.min(np.hypot(track[:, None, 0] - path[None, :, 0], track[:, None, 1] - path[None, :, 1]), axis=1)
    assert d.max() < 0.35
    # and it is not slower than needed: 5 m at 0.2 m/s plus turning and slowing down
    assert t < 5.0 / 0.2 + 15.0
    assert f.command(pose) == (0.0, 0.0)


def test_turns_in_place_when_the_path_starts_behind() -> None:
    path = _densify([(0.0, 0.0), (-2.0, 0.0)])
    f = PurePursuit(path)
    v, w = f.command(np.array([0.0, 0.0, 0.0]))
    assert v == 0.0 and abs(w) == pytest.approx(0.8)
    _, pose, _, _, _ = _drive(path, np.array([0.0, 0.0, 0.0]))
    assert math.hypot(pose[0] + 2.0, pose[1]) <= 0.2


def test_remaining_length_decreases_along_the_path() -> None:
    path = _densify([(0.0, 0.0), (2.0, 0.0)])
    f = PurePursuit(path)
    assert f.remaining(np.array([0.0, 0.0, 0.0])) == pytest.approx(2.0)
    assert f.remaining(np.array([1.0, 0.1, 0.0])) == pytest.approx(1.1)


def test_errors() -> None:
    with pytest.raises(ConfigError, match="empty path"):
        PurePursuit(np.zeros((0, 2)))
    with pytest.raises(ConfigError, match="lookahead"):
        PurePursuit(np.zeros((2, 2)), lookahead=0.0)


def test_nearest_path_point_ahead_equals_the_numpy_window_search() -> None:
    from slamstop.explore.follower import _nearest_ahead

    rng = np.random.default_rng(5)
    path = np.cumsum(rng.normal(0.0, 0.05, (400, 2)), axis=0)
    path[100:110] = path[100]  # repeated points: the first of equals wins
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
    for _ in range(500):
        i0 = int(rng.integers(0, len(path)))
        x, y = path[i0] + rng.normal(0.0, 0.3, 2)
        reach = float(rng.choice([0.0, 1.2, 50.0]))
        hi = max(int(np.searchsorted(cum, cum[i0] + reach, side="right")), i0 + 1)
        seg = path[i0:hi]
        want = i0 + int(np.argmin(np.hypot(seg[:, 0] - x, seg[:, 1] - y)))
        assert _nearest_ahead(path, cum, i0, reach, x, y) == want
    assert _nearest_ahead(path, cum, 100, 0.0, *path[100]) == 100
