"""The candidate utility: hypothetical graphs, expected loop closures, ranking."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from slamstop.errors import ConfigError
from slamstop.explore import ExploreConfig, MapView, UtilityModel, rank, resample_path
from slamstop.graph import PoseGraph, d_optimality, graph_d_optimality


def _line_graph(n: int = 31, spacing: float = 0.3) -> tuple[PoseGraph, list[np.ndarray], np.ndarray]:
    """Nodes along the x axis, scans = rings of points 1.5 m around each node."""
    g = PoseGraph()
    ang = np.linspace(-math.pi, math.pi, 72, endpoint=False)
    ring = 1.5 * np.column_stack([np.cos(ang), np.sin(ang)])
    pts = []
    for k in range(n):
        g.add_node((k * spacing, 0.0, 0.0))
        pts.append(ring + [k * spacing, 0.0])  # noqa: RUF005 (numpy: a shift, not a concatenation)
        if k:
            g.add_edge(k - 1, k, (spacing, 0.0, 0.0), np.diag([400.0, 400.0, 900.0]))
    travel = spacing * np.arange(n)
    return g, pts, travel


def _view(known_box: tuple[float, float, float, float] | None = None) -> MapView:
    res = 0.05
    shape = (600, 600)  # 30 x 30 m, origin (-10, -10)
    known = np.ones(shape, dtype=bool)
    if known_box is not None:
        x0, x1, y0, y1 = known_box
        r, c = np.mgrid[0:shape[0], 0:shape[1]]
        x = -10 + (c + 0.5) * res
        y = -10 + (r + 0.5) * res
        known = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
    return MapView(known.copy(), np.zeros(shape, dtype=bool), known, res, (-10.0, -10.0))


ODO = np.diag([1.0 / 0.14**2, 1.0 / 0.14**2, 1.0 / 0.1**2])


def _model(view: MapView, cfg: ExploreConfig | None = None) -> UtilityModel:
    g, pts, travel = _line_graph()
    return UtilityModel(g, pts, travel, float(travel[-1]), view, node_spacing=0.3, loop_exclude_distance=6.0,
                        odometry_info=ODO, fov=math.pi, max_range=5.0,
                        config=cfg or ExploreConfig(min_overlap=0.3, closure_radius=1.0))


def _straight(a: tuple[float, float], b: tuple[float, float], step: float = 0.05) -> np.ndarray:
    n = int(round(math.dist(a, b) / step))
    t = np.linspace(0.0, 1.0, n + 1)[:, None]
    return np.array(a) + t * (np.array(b) - np.array(a))


def test_loop_closing_candidate_beats_an_equally_long_one() -> None:
    m = _model(_view())
    back = _straight((9.0, 0.0), (3.0, 0.0))    # back along the old chain: closures
    away = _straight((9.0, 0.0), (9.0, 6.0))    # into open space, same length: none
    s_back, s_away = m.score([back, away])
    assert s_back.length == pytest.approx(s_away.length)
    assert s_back.candidate.weights == pytest.approx(s_away.candidate.weights)  # all known
    assert len(s_away.candidate.loop_closures) == 0
    lcs = s_back.candidate.loop_closures
    assert len(lcs) > 0
    # only old nodes more than 6 m of travel behind each new node are closed
    for j, i, w in lcs:
        assert m.node_travel[i] < m.travel + 0.3 * (j + 1) - 6.0
        assert 0 < w <= m.gamma_loop
    assert s_back.utility > s_away.utility
    assert rank([s_away, s_back]) == 1
    assert rank([s_back, s_away]) == 0


def test_utilities_equal_those_of_rebuilt_hypothetical_graphs() -> None:
    view = _view(known_box=(-2.0, 10.0, -2.0, 2.0))
    m = _model(view)
    paths = [_straight((9.0, 0.0), (3.0, 0.0)), _straight((9.0, 0.0), (9.0, 6.0)),
             _straight((9.0, 0.0), (5.0, 3.0)), _straight((9.0, 0.0), (9.1, 0.0))]
    scored = m.score(paths)
    gamma_odo = d_optimality(ODO)
    assert m.gamma_odo == pytest.approx(gamma_odo)
    assert m.gamma_match == pytest.approx(d_optimality(np.diag([400.0, 400.0, 900.0])))
    for p, s in zip(paths, scored, strict=True):
        pts, _ = resample_path(p, 0.3)
        c = s.candidate
        assert len(c.weights) == len(pts) and c.attach == 30
        # predicted weights from the known fraction, counted by brute force
        for (x, y), w in zip(pts, c.weights, strict=True):
            rc = view.cell_of(np.array([[x, y]]))[0]
            h = 30  # 1.5 m / 0.05
            win = view.known[max(rc[0] - h, 0):rc[0] + h + 1, max(rc[1] - h, 0):rc[1] + h + 1]
            f = win.sum() / (2 * h + 1) ** 2
            assert w == pytest.approx(gamma_odo + f * (m.gamma_match - gamma_odo), rel=1e-12)
        # rebuild the hypothetical graph: information w * I has D-optimality w
        g = m.graph.copy()
        prev = c.attach
        ids = []
        for (x, y), w in zip(pts, c.weights, strict=True):
            k = g.add_node((x, y, 0.0))
            g.add_edge(prev, k, (0.3, 0.0, 0.0), np.eye(3) * w)
            ids.append(k)
            prev = k
        for j, i, w in c.loop_closures:
            g.add_edge(i, ids[j], (0.0, 0.0, 0.0), np.eye(3) * w)
        assert s.utility == pytest.approx(graph_d_optimality(g), rel=1e-9)


@pytest.mark.parametrize("known_box", [None, (-2.0, 9.5, -0.2, 0.2)])
def test_per_metre_ranking(known_box) -> None:
    cfg = ExploreConfig(utility="per_metre", min_overlap=0.3, closure_radius=1.0)
    m = _model(_view(known_box), cfg)
    short, long_ = _straight((9.0, 0.0), (9.0, 1.0)), _straight((9.0, 0.0), (9.0, 3.0))
    s = m.score([short, long_])
    wants = []
    for sc in s:
        delta = math.log(sc.utility) - math.log(m.u_now)
        want = delta / sc.length if delta > 0 else delta * sc.length
        assert sc.score == pytest.approx(want, rel=1e-12)
        wants.append(want)
    assert rank(s) == int(np.argmax(wants))
    if known_box is None:
        # scan-matched chains (all known) add information: gains, counted per metre
        assert all(sc.score > 0 for sc in s)
    else:
        # odometry-only chains into unknown space lower U: losses, the shorter one wins
        assert all(sc.score < 0 for sc in s) and rank(s) == 0


def test_overlap_and_line_of_sight() -> None:
    view = _view()
    occ = view.occupied.copy()
    occ[200:240, 250] = True  # a wall at x = 2.5 .. 2.55, y = 0 .. 2
    blocked = MapView(view.free & ~occ, occ, view.known, view.resolution, view.origin)
    m = _model(blocked)
    assert not m.line_of_sight(np.array([2.0, 1.0]), np.array([3.0, 1.0]))
    assert m.line_of_sight(np.array([2.0, -1.0]), np.array([3.0, -1.0]))
    # ring of node 0 seen from 1 m ahead of it, looking back: points with x < 1 in the half plane
    ov = m.overlap(0, np.array([1.0, 0.0]), math.pi)
    ring = m.node_points[0]
    d = ring - [1.0, 0.0]
    want = np.mean((np.hypot(*d.T) < 5.0) & (np.abs(np.arctan2(d[:, 1], -d[:, 0])) <= math.pi / 2))
    assert ov == pytest.approx(want)


def test_resample_path() -> None:
    p = _straight((0.0, 0.0), (1.0, 0.0))
    pts, heads = resample_path(p, 0.3)
    assert pts[:, 0] == pytest.approx([0.3, 0.6, 0.9])   # 0.1 left < half a spacing
    assert heads == pytest.approx([0.0, 0.0, 0.0])
    pts, _ = resample_path(_straight((0.0, 0.0), (0.0, 1.1)), 0.3)
    assert pts[:, 1] == pytest.approx([0.3, 0.6, 0.9, 1.1])
    pts, heads = resample_path(np.array([[0.0, 0.0], [0.0, 0.05]]), 0.3)
    assert pts == pytest.approx(np.array([[0.0, 0.05]])) and heads == pytest.approx([math.pi / 2])
    with pytest.raises(ConfigError, match="spacing"):
        resample_path(p, 0.0)
    with pytest.raises(ConfigError, match="empty"):
        resample_path(np.zeros((0, 2)), 0.3)


def test_model_errors() -> None:
    g, pts, travel = _line_graph()
    with pytest.raises(ConfigError, match="one entry per graph node"):
        UtilityModel(g, pts[:-1], travel, 9.0, _view(), node_spacing=0.3, loop_exclude_distance=6.0,
                     odometry_info=ODO, fov=math.pi, max_range=5.0)
    with pytest.raises(ConfigError, match="utility must be"):
        replace(ExploreConfig(), utility="best")


def test_odometry_information_is_the_front_ends_model() -> None:
    from slamstop.explore import odometry_information
    from slamstop.slam import GraphSlam

    slam = GraphSlam(np.linspace(-math.pi / 2, math.pi / 2, 10))
    info = odometry_information(slam, 0.3)
    cov = slam.odometry_covariance(np.array([0.3, 0.0, 0.0]))
    assert info @ cov == pytest.approx(np.eye(3))
    # more travel, less information
    assert d_optimality(odometry_information(slam, 0.6)) < d_optimality(info)


def test_local_weights_come_from_the_place() -> None:
    """With ``local_weights`` a new node's chain weight is the mean weight of the scan-matched
    edges at its old neighbours, and a closure with an old node that has closures takes their
    mean weight (brute force over the edges); where no old node is near, the medians."""
    g, pts, travel = _line_graph()
    weak = np.diag([100.0, 100.0, 300.0])
    g2 = PoseGraph()
    for k in range(g.n_nodes):
        g2.add_node(g.poses[k])
        if k:
            g2.add_edge(k - 1, k, (0.3, 0.0, 0.0), weak if k <= 15 else np.diag([400.0, 400.0, 900.0]))
    g2.add_edge(2, 12, (3.0, 0.0, 0.0), np.diag([50.0, 50.0, 90.0]))  # node 2's and 12's closure
    g2.add_edge(2, 14, (3.6, 0.0, 0.0), np.diag([70.0, 70.0, 110.0]))
    cfg = ExploreConfig(min_overlap=0.3, closure_radius=1.0, local_weights=True)
    m = UtilityModel(g2, pts, travel, float(travel[-1]), _view(), node_spacing=0.3, loop_exclude_distance=6.0,
                     odometry_info=ODO, fov=math.pi, max_range=5.0, config=cfg)
    plain = UtilityModel(g2, pts, travel, float(travel[-1]), _view(), node_spacing=0.3, loop_exclude_distance=6.0,
                         odometry_info=ODO, fov=math.pi, max_range=5.0, config=replace(cfg, local_weights=False))
    w, lc, ei, ej = g2.weights, g2.is_loop_closure, g2.edge_i, g2.edge_j

    def node_mean(i: int, closures: bool) -> float:
        at = [w[e] for e in range(len(w)) if lc[e] == closures and i in (ei[e], ej[e])]
        return float(np.mean(at)) if at else math.nan

    back = _straight((9.05, 0.1), (0.35, 0.1))  # back along the whole chain (no ties among neighbours)
    away = _straight((9.05, 0.1), (9.05, 6.0))  # leaves the chain: no old node within 1 m at the end
    s_back, s_away = m.score([back, away])
    for path, s in ((back, s_back), (away, s_away)):
        p, _ = resample_path(path, 0.3)
        for (x, y), wk in zip(p, s.candidate.weights, strict=True):
            d = np.hypot(g2.poses[:, 0] - x, g2.poses[:, 1] - y)
            near = [i for i in np.argsort(d, kind="stable")[:4] if d[i] <= 1.0]
            want = float(np.mean([node_mean(i, False) for i in near])) if near else m.gamma_match
            assert wk == pytest.approx(want, rel=1e-9)  # all known: f = 1
    assert s_back.candidate.weights[-1] < 0.5 * plain.gamma_match  # the weak half predicts weak edges
    assert s_away.candidate.weights[-1] == pytest.approx(m.gamma_match)
    p_back, h_back = resample_path(back, 0.3)
    closed = {i for _, i, _ in s_back.candidate.loop_closures}
    assert closed & {2, 12, 14} and closed - {2, 12, 14}  # nodes with closures and nodes without
    for j, i, wk in s_back.candidate.loop_closures:
        full = node_mean(i, True) if math.isfinite(node_mean(i, True)) else m.gamma_loop
        assert wk == pytest.approx(m.overlap(i, p_back[j], float(h_back[j])) * full, rel=1e-12)
    # with the option off, the same model as before: the medians everywhere
    s_plain = plain.score([back])[0]
    assert np.allclose(s_plain.candidate.weights, plain.gamma_match)
    assert all(wk <= plain.gamma_loop * (1 + 1e-12) for _, _, wk in s_plain.candidate.loop_closures)
