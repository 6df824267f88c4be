import numpy as np
import pytest

from slamstop import FormatError, read_graph, write_graph
from slamstop.graph import manhattan_graph
from slamstop.graph.se2 import compose, inverse


def _same_graph(a, b):
    assert (a.n_nodes, a.n_edges) == (b.n_nodes, b.n_edges)
    np.testing.assert_array_equal(a.poses, b.poses)
    np.testing.assert_array_equal(a.edge_i, b.edge_i)
    np.testing.assert_array_equal(a.edge_j, b.edge_j)
    np.testing.assert_array_equal(a.measurements, b.measurements)
    np.testing.assert_array_equal(a.information, b.information)


@pytest.mark.parametrize("suffix", [".g2o", ".graph"])
def test_round_trip_is_exact(tmp_path, suffix):
    g = manhattan_graph(120, seed=3)
    rng = np.random.default_rng(0)
    info = g.information.copy()
    info[:, 0, 2] = info[:, 2, 0] = rng.uniform(-1, 1, g.n_edges)  # off-diagonals exercise the orders
    info[:, 1, 2] = info[:, 2, 1] = rng.uniform(-1, 1, g.n_edges)
    info[:, 0, 1] = info[:, 1, 0] = rng.uniform(-1, 1, g.n_edges)
    g = type(g).from_arrays(g.poses, g.edge_i, g.edge_j, g.measurements, info)
    path = tmp_path / f"graph{suffix}"
    write_graph(g, path)
    text = path.read_text()
    assert text.startswith("VERTEX_SE2" if suffix == ".g2o" else "VERTEX2")
    _same_graph(read_graph(path), g)


def test_toro_information_order(tmp_path):
    # TORO: EDGE2 i j dx dy dth Ixx Ixy Iyy Itt Ixt Iyt
    p = tmp_path / "t.graph"
    p.write_text("VERTEX2 0 0 0 0\nVERTEX2 1 1 0 0\nEDGE2 0 1 1 0 0 10 1 20 30 2 3\n")
    g = read_graph(p)
    np.testing.assert_array_equal(g.information[0], [[10, 1, 2], [1, 20, 3], [2, 3, 30]])
    # g2o: upper triangle row by row
    q = tmp_path / "t.g2o"
    q.write_text("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0 10 1 2 20 3 30\n")
    np.testing.assert_array_equal(read_graph(q).information[0], [[10, 1, 2], [1, 20, 3], [2, 3, 30]])


def test_edges_only_file_composes_odometry(tmp_path):
    p = tmp_path / "edges.g2o"
    info = "100 0 0 100 0 100"
    p.write_text(
        f"EDGE_SE2 0 1 1 0 0.5 {info}\n"
        f"EDGE_SE2 1 2 1 0 0.5 {info}\n"
        f"EDGE_SE2 3 2 -1 0 -0.5 {info}\n"  # stored backwards: 3 -> 2
        f"EDGE_SE2 0 3 9 9 0 {info}\n"  # a loop closure must not be used for the guess
    )
    g = read_graph(p)
    p1 = compose(np.zeros(3), [1, 0, 0.5])
    p2 = compose(p1, [1, 0, 0.5])
    p3 = compose(p2, inverse(np.array([-1.0, 0.0, -0.5])))  # the edge 3 -> 2 walked backwards
    np.testing.assert_allclose(g.poses, [np.zeros(3), p1, p2, p3], atol=1e-12)


def test_ids_are_sorted_and_remapped(tmp_path):
    p = tmp_path / "ids.g2o"
    p.write_text("VERTEX_SE2 10 1 0 0\nVERTEX_SE2 5 0 0 0\nEDGE_SE2 5 10 1 0 0 1 0 0 1 0 1\nFIX 5\n")
    g = read_graph(p)
    np.testing.assert_array_equal(g.poses[0], [0, 0, 0])
    assert (g.edge_i[0], g.edge_j[0]) == (0, 1)


E = "EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1"
V = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\n"


@pytest.mark.parametrize(
    "text,match",
    [
        (V + "EDGE_SE2 0 1 1 0 0 1 0 0 1\n", r"bad\.g2o:3: EDGE_SE2 needs 11 values"),
        ("VERTEX_SE2 0 0 0\n", r"bad\.g2o:1: VERTEX_SE2 needs 4 values"),
        (V + "EDGE_SE2 0 1 1 0 zero 1 0 0 1 0 1\n", r"bad\.g2o:3: expected a number, found 'zero'"),
        (V + "EDGE_SE2 0 x 1 0 0 1 0 0 1 0 1\n", r"bad\.g2o:3: expected an integer id"),
        (V + "VERTEX_XY 2 0 0\n", r"bad\.g2o:3: unknown tag 'VERTEX_XY'"),
        (V + "EDGE_SE2 0 1 1 0 0 1 0 0 -1 0 1\n", r"bad\.g2o:3: edge information is not positive definite"),
        (V + "EDGE_SE2 0 1 1 0 0 1 0 0 1 0 nan\n", r"bad\.g2o:3: edge information is not finite"),
        (V + "EDGE_SE2 0 1 nan 0 0 1 0 0 1 0 1\n", r"bad\.g2o:3: edge measurement is not finite"),
        (V + "EDGE_SE2 0 7 1 0 0 1 0 0 1 0 1\n",
         r"bad\.g2o:3: edge 0->7 names vertex 7, which the file does not define"),
        (V + "VERTEX_SE2 1 0 0 0\n", r"bad\.g2o:3: vertex 1 defined twice \(first on line 2\)"),
        ("VERTEX_SE2 0 0 inf 0\n", r"bad\.g2o:1: vertex 0 pose is not finite"),
        (V + "EDGE_SE2 1 1 1 0 0 1 0 0 1 0 1\n", r"bad\.g2o:3: edge 1->1 joins a vertex to itself"),
        ("# only a comment\n\n", r"bad\.g2o: no vertices or edges"),
        (V + "EDGE2 0 1 1 0 0 1 0 1 1 0 0\n", r"bad\.g2o: mixes g2o"),
    ],
)
def test_format_errors_name_file_and_line(tmp_path, text, match):
    p = tmp_path / "bad.g2o"
    p.write_text(text)
    with pytest.raises(FormatError, match=match):
        read_graph(p)


def test_missing_file(tmp_path):
    with pytest.raises(FormatError, match=r"nope\.g2o: no such file"):
        read_graph(tmp_path / "nope.g2o")


def test_write_is_atomic_on_error(tmp_path):
    g = manhattan_graph(10, seed=0)
    with pytest.raises(FormatError, match="unknown pose-graph format"):
        write_graph(g, tmp_path / "x.g2o", format="yaml")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "name,nodes,edges,loops",
    [("intel.g2o", 943, 1837, 895), ("manhattanOlson3500.g2o", 3500, 5598, 2099), ("CSAIL.g2o", 1045, 1172, 128)],
)
def test_reads_the_standard_pose_graphs(data_file, name, nodes, edges, loops):
    g = read_graph(data_file("posegraphs", name))
    assert (g.n_nodes, g.n_edges, g.n_loop_closures) == (nodes, edges, loops)


def test_csail_initial_guess_is_the_odometry_chain(data_file):
    g = read_graph(data_file("posegraphs", "CSAIL.g2o"))
    odo = np.flatnonzero(g.edge_j - g.edge_i == 1)
    pose = np.zeros(3)
    for k in odo[:50]:
        pose = compose(pose, g.measurements[k])
    np.testing.assert_allclose(g.poses[50], pose, atol=1e-9)
