import json
import math
import subprocess
import sys

import numpy as np
import pytest

from slamstop import read_graph
from slamstop.cli import main
from slamstop.graph import manhattan_graph, write_graph


def _dense_log_t(g):
    lap = np.zeros((g.n_nodes, g.n_nodes))
    for a, b, w in zip(g.edge_i, g.edge_j, g.weights, strict=True):
        lap[a, a] += w
        lap[b, b] += w
        lap[a, b] -= w
        lap[b, a] -= w
    return np.linalg.slogdet(lap[1:, 1:])[1]


def test_dopt_json(tmp_path, capsys):
    g = manhattan_graph(150, seed=4)
    path = tmp_path / "g.g2o"
    write_graph(g, path)
    assert main(["dopt", str(path), "--json", "--exact"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"nodes", "edges", "log_spanning_trees", "d_opt_graph", "d_opt_fim"} <= set(out)
    assert (out["nodes"], out["edges"]) == (150, g.n_edges)
    log_t = _dense_log_t(g)
    assert out["log_spanning_trees"] == pytest.approx(log_t, rel=1e-10)
    assert out["d_opt_graph"] == pytest.approx(math.exp((math.log(150) + log_t) / 150), rel=1e-10)
    assert out["d_opt_fim"] > 0


def test_dopt_text(tmp_path, capsys, data_file):
    assert main(["dopt", str(data_file("posegraphs", "intel.g2o")), "--exact"]) == 0
    out = capsys.readouterr().out
    assert "nodes          943" in out and "loop closures  895" in out and "U / D-opt(FIM)" in out


def test_dopt_example(capsys):
    assert main(["dopt", "--example"]) == 0
    assert "built-in example" in capsys.readouterr().out


@pytest.mark.parametrize(
    "content,match",
    [
        (None, r"^slamstop dopt: error: .*missing\.g2o: no such file\n$"),
        ("", r"^slamstop dopt: error: .*bad\.g2o: no vertices or edges.*\n$"),
        ("VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 1\n", r"^slamstop dopt: error: .*bad\.g2o:2: EDGE_SE2 needs 11 values.*\n$"),
        (
            "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0 0\nVERTEX_SE2 2 0 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n",
            r"^slamstop dopt: error: .*bad\.g2o: the graph is disconnected: 2 components: \[0-1\].*\n$",
        ),
    ],
)
def test_dopt_bad_input_one_line_exit_2(tmp_path, capsys, content, match):
    path = tmp_path / ("missing.g2o" if content is None else "bad.g2o")
    if content is not None:
        path.write_text(content)
    assert main(["dopt", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert __import__("re").match(match, err)


def test_entry_point_exit_code_and_no_traceback(tmp_path):
    bad = tmp_path / "bad.g2o"
    bad.write_text("VERTEX_SE2 0 0 0\n")
    proc = subprocess.run([sys.executable, "-m", "slamstop", "dopt", str(bad)], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "bad.g2o:1" in proc.stderr


def test_written_graph_reads_back(tmp_path):
    g = manhattan_graph(30, seed=1)
    write_graph(g, tmp_path / "a.g2o")
    assert read_graph(tmp_path / "a.g2o").n_edges == g.n_edges
