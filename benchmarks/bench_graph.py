"""Benchmark of the graph optimality core; writes the "## Graph optimality" and the
"## Graph optimality: revisit-heavy graphs" sections of docs/benchmarks.md.

    .venv/bin/python benchmarks/bench_graph.py --write docs/benchmarks.md
    .venv/bin/python benchmarks/bench_graph.py --only revisit --write docs/benchmarks.md

Everything is measured side by side in one run on this machine: log t(G) of freshly read
graphs (sparse, with exact chain contraction) against dense ``numpy.linalg.slogdet``, the
incremental tracker, and batched candidate evaluation against rebuilding each graph. The
revisit-heavy part compares the QDLDL path (every graph before CHOLMOD was added) with the default
path (CHOLMOD for large well-connected graphs) and dense slogdet, each call alternating with the
others so that a busy host slows all alike.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from slamstop.graph import (
    Candidate,
    SpanningTreeTracker,
    fim_d_optimality,
    graph_d_optimality,
    log_spanning_trees,
    log_t_candidates,
    manhattan_graph,
    read_graph,
    revisit_graph,
    write_graph,
)
from slamstop.graph.reduce import contract_low_degree
from slamstop.graph.spanning import log_t_from_edges
from slamstop.graph.sparse import available_backends, default_backend, reduced_laplacian

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "posegraphs"
from _docs import write_section  # noqa: E402  (benchmarks/ is on sys.path when run as a script)

SECTION = "## Graph optimality"
REVISIT_SECTION = "## Graph optimality: revisit-heavy graphs"


def best_of(fn, repeats: int) -> float:
    """Minimum wall time of ``repeats`` calls, in seconds."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def dense_log_t(g) -> float:
    n = g.n_nodes
    lap = np.zeros((n, n))
    np.add.at(lap, (g.edge_i, g.edge_i), g.weights)
    np.add.at(lap, (g.edge_j, g.edge_j), g.weights)
    np.add.at(lap, (g.edge_i, g.edge_j), -g.weights)
    np.add.at(lap, (g.edge_j, g.edge_i), -g.weights)
    return float(np.linalg.slogdet(lap[1:, 1:])[1])


def graphs(tmp: Path) -> list[tuple[str, object]]:
    out = []
    for name in ("intel.g2o", "manhattanOlson3500.g2o", "CSAIL.g2o"):
        if (DATA / name).exists():
            out.append((name, read_graph(DATA / name)))
    for n in (1_000, 10_000, 100_000):
        path = tmp / f"synthetic_{n}.g2o"
        write_graph(manhattan_graph(n, seed=0, loop_probability=0.3), path)
        out.append((f"synthetic {n:.0e} (Manhattan, seed 0)", read_graph(path)))  # freshly read
    return out


def bench_log_t(rows: list[str], tmp: Path, dense_up_to: int) -> None:
    rows.append("### log t(G) of freshly read graphs\n")
    rows.append("| graph | n | edges | d = 2E/n | log t(G) sparse (ms) | dense slogdet (ms) | speed-up | U "
                "| D-opt(FIM) | U / FIM |")
    rows.append("|---|---|---|---|---|---|---|---|---|---|")
    for name, g in graphs(tmp):
        log_spanning_trees(g)  # JIT warm-up of the contraction on first use
        t_sparse = best_of(lambda g=g: log_spanning_trees(g), 7)
        value = log_spanning_trees(g)
        dense = speed = "—"
        if g.n_nodes <= dense_up_to:
            t_dense = best_of(lambda g=g: dense_log_t(g), 1)
            ref = dense_log_t(g)
            assert abs(ref - value) <= 1e-8 * abs(ref), (name, ref, value)
            dense, speed = f"{t_dense * 1e3:.0f}", f"{t_dense / t_sparse:.0f}x"
        u = graph_d_optimality(g)
        fim = fim_d_optimality(g) if g.n_nodes <= 20_000 else float("nan")
        ratio = f"{u / fim:.3f}" if math.isfinite(fim) else "—"
        fim_s = f"{fim:.1f}" if math.isfinite(fim) else "—"
        rows.append(
            f"| {name} | {g.n_nodes} | {g.n_edges} | {g.average_degree:.2f} | {t_sparse * 1e3:.2f} | {dense} | {speed} "
            f"| {u:.1f} | {fim_s} | {ratio} |"
        )
        print(rows[-1], flush=True)
    rows.append("")


