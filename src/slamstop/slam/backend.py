"""GTSAM back end: ``Pose2`` variables, ``BetweenFactorPose2`` constraints, a prior on node 0,
incremental smoothing with ISAM2; loop closures get a robust (Cauchy or Huber) noise model.

Information matrices are in the tangent space of the edge's end pose, (x, y, theta) order,
exactly what GTSAM's ``BetweenFactorPose2`` (and g2o's EDGE_SE2) expect. They are validated
before they enter the graph (finite, symmetric positive definite, condition number at most
``max_condition``: :func:`condition_information`), and a failed ISAM2 update never leaves the
smoother broken: it is rebuilt from the factors kept here, without the update's loop closures
(:meth:`GtsamBackend.update`); what cannot be solved even so is a :class:`SlamstopError`.
"""

from __future__ import annotations

import gtsam
import numpy as np

from ..errors import SlamstopError

__all__ = ["GtsamBackend", "edge_chi2", "condition_information", "BackendError"]

#: default bound of an edge information matrix's condition number (largest / smallest
#: eigenvalue): the front end's matrices stay below ~1e7 (the matcher's quantisation floor
#: caps the largest eigenvalue at ~2e5, the odometry model bounds the smallest); a larger one
#: is raised to it, so that ISAM2's Cholesky factorisation stays well posed
MAX_CONDITION = 1e8


class BackendError(SlamstopError):
    """The back end could not solve the graph (an indeterminate or non-finite system)."""


