"""
How far a solver got: achieved against possible cost decrease of the MPC's problems.

Per solved cycle, with J the cycle's cost, U the inputs the solver returned and U* the
minimiser of the same problem,

    convergence = (J(0) - J(U)) / (J(0) - J(U*))

the share of the decrease from zero input that the solution achieved: 1 is the minimum,
0 is no better than zero input, below 0 the inputs cost more than zero input. The
minimiser is found by Gauss-Newton run to convergence (``MINIMISER_ITERATIONS``, relative
tolerance ``MINIMISER_TOLERANCE``) from both the returned inputs and zero, the cheaper
result kept. Cycles where zero input is already (nearly) optimal, J(0) - J(U*) at most
``MIN_DECREASE`` of J(0), have no meaningful ratio and are left out (NaN).

A cycle is recorded as the arrays the cost model was prepared with (``SolveRecord``), so
the ratio is computed later, after the run, on a cost model of its own; the controllers
never change those arrays in place. A run keeps an evenly spread, bounded number of
records (``Recorder``).
"""

from typing import List, NamedTuple, Optional, Tuple

import numpy as np

from .costs import CostModel
from .gauss_newton import GaussNewton
from .problem import Horizon

MINIMISER_ITERATIONS = 200
MINIMISER_TOLERANCE = 1e-12
MIN_DECREASE = 1e-6       # of J(0): below this zero input is as good as the minimum
RATIO_FLOOR = -1e3        # a diverged solution (non-finite cost) counts as this
KEEP = 200                # a run keeps KEEP to 2 KEEP records of its solves (``Recorder``)


class SolveRecord(NamedTuple):
    """One solved cycle: the problem as the cost model was prepared, and the answer U."""

    x: np.ndarray                   # (4,) state
    target: np.ndarray              # (2,) target
    pts: np.ndarray                 # (M, 2) singular points
    r0: np.ndarray                  # (M,) their radii
    vs: Optional[np.ndarray]        # (N, 2) a reference of the state only, or None
    pref: Optional[Tuple[np.ndarray, np.ndarray]]    # position reference, or None
    U: np.ndarray                   # (2N,) the inputs the solver returned


class SolveLog(NamedTuple):
    """The recorded solves of a run, with what is needed to rebuild their problems."""

    settings: object                # the MPC settings (``cfg.mpc``) of the controller
    horizon: Horizon
    records: List[SolveRecord]


def record_of(costs: CostModel, U: np.ndarray) -> SolveRecord:
    """Return the ``SolveRecord`` of the problem ``costs`` is prepared with and inputs U."""
    return SolveRecord(x=np.array(costs.x0, dtype=float),
                       target=np.array(costs.target, dtype=float),
                       pts=costs.points.pts, r0=costs.points.r0, vs=costs.refs.of[0],
                       pref=costs.pref, U=np.array(U, dtype=float))


class Recorder:
    """
    Keep the records of a run's solves, evenly spread and bounded in number.

    Every ``stride``-th solve is recorded; when 2 * ``keep`` records are held, every other
    one is dropped and the stride doubles, so a run of any length keeps between ``keep`` and
    2 * ``keep`` records (once it has that many solves), spread evenly over it, and most
    cycles cost one counter increment.
    """

    def __init__(self, keep: int = KEEP):
        self.keep = int(keep)
        self.stride = 1
        self.count = 0                      # solves seen
        self.records: List[SolveRecord] = []

    def add(self, costs: CostModel, U: np.ndarray) -> None:
        """Count one solve of the problem ``costs`` is prepared with; record it if due."""
        if self.count % self.stride == 0:
            self.records.append(record_of(costs, U))
            if len(self.records) >= 2 * self.keep:
                self.records = self.records[::2]
                self.stride *= 2
        self.count += 1


def minimum(costs: CostModel, U: np.ndarray) -> float:
    """Return J(U*) of the prepared problem: Gauss-Newton to convergence from U and from 0."""
    gn = GaussNewton(costs, MINIMISER_ITERATIONS, MINIMISER_TOLERANCE)
    best = np.inf
    starts = [np.zeros_like(U)]
    if np.all(np.isfinite(U)):
        starts.insert(0, U)
    for start in starts:
        best = min(best, gn.solve(start).cost)
    return float(best)


def ratio(costs: CostModel, rec: SolveRecord) -> float:
    """
    Return (J(0) - J(U)) / (J(0) - J(U*)) of one record, NaN if nothing can be gained.

    A non-finite J(U) (a diverged solution) gives ``RATIO_FLOOR``; the ratio is not
    clipped otherwise (it is at most 1 up to the minimiser's tolerance).
    """
    costs.prepare(rec.x, rec.target, rec.pts, rec.r0, rec.vs, rec.pref)
    U = rec.U
    with np.errstate(over='ignore', invalid='ignore'):
        j0 = float(costs.evaluate(np.zeros((1, U.size)))[0])
        ju = float(costs.evaluate(U[None])[0]) if np.all(np.isfinite(U)) else np.inf
    jstar = min(minimum(costs, U), j0, ju)
    possible = j0 - jstar
    if not possible > MIN_DECREASE * max(j0, 1e-12):
        return float('nan')
    if not np.isfinite(ju):
        return RATIO_FLOOR
    return max(RATIO_FLOOR, (j0 - ju) / possible)


def ratios(log: SolveLog, samples: Optional[int] = None) -> np.ndarray:
    """
    Return the ratio of each recorded solve, or of ``samples`` of them evenly spread.

    The problems are rebuilt on a cost model of their own (the records hold the
    references of the state), with the settings and horizon they were made with.
    """
    costs = CostModel(log.settings, log.horizon)
    records = log.records
    idx = np.arange(len(records))
    if samples is not None and len(records) > samples:
        idx = np.unique(np.linspace(0, len(records) - 1, samples).round().astype(int))
    return np.array([ratio(costs, records[i]) for i in idx], dtype=float)


def median(values: np.ndarray) -> Optional[float]:
    """Return the median of the finite-or-floored ratios, None if there are none."""
    v = np.asarray(values, dtype=float)
    v = v[~np.isnan(v)]
    return float(np.median(v)) if v.size else None