def bench_tracker(rows: list[str], n: int) -> None:
    g = manhattan_graph(n, seed=0, loop_probability=0.3)
    ei, ej, w = g.edge_i.tolist(), g.edge_j.tolist(), g.weights.tolist()
    tracker = SpanningTreeTracker()
    t0 = time.perf_counter()
    t_last = None
    for a, b, x in zip(ei, ej, w, strict=True):
        if b == tracker.n_nodes:
            tracker.add_node(a, x)
            if tracker.n_nodes == n - 1000:
                t_last = time.perf_counter()
        else:
            tracker.add_edge(a, b, x)
    t1 = time.perf_counter()
    full = log_spanning_trees(g)
    rel = abs(tracker.log_t - full) / abs(full)
    # the alternative: recompute log t(G) from scratch after every node (sampled at n)
    t_full = best_of(lambda: log_spanning_trees(g), 5)
    rows.append("### Incremental tracker\n")
    rows.append("| n | loop closures | mean per node, 0..n (ms) | mean per node, last 1000 (ms) "
                "| full recompute at n (ms) | refactorisations | rel. error vs full |")
    rows.append("|---|---|---|---|---|---|---|")
    rows.append(
        f"| {n} | {g.n_loop_closures} | {(t1 - t0) / n * 1e3:.3f} | {(t1 - t_last) / 1000 * 1e3:.3f} "
        f"| {t_full * 1e3:.2f} "
        f"| {tracker.refactorizations} | {rel:.1e} |"
    )
    rows.append("")
    print(rows[-2], flush=True)


def bench_candidates(rows: list[str], n: int, count: int = 50) -> None:
    g = manhattan_graph(n, seed=0, loop_probability=0.3)
    rng = np.random.default_rng(1)
    cands = []
    for _ in range(count):
        k = 20
        lcs = [
            (int(rng.integers(0, k)), int(rng.integers(0, n)), float(rng.uniform(100, 1000)))
            for _ in range(int(rng.integers(1, 4)))
        ]
        cands.append(Candidate(n - 1, rng.uniform(100, 1000, k).tolist(), lcs))
    w = g.weights

    def batched():
        return log_t_candidates(n, g.edge_i, g.edge_j, w, cands)[1]

    def rebuild(reduce: bool = True):
        out = []
        for c in cands:
            k = c.n_new
            ei = np.r_[g.edge_i, [c.attach, *range(n, n + k - 1)], [n + a for a, _, _ in c.loop_closures]]
            ej = np.r_[g.edge_j, list(range(n, n + k)), [b for _, b, _ in c.loop_closures]]
            ww = np.r_[w, c.weights, [x for *_, x in c.loop_closures]]
            out.append(log_t_from_edges(n + k, ei, ej, np.log(ww), reduce=reduce))
        return np.array(out)

    batched()
    t_b = best_of(batched, 5)
    t_r = best_of(rebuild, 3)
    t_r0 = best_of(lambda: rebuild(False), 1)
    err = float(np.max(np.abs(batched() / rebuild() - 1)))
    rows.append("### Candidate evaluation\n")
    rows.append(f"{count} candidates, 20-node chains with 1-3 loop closures each, on the synthetic n = {n} graph.\n")
    rows.append("| method | time (ms) | speed-up of batched |")
    rows.append("|---|---|---|")
    rows.append(f"| batched: one factorisation + Schur complements | {t_b * 1e3:.1f} | 1x |")
    rows.append(f"| rebuild + refactor each (with chain contraction) | {t_r * 1e3:.1f} | {t_r / t_b:.1f}x |")
    rows.append(f"| rebuild + refactor each (plain sparse Cholesky) | {t_r0 * 1e3:.1f} | {t_r0 / t_b:.1f}x |")
    rows.append(f"\nlargest relative difference batched vs rebuilt log t: {err:.1e}\n")
    print("\n".join(rows[-5:]), flush=True)