def condition_information(information: object, max_condition: float = MAX_CONDITION,
                          what: str = "information") -> np.ndarray:
    """A 3x3 information matrix made fit for the graph: symmetrised, checked finite and
    positive definite (``SlamstopError`` otherwise, naming ``what``), its smallest eigenvalues
    raised to ``largest / max_condition``. A matrix that already satisfies the bound is
    returned symmetrised and otherwise unchanged (bit for bit)."""
    a = np.asarray(information, dtype=float)
    if a.shape != (3, 3):
        raise SlamstopError(f"{what}: expected a 3x3 matrix, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise SlamstopError(f"{what}: not finite")
    info: np.ndarray = 0.5 * (a + a.T)
    ev, vec = np.linalg.eigh(info)
    if not ev[-1] > 0.0:
        raise SlamstopError(f"{what}: not positive definite (largest eigenvalue {ev[-1]:.3g})")
    floor = ev[-1] / max_condition
    if ev[0] >= floor:
        return info
    if ev[0] < -1e-9 * ev[-1]:
        raise SlamstopError(f"{what}: not positive semi-definite (eigenvalues {ev[0]:.3g} .. {ev[-1]:.3g})")
    out: np.ndarray = (vec * np.maximum(ev, floor)) @ vec.T
    sym: np.ndarray = 0.5 * (out + out.T)
    return sym


def _pose2(p: np.ndarray) -> gtsam.Pose2:
    return gtsam.Pose2(float(p[0]), float(p[1]), float(p[2]))


def edge_chi2(pose_i: np.ndarray, pose_j: np.ndarray, measurement: np.ndarray, information: np.ndarray) -> float:
    """Squared Mahalanobis residual eᵀ Φ e of an edge, e = Log(z⁻¹ (x_i⁻¹ x_j))."""
    pred = _pose2(pose_i).between(_pose2(pose_j))
    e = gtsam.Pose2.Logmap(_pose2(measurement).between(pred))
    return float(e @ np.asarray(information) @ e)


class GtsamBackend:
    """Incremental pose-graph optimiser (ISAM2) with robust loop-closure factors.

    Every factor is also kept here (by id: :meth:`add_edge` returns it), so a failed ISAM2
    update (GTSAM's "indeterminate linear system") is recovered from by rebuilding the
    smoother from the kept factors without that update's loop closures, from the last good
    estimate (:attr:`n_rebuilds`, :attr:`dropped_loops`). If the graph cannot be solved even
    so, :class:`BackendError` (a ``SlamstopError``) is raised with a one-line message.

    Args:
        prior_sigmas: standard deviations (x, y, theta) of the prior that anchors node 0.
        robust: ``"cauchy"``, ``"huber"`` or ``None`` (kernel of loop-closure factors).
        robust_k: kernel width on the whitened residual.
        relinearize_threshold: ISAM2 relinearisation threshold.
        loop_iterations: extra ISAM2 updates after a batch of loop closures (convergence).
        max_condition: bound of an edge information matrix's condition number
            (:func:`condition_information`).
    """

    def __init__(
        self,
        prior_sigmas: tuple[float, float, float] = (1e-3, 1e-3, 1e-4),
        robust: str | None = "cauchy",
        robust_k: float = 3.0,
        relinearize_threshold: float = 0.01,
        loop_iterations: int = 3,
        max_condition: float = MAX_CONDITION,
    ) -> None:
        if robust not in ("cauchy", "huber", None):
            raise SlamstopError(f"robust kernel must be 'cauchy', 'huber' or None, got {robust!r}")
        if not max_condition > 1.0:
            raise SlamstopError(f"max_condition must be > 1, got {max_condition!r}")
        self._params = gtsam.ISAM2Params()
        self._params.setRelinearizeThreshold(relinearize_threshold)
        self._params.relinearizeSkip = 1
        self._isam = gtsam.ISAM2(self._params)
        self._prior = gtsam.noiseModel.Diagonal.Sigmas(np.asarray(prior_sigmas, dtype=float))
        self._robust = robust
        self._robust_k = float(robust_k)
        self._loop_iterations = int(loop_iterations)
        self.max_condition = float(max_condition)
        self._pending = gtsam.NonlinearFactorGraph()
        self._pending_values = gtsam.Values()
        self._pending_ids: list[int] = []      # our ids of the factors in _pending, in order
        self._pending_loops: list[int] = []    # our ids of the pending loop factors
        # every factor ever added (None once removed), its ISAM2 index (-1: pending/none)
        self._factors: list[gtsam.NonlinearFactor | None] = []
        self._isam_index: list[int] = []
        self._loop: list[bool] = []
        self._values = gtsam.Values()          # last computed estimate (stale if _dirty)
        self._values_array = np.zeros((0, 3))  # ... as an (n, 3) array (extracted once)
        self._dirty = False
        self._initial = gtsam.Values()         # every node's initial guess
        self.n_nodes = 0
        self.n_optimizations = 0
        #: ISAM2 rebuilds after a failed update, the loop-closure factors they had to drop,
        #: and whether the smoother switched to QR factorisation (after the first failure)
        self.n_rebuilds = 0
        self.uses_qr = False
        self.dropped_loops: list[int] = []
        self._estimate: gtsam.Values | None = None

    def _noise(self, information: np.ndarray, robust: bool) -> gtsam.noiseModel.Base:
        base = gtsam.noiseModel.Gaussian.Information(information)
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
        p = np.asarray(pose, dtype=float).reshape(3)
        if not np.all(np.isfinite(p)):
            raise SlamstopError(f"node {self.n_nodes}: initial pose not finite: {p.tolist()}")
        k = self.n_nodes
        self._pending_values.insert(k, _pose2(p))
        self._initial.insert(k, _pose2(p))
        if k == 0:
            self._queue(gtsam.PriorFactorPose2(0, _pose2(p), self._prior), loop=False)
        self.n_nodes += 1
        return k

    def _queue(self, factor: gtsam.NonlinearFactor, loop: bool) -> int:
        fid = len(self._factors)
        self._factors.append(factor)
        self._isam_index.append(-1)
        self._loop.append(loop)
        self._pending_ids.append(fid)
        if loop:
            self._pending_loops.append(fid)
        self._pending.add(factor)
        return fid

    def add_edge(self, i: int, j: int, measurement: np.ndarray, information: np.ndarray, loop: bool = False) -> int:
        """Queue the constraint i -> j (robust kernel when ``loop``); returns its factor id.
        The information matrix is validated and conditioned (:func:`condition_information`)."""
        if not (0 <= i < self.n_nodes and 0 <= j < self.n_nodes) or i == j:
            raise SlamstopError(f"edge {i}->{j}: unknown node or self loop ({self.n_nodes} nodes)")
        z = np.asarray(measurement, dtype=float).reshape(3)
        if not np.all(np.isfinite(z)):
            raise SlamstopError(f"edge {i}->{j}: measurement not finite: {z.tolist()}")
        info = condition_information(information, self.max_condition, what=f"edge {i}->{j} information")
        f = gtsam.BetweenFactorPose2(int(i), int(j), _pose2(z), self._noise(info, loop))
        return self._queue(f, loop)

    def update(self) -> list[int]:
        """Apply the queued factors; returns the factor ids of the queued loop closures that
        are in the graph now. When loop closures were queued this counts as one optimisation
        and runs ``loop_iterations`` extra ISAM2 iterations. If ISAM2 fails (its Cholesky
        factorisation of a nearly indeterminate system), the smoother is rebuilt
        (:meth:`_recover`) and the update is not lost; :class:`BackendError` if the graph
        cannot be solved at all."""
        if self._pending.size() == 0 and self._pending_values.size() == 0:
            return []
        pending, values = self._pending, self._pending_values
        ids, loops = self._pending_ids, self._pending_loops
        self._pending = gtsam.NonlinearFactorGraph()
        self._pending_values = gtsam.Values()
        self._pending_ids, self._pending_loops = [], []
        self._estimate = None
        if loops:
            self.n_optimizations += 1
        try:
            res = self._isam.update(pending, values)
            for fid, idx in zip(ids, res.getNewFactorsIndices(), strict=True):
                self._isam_index[fid] = int(idx)
            self._dirty = True
            if loops:
                for _ in range(self._loop_iterations):
                    self._isam.update()
                self._current()  # (the front end reads the estimate after loop closures)
        except (RuntimeError, BackendError) as exc:
            self._recover(loops, exc)
            return [fid for fid in loops if self._factors[fid] is not None]
        return loops

    def _current(self) -> gtsam.Values:
        """The current estimate (computed when stale; ``BackendError`` if not finite)."""
        if self._dirty:
            values = self._isam.calculateEstimate()
            self._values_array = _finite_poses(values)
            self._values = values
            self._dirty = False
        return self._values

    def _recover(self, loops: list[int], cause: Exception) -> None:
        """After a failed ISAM2 update (its state is then undefined): rebuild the smoother
        from the kept factors with QR factorisation (which works on the square-root system,
        whose condition number is the square root of the Cholesky's: a long open chain makes
        the latter reach 1e12 and more; QR is then kept); if that fails too, rebuild without
        the update's loop closures (:attr:`dropped_loops`); else :class:`BackendError`."""
        self.n_rebuilds += 1
        if not self.uses_qr:
            self._params.setFactorization("QR")
            self.uses_qr = True
        try:
            self._rebuild(iterations=self._loop_iterations if loops else 0)
            return
        except (RuntimeError, BackendError) as exc:
            if not loops:
                raise BackendError(f"the pose graph cannot be solved: {_one_line(cause)}; "
                                   f"with QR: {_one_line(exc)}") from None
        for fid in loops:
            self._factors[fid] = None
        self.dropped_loops.extend(loops)
        try:
            self._rebuild(iterations=0)
        except (RuntimeError, BackendError) as exc:
            raise BackendError(f"the pose graph cannot be solved: {_one_line(cause)}; "
                               f"without the new loop closures: {_one_line(exc)}") from None

    def _rebuild(self, iterations: int = 0) -> None:
        """A fresh ISAM2 from every kept factor, initialised at the last computed estimate
        (nodes added since at their initial guesses)."""
        init = gtsam.Values()
        for key in range(self._initial.size()):  # nodes are 0..n-1
            init.insert(key, self._values.atPose2(key) if self._values.exists(key) else self._initial.atPose2(key))
        graph = gtsam.NonlinearFactorGraph()
        live: list[int] = []
        for fid, f in enumerate(self._factors):
            if f is not None:
                graph.add(f)
                live.append(fid)
        isam = gtsam.ISAM2(self._params)
        res = isam.update(graph, init)
        for _ in range(iterations):
            isam.update()
        values = isam.calculateEstimate()
        array = _finite_poses(values)
        self._isam = isam
        self._isam_index = [-1] * len(self._factors)
        for fid, idx in zip(live, res.getNewFactorsIndices(), strict=True):
            self._isam_index[fid] = int(idx)
        self._values = values
        self._values_array = array
        self._dirty = False
        self._estimate = None

    def remove_factors(self, indices: list[int]) -> None:
        """Remove factors by id (e.g. loop closures that failed the consistency check)."""
        fids = [int(i) for i in indices if 0 <= int(i) < len(self._factors) and self._factors[int(i)] is not None]
        if not fids:
            return
        for fid in fids:
            self._factors[fid] = None
        self._estimate = None
        try:
            self._isam.update(gtsam.NonlinearFactorGraph(), gtsam.Values(), [self._isam_index[f] for f in fids])
            for _ in range(self._loop_iterations):
                self._isam.update()
            self._dirty = True
            self._current()
        except (RuntimeError, BackendError) as exc:
            self.n_rebuilds += 1
            try:
                self._rebuild(iterations=self._loop_iterations)
            except (RuntimeError, BackendError) as exc2:
                raise BackendError(f"the pose graph cannot be solved after removing factors: {_one_line(exc)}; "
                                   f"rebuilt: {_one_line(exc2)}") from None

    def pose(self, k: int) -> np.ndarray:
        p = self._isam.calculateEstimatePose2(int(k))
        return np.array([p.x(), p.y(), p.theta()])

    def poses(self) -> np.ndarray:
        """(n, 3) current estimate of all nodes (those already passed to :meth:`update`)."""
        if self._estimate is None:
            self._estimate = self._current()
        if self._estimate.size() == 0:
            return np.zeros((0, 3))
        if self._estimate is self._values:  # its array was extracted when it was computed
            out: np.ndarray = self._values_array.copy()
            return out
        return gtsam.utilities.extractPose2(self._estimate)

    def optimize_batch(self, max_iterations: int = 50) -> np.ndarray:
        """A final Levenberg-Marquardt run over all factors from the ISAM2 estimate (the
        estimate is kept if the run fails or diverges)."""
        clean = gtsam.NonlinearFactorGraph()
        for f in self._factors:
            if f is not None:
                clean.add(f)
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(max_iterations)
        self.n_optimizations += 1
        init = self._current()
        try:
            result = gtsam.LevenbergMarquardtOptimizer(clean, init, params).optimize()
            array = _finite_poses(result)
        except (RuntimeError, BackendError) as exc:
            # as in update(): Cholesky of a nearly indeterminate system; QR is stabler
            params.setLinearSolverType("MULTIFRONTAL_QR")
            try:
                result = gtsam.LevenbergMarquardtOptimizer(clean, init, params).optimize()
                array = _finite_poses(result)
            except (RuntimeError, BackendError) as exc2:
                raise BackendError(f"the final batch optimisation failed: {_one_line(exc)}; "
                                   f"with QR: {_one_line(exc2)}") from None
        self._values = result
        self._values_array = array
        self._estimate = result
        out: np.ndarray = array.copy()
        return out

    @property
    def error(self) -> float:
        """Total (robust) factor-graph error at the current estimate."""
        return float(self._isam.getFactorsUnsafe().error(self._current()))


def _finite_poses(values: gtsam.Values) -> np.ndarray:
    """The ``(n, 3)`` poses of an estimate; ``BackendError`` if one is not finite."""
    if values.size() == 0:
        return np.zeros((0, 3))
    poses: np.ndarray = gtsam.utilities.extractPose2(values)
    if not np.all(np.isfinite(poses)):
        raise BackendError("the estimate is not finite")
    return poses


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    # GTSAM's message: "Indeterminant linear system detected while working near variable N
    # (Symbol: N). Thrown when ..." -> keep the first sentence
    cut = text.find(" Thrown when")
    return text[:cut] if cut > 0 else text[:200]
