"""GTSAM back end: ``Pose2`` variables, ``BetweenFactorPose2`` constraints, a prior on node 0,
incremental smoothing with ISAM2; loop closures get a robust (Cauchy or Huber) noise model.

Information matrices are in the tangent space of the edge's end pose, (x, y, theta) order,
exactly what GTSAM's ``BetweenFactorPose2`` (and g2o's EDGE_SE2) expect.
"""

from __future__ import annotations

import gtsam
import numpy as np

from ..errors import SlamstopError

__all__ = ["GtsamBackend", "edge_chi2"]


def _pose2(p: np.ndarray) -> gtsam.Pose2:
    return gtsam.Pose2(float(p[0]), float(p[1]), float(p[2]))


def edge_chi2(pose_i: np.ndarray, pose_j: np.ndarray, measurement: np.ndarray, information: np.ndarray) -> float:
    """Squared Mahalanobis residual eᵀ Φ e of an edge, e = Log(z⁻¹ (x_i⁻¹ x_j))."""
    pred = _pose2(pose_i).between(_pose2(pose_j))
    e = gtsam.Pose2.Logmap(_pose2(measurement).between(pred))
    return float(e @ np.asarray(information) @ e)


class GtsamBackend:
    """Incremental pose-graph optimiser (ISAM2) with robust loop-closure factors.

    Args:
        prior_sigmas: standard deviations (x, y, theta) of the prior that anchors node 0.
        robust: ``"cauchy"``, ``"huber"`` or ``None`` (kernel of loop-closure factors).
        robust_k: kernel width on the whitened residual.
        relinearize_threshold: ISAM2 relinearisation threshold.
        loop_iterations: extra ISAM2 updates after a batch of loop closures (convergence).
    """

    def __init__(
        self,
        prior_sigmas: tuple[float, float, float] = (1e-3, 1e-3, 1e-4),
        robust: str | None = "cauchy",
        robust_k: float = 3.0,
        relinearize_threshold: float = 0.01,
        loop_iterations: int = 3,
    ) -> None:
        if robust not in ("cauchy", "huber", None):
            raise SlamstopError(f"robust kernel must be 'cauchy', 'huber' or None, got {robust!r}")
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(relinearize_threshold)
        params.relinearizeSkip = 1
        self._isam = gtsam.ISAM2(params)
        self._prior = gtsam.noiseModel.Diagonal.Sigmas(np.asarray(prior_sigmas, dtype=float))
        self._robust = robust
        self._robust_k = float(robust_k)
        self._loop_iterations = int(loop_iterations)
        self._pending = gtsam.NonlinearFactorGraph()
        self._pending_values = gtsam.Values()
        self._pending_loops: list[int] = []  # positions in _pending of loop factors
        self.n_nodes = 0
        self.n_optimizations = 0
        self._estimate: gtsam.Values | None = None

    def _noise(self, information: np.ndarray, robust: bool) -> gtsam.noiseModel.Base:
        info = 0.5 * (np.asarray(information, dtype=float) + np.asarray(information, dtype=float).T)
        base = gtsam.noiseModel.Gaussian.Information(info)
        if not robust or self._robust is None:
            return base
        kernel: gtsam.noiseModel.mEstimator.Base
        if self._robust == "cauchy":
            kernel = gtsam.noiseModel.mEstimator.Cauchy.Create(self._robust_k)
        else:
            kernel = gtsam.noiseModel.mEstimator.Huber.Create(self._robust_k)
        return gtsam.noiseModel.Robust.Create(kernel, base)

    def add_node(self, pose: np.ndarray) -> int:
        """Add the next node with an initial guess; node 0 gets the anchoring prior."""
        k = self.n_nodes
        self._pending_values.insert(k, _pose2(pose))
        if k == 0:
            self._pending.add(gtsam.PriorFactorPose2(0, _pose2(pose), self._prior))
        self.n_nodes += 1
        return k

    def add_edge(self, i: int, j: int, measurement: np.ndarray, information: np.ndarray, loop: bool = False) -> None:
        """Queue the constraint i -> j (robust kernel when ``loop``)."""
        if not (0 <= i < self.n_nodes and 0 <= j < self.n_nodes) or i == j:
            raise SlamstopError(f"edge {i}->{j}: unknown node or self loop ({self.n_nodes} nodes)")
        f = gtsam.BetweenFactorPose2(int(i), int(j), _pose2(measurement), self._noise(information, loop))
        if loop:
            self._pending_loops.append(self._pending.size())
        self._pending.add(f)

    def update(self) -> list[int]:
        """Apply the queued factors; returns the GTSAM factor indices of the queued loop
        closures. When loop closures were queued this counts as one optimisation and runs
        ``loop_iterations`` extra ISAM2 iterations."""
        if self._pending.size() == 0 and self._pending_values.size() == 0:
            return []
        res = self._isam.update(self._pending, self._pending_values)
        idx = list(res.getNewFactorsIndices())
        loops = [int(idx[p]) for p in self._pending_loops]
        if loops:
            self.n_optimizations += 1
            for _ in range(self._loop_iterations):
                self._isam.update()
        self._pending = gtsam.NonlinearFactorGraph()
        self._pending_values = gtsam.Values()
        self._pending_loops = []
        self._estimate = None
        return loops

    def remove_factors(self, indices: list[int]) -> None:
        """Remove factors (e.g. loop closures that failed the consistency check)."""
        if indices:
            self._isam.update(gtsam.NonlinearFactorGraph(), gtsam.Values(), [int(i) for i in indices])
            for _ in range(self._loop_iterations):
                self._isam.update()
            self._estimate = None

    def pose(self, k: int) -> np.ndarray:
        p = self._isam.calculateEstimatePose2(int(k))
        return np.array([p.x(), p.y(), p.theta()])

    def poses(self) -> np.ndarray:
        """(n, 3) current estimate of all nodes (those already passed to :meth:`update`)."""
        if self._estimate is None:
            self._estimate = self._isam.calculateEstimate()
        if self._estimate.size() == 0:
            return np.zeros((0, 3))
        return gtsam.utilities.extractPose2(self._estimate)

    def optimize_batch(self, max_iterations: int = 50) -> np.ndarray:
        """A final Levenberg-Marquardt run over all factors from the ISAM2 estimate."""
        graph = self._isam.getFactorsUnsafe()
        clean = gtsam.NonlinearFactorGraph()
        for k in range(graph.size()):
            f = graph.at(k)
            if f is not None:
                clean.add(f)
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(max_iterations)
        init = self._isam.calculateEstimate()
        result = gtsam.LevenbergMarquardtOptimizer(clean, init, params).optimize()
        self.n_optimizations += 1
        self._estimate = result
        return gtsam.utilities.extractPose2(result)

    @property
    def error(self) -> float:
        """Total (robust) factor-graph error at the current estimate."""
        return float(self._isam.getFactorsUnsafe().error(self._isam.calculateEstimate()))