def side_by_side_cpu(fns: dict, repeats: int) -> tuple[dict, dict]:
    """Best wall and best CPU (process) time (s) of each function over ``repeats`` rounds, one call
    of each per round. The sparse paths run on one thread, so their CPU time is their wall time
    on a quiet host; on a loaded one it is the steadier of the two."""
    wall = {k: math.inf for k in fns}
    cpu = {k: math.inf for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            t0, c0 = time.perf_counter(), time.process_time()
            fn()
            c1, t1 = time.process_time(), time.perf_counter()
            wall[k], cpu[k] = min(wall[k], t1 - t0), min(cpu[k], c1 - c0)
    return wall, cpu


#: The issue's measurements on a quiet host (n = 10 000 revisit graph): the QDLDL path and dense slogdet
ISSUE_QDLDL_MS, ISSUE_DENSE_MS = 57.0, 6200.0


def bench_revisit_log_t(rows: list[str], tmp: Path, sizes: tuple[int, ...], dense_up_to: int) -> dict:
    rows.append("### log t(G) of freshly read revisit-heavy graphs\n")
    rows.append("`revisit_graph(n, seed=0)`: a random walk (0.5 m steps) in a 24 x 24 m box, each node closing loops "
                "with up to two older nodes within 0.6 m; written to g2o and read back. QDLDL is the path of every "
                "graph before CHOLMOD was added (and still of graphs below the switch); \"default\" is what "
                "`log_spanning_trees(g)` does now. Sparse times are CPU times (one thread: a quiet host's wall "
                "time), dense slogdet (two BLAS threads) is given as wall time and CPU time.\n")
    rows.append("| n | edges | d | core n | backend (default) | QDLDL path (ms) | CHOLMOD path (ms) | default (ms) "
                "| dense slogdet, wall (ms) | dense slogdet, CPU (ms) | QDLDL / default | dense wall / default |")
    rows.append("|---|---|---|---|---|---|---|---|---|---|---|---|")
    last: dict = {}
    for n in sizes:
        path = tmp / f"revisit_{n}.g2o"
        write_graph(revisit_graph(n, seed=0), path)
        g = read_graph(path)
        _, n_core, ci, cj, cw, _ = contract_low_degree(g.n_nodes, g.edge_i, g.edge_j, g.weights)
        lap = reduced_laplacian(n_core, ci, cj, cw)
        chosen = default_backend(lap.shape[0], lap.nnz)
        fns = {"qdldl": lambda g=g: log_spanning_trees(g, backend="qdldl"),
               "default": lambda g=g: log_spanning_trees(g)}
        if "cholmod" in available_backends():
            fns["cholmod"] = lambda g=g: log_spanning_trees(g, backend="cholmod")
        for fn in fns.values():
            fn()
        _, t = side_by_side_cpu(fns, 15)
        ref = log_spanning_trees(g, backend="qdldl")
        assert abs(log_spanning_trees(g) - ref) <= 1e-12 * abs(ref)
        dense_w = dense_c = r_d = "—"
        if n <= dense_up_to:
            tw, tc = side_by_side_cpu({"dense": lambda g=g: dense_log_t(g)}, 1)
            assert abs(dense_log_t(g) - ref) <= 1e-9 * abs(ref)
            dense_w, dense_c, r_d = f"{tw['dense'] * 1e3:.0f}", f"{tc['dense'] * 1e3:.0f}", \
                f"{tw['dense'] / t['default']:.0f}x"
            last = {"n": n, "qdldl": t["qdldl"], "default": t["default"], "dense_wall": tw["dense"]}
        chol = f"{t['cholmod'] * 1e3:.2f}" if "cholmod" in t else "—"
        rows.append(
            f"| {n} | {g.n_edges} | {g.average_degree:.2f} | {n_core} | {chosen} | {t['qdldl'] * 1e3:.2f} | {chol} "
            f"| {t['default'] * 1e3:.2f} | {dense_w} | {dense_c} | {t['qdldl'] / t['default']:.2f}x | {r_d} |"
        )
        print(rows[-1], flush=True)
    rows.append("")
    if last.get("n") == 10_000:
        speed = last["qdldl"] / last["default"]
        rows.append(f"On a quiet host (the issue's: QDLDL path {ISSUE_QDLDL_MS:.0f} ms, dense "
                    f"{ISSUE_DENSE_MS / 1e3:.1f} s at n = 10 000) the default path's {speed:.2f}x over QDLDL gives "
                    f"{ISSUE_QDLDL_MS / speed:.1f} ms, i.e. **{ISSUE_DENSE_MS * speed / ISSUE_QDLDL_MS:.0f}x dense** "
                    f"(measured here, against a dense reference slowed by the load: "
                    f"{last['dense_wall'] / last['default']:.0f}x).\n")
    return last


def _column_counts(mat, p) -> np.ndarray:
    """Column counts of L (P A P^T = L L^T) for the ordering p (a simplicial factor, not timed)."""
    import cvxopt
    import cvxopt.cholmod as chm

    saved = dict(chm.options)
    chm.options.update({"supernodal": 0, "nmethods": 1})
    try:
        f = chm.symbolic(mat, p=cvxopt.matrix(np.asarray(p, dtype=np.int64)), uplo="U")
        chm.numeric(mat, f)
        lf = chm.getfactor(f)
    finally:
        chm.options.clear()
        chm.options.update(saved)
    return np.bincount(np.array(lf.J).ravel(), minlength=mat.size[0]).astype(float)


def bench_revisit_profile(rows: list[str], n: int) -> dict:
    """Where the default path's time goes on the n-node revisit graph, and what other orderings
    would give (ordering time, fill, flops, numeric factorisation)."""
    import cvxopt
    import cvxopt.amd
    import cvxopt.cholmod as chm

    from slamstop.graph.sparse import _cvxopt_laplacian_upper, check_connected

    g = revisit_graph(n, seed=0)
    ei, ej, lw = g.edge_i, g.edge_j, g.log_weights
    w = np.exp(lw)
    _, n_core, ci, cj, cw, _ = contract_low_degree(g.n_nodes, ei, ej, w)
    mat = _cvxopt_laplacian_upper(n_core, ci, cj, cw)
    m = mat.size[0]
    p_amd = np.array(cvxopt.amd.order(mat, uplo="U"), dtype=np.int64).ravel()
    saved = dict(chm.options)

    def symbolic(p):
        chm.options.update({"supernodal": 2, "nmethods": 1})
        try:
            return chm.symbolic(mat, p=cvxopt.matrix(p), uplo="U")
        finally:
            chm.options.clear()
            chm.options.update(saved)

    f_amd = symbolic(p_amd)
    stages = {
        "check_connected (union-find)": lambda: check_connected(g.n_nodes, ei, ej),
        "contraction of leaves and chains (numba)": lambda: contract_low_degree(g.n_nodes, ei, ej, w),
        "CHOLMOD matrix from the core's edges": lambda: _cvxopt_laplacian_upper(n_core, ci, cj, cw),
        "AMD ordering": lambda: cvxopt.amd.order(mat, uplo="U"),
        "symbolic analysis (given the AMD ordering)": lambda: symbolic(p_amd),
        "numeric factorisation (supernodal LL^T)": lambda: chm.numeric(mat, f_amd),
        "log_spanning_trees(g), all of it": lambda: log_spanning_trees(g),
    }
    _, t = side_by_side_cpu(stages, 15)
    cc = _column_counts(mat, p_amd)
    rows.append(f"### Where the time goes (default path, n = {n})\n")
    rows.append(f"`revisit_graph({n}, seed=0)`: core of {m + 1} nodes, nnz(L) = {int(cc.sum())}, "
                f"{np.sum(cc ** 2) / 1e6:.0f} M multiply-adds (sum of squared column counts) with AMD. CPU times, "
                "best of 15, the stages called in turn.\n")
    rows.append("| stage | CPU (ms) | share of the total |")
    rows.append("|---|---|---|")
    total = t["log_spanning_trees(g), all of it"]
    for name, v in t.items():
        rows.append(f"| {name} | {v * 1e3:.2f} | {v / total:.0%} |")
    rows.append("")
    print("\n".join(rows[-len(t) - 2:]), flush=True)

    # orderings of the same core: their cost against the fill and flops they leave to the numeric phase
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    full = reduced_laplacian(n_core, ci, cj, cw, upper=False).tocsr()
    AMD, METIS = "AMD (SuiteSparse, the default)", "METIS nested dissection (pymetis, defaults)"
    orderings = {AMD: lambda: np.array(cvxopt.amd.order(mat, uplo="U")).ravel(),
                 "reverse Cuthill-McKee (SciPy)": lambda: reverse_cuthill_mckee(full, symmetric_mode=True)}
    try:
        import pymetis  # not a dependency: measured when installed

        off = full.copy()
        off.setdiag(0)
        off.eliminate_zeros()
        adj = pymetis.CSRAdjacency(off.indptr.astype(np.int64), off.indices.astype(np.int64))
        orderings[METIS] = lambda: np.asarray(
            pymetis.nested_dissection(adj)[0])
    except ImportError:
        pass
    _, t_ord = side_by_side_cpu(orderings, 5)
    rows.append("### Orderings of the same core\n")
    rows.append("What another fill-reducing ordering would buy: its CPU time, the fill and multiply-adds it leaves, "
                "and CHOLMOD's symbolic + numeric factorisation with it (CPU ms, best of 5).\n")
    rows.append("| ordering | ordering (ms) | nnz(L) | M multiply-adds | symbolic + numeric (ms) "
                "| ordering + factorisation (ms) |")
    rows.append("|---|---|---|---|---|---|")
    out = {"total": total, "amd": t["AMD ordering"], "numeric": t["numeric factorisation (supernodal LL^T)"]}
    for name, fn in orderings.items():
        p = np.asarray(fn(), dtype=np.int64)
        cc = _column_counts(mat, p)
        _, tf = side_by_side_cpu({"f": lambda p=p: chm.numeric(mat, symbolic(p))}, 5 if cc.sum() < 5e6 else 1)
        rows.append(f"| {name} | {t_ord[name] * 1e3:.2f} | {int(cc.sum())} | {np.sum(cc ** 2) / 1e6:.0f} "
                    f"| {tf['f'] * 1e3:.2f} | {(t_ord[name] + tf['f']) * 1e3:.2f} |")
        print(rows[-1], flush=True)
        key = {AMD: "amd", METIS: "metis"}.get(name)
        if key:
            out.update({f"{key}_order": t_ord[name], f"{key}_fact": tf["f"], f"{key}_flops": np.sum(cc ** 2)})
    rows.append("")
    return out


def _feed(tracker: SpanningTreeTracker, ei: list, ej: list, w: list) -> None:
    for a, b, x in zip(ei, ej, w, strict=True):
        if b == tracker.n_nodes:
            tracker.add_node(a, x)
        else:
            tracker.add_edge(a, b, x)


def bench_revisit_tracker(rows: list[str], n: int, tail: int) -> None:
    g = revisit_graph(n, seed=0)
    keep = np.maximum(g.edge_i, g.edge_j) < n - tail  # edges come in arrival order: a prefix
    head = g.__class__.from_arrays(g.poses[: n - tail], g.edge_i[keep], g.edge_j[keep], g.measurements[keep],
                                   g.information[keep])
    k = int(keep.sum())
    ei, ej, w = g.edge_i[k:].tolist(), g.edge_j[k:].tolist(), g.weights[k:].tolist()
    full = log_spanning_trees(g, backend="qdldl")
    variants = {"QDLDL (the path before)": {"backend": "qdldl"}, "default, AMD each refactorisation":
                {"reorder_after": 0}, "default (AMD ordering reused, re-ordered every 64 nodes)": {}}
    rows.append("### Incremental tracker on a revisit-heavy graph\n")
    rows.append(f"`revisit_graph({n}, seed=0)`: the tracker holds the first {n - tail} nodes, then follows the last "
                f"{tail} nodes and their loop closures in arrival order (refactorising when the touched set passes "
                "`max_active` = 80, here every ~30 nodes).\n")
    rows.append("| tracker | mean per node, CPU (ms) | refactorisations | AMD orderings | rel. error vs full |")
    rows.append("|---|---|---|---|---|")
    for name, kw in variants.items():
        if "backend" not in kw and "cholmod" not in available_backends():
            continue
        times = []
        for _ in range(2):
            t = SpanningTreeTracker.from_graph(head, **kw)
            r0, o0 = t.refactorizations, t.orderings
            t0 = time.process_time()
            _feed(t, ei, ej, w)
            times.append(time.process_time() - t0)
        rel = abs(t.log_t - full) / abs(full)
        rows.append(f"| {name} | {min(times) / tail * 1e3:.3f} | {t.refactorizations - r0} | {t.orderings - o0} "
                    f"| {rel:.1e} |")
        print(rows[-1], flush=True)
    rows.append("")


def bench_revisit_candidates(rows: list[str], n: int, count: int = 50) -> None:
    g = revisit_graph(n, seed=0)
    rng = np.random.default_rng(1)
    cands = []
    for _ in range(count):
        k = 20
        lcs = [(int(rng.integers(0, k)), int(rng.integers(0, n)), float(rng.uniform(100, 1000)))
               for _ in range(int(rng.integers(1, 4)))]
        cands.append(Candidate(n - 1, rng.uniform(100, 1000, k).tolist(), lcs))
    fns = {"qdldl": lambda: log_t_candidates(n, g.edge_i, g.edge_j, g.weights, cands, backend="qdldl")[1],
           "default": lambda: log_t_candidates(n, g.edge_i, g.edge_j, g.weights, cands)[1]}
    err = float(np.max(np.abs(fns["default"]() / fns["qdldl"]() - 1)))
    _, t = side_by_side_cpu(fns, 7)
    rows.append("### Candidate evaluation on a revisit-heavy graph\n")
    rows.append(f"{count} candidates (20-node chains, 1-3 loop closures each) on `revisit_graph({n}, seed=0)`: "
                "one factorisation of the core and one solve per touched node.\n")
    rows.append("| method | CPU time (ms) | speed-up |")
    rows.append("|---|---|---|")
    rows.append(f"| QDLDL (the path before: one solve call per touched node) | {t['qdldl'] * 1e3:.1f} | 1x |")
    rows.append(f"| default (CHOLMOD, all touched nodes in one solve) | {t['default'] * 1e3:.1f} "
                f"| {t['qdldl'] / t['default']:.1f}x |")
    rows.append(f"\nlargest relative difference of the candidates' log t, default vs QDLDL: {err:.1e}\n")
    print("\n".join(rows[-4:]), flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", type=Path, help="markdown file whose graph section to (re)write")
    ap.add_argument("--dense-up-to", type=int, default=10_000, help="largest n for the dense slogdet reference")
    ap.add_argument("--only", choices=["all", "classic", "revisit"], default="all", help="which section(s) to run")
    args = ap.parse_args()
    if args.only in ("all", "revisit"):
        revisit(args)
    if args.only == "revisit":
        return 0
    rows = [
        "Command: `.venv/bin/python benchmarks/bench_graph.py --write docs/benchmarks.md` "
        f"({platform.machine()}, {platform.python_version()}, numpy {np.__version__}, backend qdldl; "
        f"{time.strftime('%Y-%m-%d')}). Times are the best of several runs; dense and sparse measured side by side.\n",
        "Synthetic graphs: `slamstop.graph.manhattan_graph(n, seed=0, loop_probability=0.3)`, written "
        "to g2o and read back; their average degree (about 2.5) is that of the paper's active-SLAM graphs.\n",
    ]
    with tempfile.TemporaryDirectory() as tmp:
        bench_log_t(rows, Path(tmp), args.dense_up_to)
    bench_tracker(rows, 10_000)
    bench_candidates(rows, 10_000)
    body = "\n".join(rows)
    if args.write:
        write_section(args.write, SECTION, body)
    else:
        print(body)
    return 0


def _quiet(speed: float) -> float:
    """The dense / sparse ratio on the issue's quiet host for a path ``speed`` times the QDLDL path."""
    return ISSUE_DENSE_MS * speed / ISSUE_QDLDL_MS


#: a load average below this (on 2 cores) makes the host quiet enough for the dense wall time to count
QUIET_LOAD = 1.5


def revisit_reading(last: dict, prof: dict, load: float = math.inf) -> str:
    """The paragraph under the revisit tables: what the numbers say about the 400x target
    (``load``: the host's load average at the start)."""
    quiet = load < QUIET_LOAD
    if quiet:
        text = ("Reading the tables: the host was quiet (load average in the command line above), so the dense "
                "reference's wall time (two BLAS threads, this machine's all) counts, side by side with the sparse "
                "paths' times.")
    else:
        text = ("Reading the tables: the host was shared (load average in the command line above), so the sparse "
                "times are CPU times and the dense reference's wall time is inflated many times over (the \"dense "
                "wall /\" column); the ratio to carry over is QDLDL / default, measured side by side.")
    text += (" Below the switch (core order < 4000 or mean degree < 4) the default is QDLDL and the times are the "
             "same path's.")
    if last.get("n") == 10_000 and prof:
        speed = last["qdldl"] / last["default"]
        side = last["dense_wall"] / last["default"]
        if quiet:
            text += (f" At n = 10 000 the default path is {side:.0f}x dense measured side by side here: "
                     f"{'above' if side >= 400 else 'short of'} the 400x target. The issue's own host ran dense "
                     f"slogdet at {ISSUE_DENSE_MS / ISSUE_QDLDL_MS:.0f}x its QDLDL path, this machine at "
                     f"{last['dense_wall'] / last['qdldl']:.0f}x. Carried over by the QDLDL path "
                     f"({speed:.2f}x faster here), the default would be ~{_quiet(speed):.0f}x on that host, "
                     f"{'above' if _quiet(speed) >= 400 else 'short of'} the target there.")
        else:
            text += (f" At n = 10 000 the default path is {speed:.2f}x the QDLDL path, ~{_quiet(speed):.0f}x dense "
                     f"on the issue's quiet host: {'above' if _quiet(speed) >= 400 else 'short of'} the 400x target.")
        text += (f" \"Where the time goes\" says what is left: the numeric factorisation "
                 f"({prof['numeric'] * 1e3:.1f} ms) and AMD ({prof['amd'] * 1e3:.1f} ms) are most of it, and no "
                 "ordering at hand is both cheap and good.")
        if "metis_fact" in prof:
            free = prof["total"] - prof["amd"] - prof["amd_fact"] + prof["metis_fact"]
            text += (f" METIS leaves {prof['metis_flops'] / 1e6:.0f} M multiply-adds instead of "
                     f"{prof['amd_flops'] / 1e6:.0f} M, but its symbolic + numeric factorisation is only "
                     f"{1 - prof['metis_fact'] / prof['amd_fact']:.0%} faster ({prof['metis_fact'] * 1e3:.1f} against "
                     f"{prof['amd_fact'] * 1e3:.1f} ms: the symbolic analysis does not "
                     "shrink, and at these supernode sizes the numeric phase is not bound by the flops), and it "
                     f"costs {prof['metis_order'] / prof['amd_order']:.0f}x AMD to "
                     f"compute. Even with METIS's ordering for free the path would take ~{free * 1e3:.1f} ms, "
                     f"{last['qdldl'] / free:.1f}x QDLDL, ~{_quiet(last['qdldl'] / free):.0f}x dense on the issue's "
                     "host" + (f", {last['dense_wall'] / free:.0f}x here." if quiet else "."))
    text += (" The tracker's rows: the ordering reused, and half-solves for the touched old nodes whose dot products "
             "run over the non-zero entries only; the candidates: one whitened block solve, its product over the "
             "rows where it is non-zero, instead of a solve per touched node.\n")
    return text


def revisit(args: argparse.Namespace) -> None:
    load = os.getloadavg()[0]
    rows = [
        "Command: `.venv/bin/python benchmarks/bench_graph.py --only revisit --write docs/benchmarks.md` "
        f"({platform.machine()}, {platform.python_version()}, numpy {np.__version__}, backends "
        f"{', '.join(available_backends())}; {time.strftime('%Y-%m-%d')}; load average {load:.1f} "
        "on 2 cores at the start). Times are the best of several calls, the paths of one row called in turn.\n",
    ]
    with tempfile.TemporaryDirectory() as tmp:
        last = bench_revisit_log_t(rows, Path(tmp), (1_000, 2_000, 4_000, 6_000, 10_000), args.dense_up_to)
    prof = bench_revisit_profile(rows, 10_000) if "cholmod" in available_backends() else {}
    bench_revisit_tracker(rows, 10_000, 1_000)
    bench_revisit_candidates(rows, 10_000)
    rows.append(revisit_reading(last, prof, load))
    body = "\n".join(rows)
    if args.write:
        write_section(args.write, REVISIT_SECTION, body)
    else:
        print(body)


if __name__ == "__main__":
    sys.exit(main())
