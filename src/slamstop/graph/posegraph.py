"""The SE(2) pose graph: nodes are poses, edges are relative measurements with information.

Storage is a set of growable NumPy arrays, so adding a node or an edge is O(1) amortised and
the optimality code reads contiguous arrays (``graph.edge_i``, ``graph.weights``...).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from ..errors import GraphError
from .criteria import check_spd, log_d_optimality

__all__ = ["PoseGraph", "Edge"]


@dataclass(frozen=True)
class Edge:
    """One constraint ``i -> j``: measurement (dx, dy, dtheta) of j in the frame of i."""

    i: int
    j: int
    measurement: np.ndarray
    information: np.ndarray

    @property
    def weight(self) -> float:
        """γ = D-optimality of the information matrix."""
        return float(np.exp(log_d_optimality(self.information)))


class _Growable:
    """A NumPy array that grows along axis 0 with amortised O(1) appends."""

    def __init__(self, shape_tail: tuple[int, ...], dtype: type, capacity: int = 64):
        self._data: np.ndarray = np.zeros((capacity, *shape_tail), dtype=dtype)
        self.size = 0

    def append(self, value: object) -> None:
        if self.size == len(self._data):
            self._reserve(2 * len(self._data))
        self._data[self.size] = value
        self.size += 1

    def extend(self, values: np.ndarray) -> None:
        k = len(values)
        if self.size + k > len(self._data):
            self._reserve(max(2 * len(self._data), self.size + k))
        self._data[self.size : self.size + k] = values
        self.size += k

    def _reserve(self, capacity: int) -> None:
        new = np.zeros((capacity, *self._data.shape[1:]), dtype=self._data.dtype)
        new[: self.size] = self._data[: self.size]
        self._data = new

    @property
    def view(self) -> np.ndarray:
        return self._data[: self.size]


class PoseGraph:
    """An SE(2) pose graph.

    Nodes are numbered 0..n-1 in the order they are added; node 0 is the anchor of every
    optimality computation. Edges may repeat (two measurements of the same pair are two
    edges). Information matrices must be finite, symmetric and positive definite.

    >>> g = PoseGraph()
    >>> a = g.add_node((0.0, 0.0, 0.0))
    >>> b = g.add_node((1.0, 0.0, 0.0))
    >>> g.add_edge(a, b, (1.0, 0.0, 0.0), np.eye(3) * 100.0)
    0
    """

    def __init__(self) -> None:
        self._poses = _Growable((3,), float)
        self._i = _Growable((), np.int64)
        self._j = _Growable((), np.int64)
        self._meas = _Growable((3,), float)
        self._info = _Growable((3, 3), float)
        self._logw = _Growable((), float)

    # --- construction -------------------------------------------------------------------
    def add_node(self, pose: object = (0.0, 0.0, 0.0)) -> int:
        """Add a node at ``pose`` (x, y, theta); returns its id."""
        p = np.asarray(pose, dtype=float).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise GraphError(f"a pose is three finite numbers (x, y, theta), got {pose!r}")
        self._poses.append(p)
        return self._poses.size - 1

    def add_edge(self, i: int, j: int, measurement: object, information: object) -> int:
        """Add the constraint i -> j; returns the edge index."""
        self._check_ids(np.array([i]), np.array([j]))
        m = np.asarray(measurement, dtype=float).reshape(-1)
        if m.shape != (3,) or not np.all(np.isfinite(m)):
            raise GraphError(f"edge {i}->{j}: measurement is three finite numbers, got {measurement!r}")
        info = np.asarray(information, dtype=float)
        if info.shape != (3, 3):
            raise GraphError(f"edge {i}->{j}: information must be 3x3, got shape {info.shape}")
        check_spd(info, what=f"edge {i}->{j}: information")
        self._i.append(int(i))
        self._j.append(int(j))
        self._meas.append(m)
        self._info.append(info)
        self._logw.append(log_d_optimality(info))
        return self._i.size - 1

    @classmethod
    def from_arrays(
        cls,
        poses: np.ndarray,
        edge_i: np.ndarray,
        edge_j: np.ndarray,
        measurements: np.ndarray,
        information: np.ndarray,
    ) -> PoseGraph:
        """Build a graph in one go from arrays (validated, vectorised)."""
        g = cls()
        poses = np.asarray(poses, dtype=float).reshape(-1, 3)
        if not np.all(np.isfinite(poses)):
            raise GraphError("poses must be finite")
        g._poses.extend(poses)
        g.add_edges(edge_i, edge_j, measurements, information)
        return g

    def add_edges(
        self, edge_i: np.ndarray, edge_j: np.ndarray, measurements: np.ndarray, information: np.ndarray
    ) -> None:
        """Add many edges at once (same validation as :meth:`add_edge`)."""
        ei = np.asarray(edge_i, dtype=np.int64).reshape(-1)
        ej = np.asarray(edge_j, dtype=np.int64).reshape(-1)
        meas = np.asarray(measurements, dtype=float).reshape(-1, 3)
        info = np.asarray(information, dtype=float).reshape(-1, 3, 3)
        if not (len(ei) == len(ej) == len(meas) == len(info)):
            raise GraphError("edge arrays have different lengths")
        if len(ei) == 0:
            return
        self._check_ids(ei, ej)
        if not np.all(np.isfinite(meas)):
            raise GraphError("edge measurements must be finite")
        check_spd(info, what="edge information")
        self._i.extend(ei)
        self._j.extend(ej)
        self._meas.extend(meas)
        self._info.extend(info)
        self._logw.extend(np.atleast_1d(log_d_optimality(info)))  # a stack: always an array

    def _check_ids(self, ei: np.ndarray, ej: np.ndarray) -> None:
        n = self.n_nodes
        bad = (ei < 0) | (ei >= n) | (ej < 0) | (ej >= n)
        if np.any(bad):
            k = int(np.argmax(bad))
            raise GraphError(f"edge {ei[k]}->{ej[k]} names a node that does not exist (graph has {n} nodes)")
        if np.any(ei == ej):
            k = int(np.argmax(ei == ej))
            raise GraphError(f"edge {ei[k]}->{ej[k]} joins a node to itself")

    def set_poses(self, poses: np.ndarray) -> None:
        """Replace all node poses (e.g. with an optimised estimate)."""
        p = np.asarray(poses, dtype=float)
        if p.shape != (self.n_nodes, 3) or not np.all(np.isfinite(p)):
            raise GraphError(f"expected {self.n_nodes}x3 finite poses, got shape {p.shape}")
        self._poses.view[:] = p

    def copy(self) -> PoseGraph:
        """An independent copy."""
        return PoseGraph.from_arrays(self.poses, self.edge_i, self.edge_j, self.measurements, self.information)

    # --- read access ---------------------------------------------------------------------
    @property
    def n_nodes(self) -> int:
        return self._poses.size

    @property
    def n_edges(self) -> int:
        return self._i.size

    @property
    def poses(self) -> np.ndarray:
        """(n, 3) node poses (x, y, theta); a view, do not resize."""
        return self._poses.view

    @property
    def edge_i(self) -> np.ndarray:
        return self._i.view

    @property
    def edge_j(self) -> np.ndarray:
        return self._j.view

    @property
    def measurements(self) -> np.ndarray:
        return self._meas.view

    @property
    def information(self) -> np.ndarray:
        return self._info.view

    @property
    def log_weights(self) -> np.ndarray:
        """log γ_j = log D-opt(Φ_j) of every edge."""
        return self._logw.view

    @property
    def weights(self) -> np.ndarray:
        """γ_j = D-opt(Φ_j) of every edge."""
        w: np.ndarray = np.exp(self._logw.view)
        return w

    @property
    def is_loop_closure(self) -> np.ndarray:
        """True for edges that are not odometry (odometry: |i - j| = 1)."""
        closure: np.ndarray = np.abs(self.edge_i - self.edge_j) != 1
        return closure

    @property
    def n_loop_closures(self) -> int:
        return int(np.count_nonzero(self.is_loop_closure))

    @property
    def average_degree(self) -> float:
        """d = 2|E| / n."""
        return 2.0 * self.n_edges / self.n_nodes if self.n_nodes else 0.0

    def edges(self) -> Iterator[Edge]:
        for k in range(self.n_edges):
            yield Edge(int(self.edge_i[k]), int(self.edge_j[k]),
                       self.measurements[k].copy(), self.information[k].copy())

    def __len__(self) -> int:
        return self.n_nodes

    def __repr__(self) -> str:
        return f"PoseGraph(nodes={self.n_nodes}, edges={self.n_edges}, loop_closures={self.n_loop_closures})"
