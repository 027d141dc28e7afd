"""
The run log of a closed-loop run: every setpoint, state and plant sample, as arrays.

``simulate`` fills one; ``runlog_from_topics`` builds one from recorded topics (a live run
or a bag), so the same metrics and pictures apply to both.
"""

from array import array
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..config import Config

Command = Tuple[float, Sequence[float]]


@dataclass
class RunLog:
    """Everything a closed-loop run produced, as arrays (n = wheel count)."""

    cfg: Config
    t: np.ndarray                 # (K,) controller tick times [s]
    cmd: np.ndarray               # (K, 3) command in force (NaN where none / timed out)
    steer: np.ndarray             # (K, n) steer angle setpoints
    steer_rate: np.ndarray        # (K, n)
    drive_rate: np.ndarray        # (K, n)
    icm: np.ndarray               # (K, 5) phi, theta, phi_dot, theta_dot, rho (state after tick)
    target: np.ndarray            # (K, 3) phi_d, theta_d, rho_d chosen
    scale: np.ndarray             # (K,) desaturation time scale
    clearance: np.ndarray         # (K,)
    solve_ms: np.ndarray          # (K,)
    iterations: np.ndarray        # (K,)
    aligning: np.ndarray          # (K,) bool
    limited: np.ndarray           # (K,) bool
    plant_t: np.ndarray           # (P,) plant sample times (100 Hz)
    plant_steer: np.ndarray       # (P, n)
    plant_steer_rate: np.ndarray  # (P, n)
    plant_drive_pos: np.ndarray   # (P, n)
    plant_drive_rate: np.ndarray  # (P, n)
    pose: np.ndarray              # (P, 3) true pose x, y, yaw
    twist: np.ndarray             # (P, 3) true body twist
    residual: np.ndarray          # (P,) slip of the least-squares fit [m/s]
    events: List[Command] = field(default_factory=list)
    physics: Optional[Dict[str, np.ndarray]] = None   # floor figures (physics plant only)
    guarded: Optional[np.ndarray] = None   # (K,) bool: an output had to be replaced
    solves: Optional[object] = None   # the MPC's recorded solves (``SolveLog``), if any

    @property
    def rates(self) -> np.ndarray:
        """(K, 2n) commanded joint rates, steer joints first."""
        return np.concatenate([self.steer_rate, self.drive_rate], axis=1)


def command_at(events: Sequence[Command], times: np.ndarray, timeout: float) -> np.ndarray:
    """Return the command in force at each time (NaN where none or timed out)."""
    out = np.full((len(times), 3), np.nan)
    if not events:
        return out
    te = np.array([e[0] for e in events], dtype=float)
    tw = np.array([list(e[1]) for e in events], dtype=float).reshape(-1, 3)
    idx = np.searchsorted(te, times, side='right') - 1
    ok = (idx >= 0)
    ok[ok] &= (times[ok] - te[idx[ok]]) <= timeout + 1e-9
    out[ok] = tw[idx[ok]]
    return out


def split_columns(buf: array, rows: int, shapes: Dict[str, Tuple[int, ...]]
                  ) -> Dict[str, np.ndarray]:
    """Split a flat buffer of ``rows`` rows into contiguous arrays, one per field."""
    widths = [int(np.prod(shape)) for shape in shapes.values()]
    table = np.frombuffer(buf, dtype=float)
    if table.size != rows * sum(widths):
        raise ValueError('log rows of the wrong length')
    table = table.reshape(rows, sum(widths))
    out, i = {}, 0
    for (name, shape), width in zip(shapes.items(), widths):
        out[name] = table[:, i:i + width].reshape((rows,) + shape).copy()
        i += width
    return out


def runlog_from_topics(cfg: Config, events: Sequence[Command], jc_t, jc_steer, jc_steer_rate,
                       jc_drive_rate, js_t, js_steer, js_steer_rate, js_drive_pos,
                       js_drive_rate, gt_t, gt_pose, gt_twist) -> RunLog:
    """
    Build a RunLog from recorded topics (a live run over DDS, or a bag).

    ``jc_*``: joint_command (times, steer targets, steer rates, drive rates, columns in the
    geometry's wheel order); ``js_*``: measured joint_states; ``gt_*``: ground_truth/odom
    (pose x, y, yaw and body twist). The ICM state is recovered from the commanded wheels
    (least-squares twist, unwrapped phi, finite-difference rates), the slip from the
    measured joints, so metrics.figures applies to live runs exactly as to simulated ones.
    """
    from ..model.kinematics import rigid_fit
    from ..model.twist_space import to_sph
    g = cfg.geometry
    jc_t = np.asarray(jc_t, float)
    steer, sr, dr = (np.asarray(a, float).reshape(-1, g.n)
                     for a in (jc_steer, jc_steer_rate, jc_drive_rate))
    tw, _ = rigid_fit(g, steer, g.radius * (dr - g.f * sr))
    sph = np.array([to_sph(*v, g.d_max) for v in tw]).reshape(-1, 3)
    rho, phi, theta = sph[:, 0], np.unwrap(sph[:, 1]) if len(sph) else sph[:, 1], sph[:, 2]
    dts = np.gradient(jc_t) if len(jc_t) > 1 else np.ones_like(jc_t)
    dphi = np.gradient(phi) / dts if len(phi) > 1 else np.zeros_like(phi)
    dtheta = np.gradient(theta) / dts if len(theta) > 1 else np.zeros_like(theta)
    icm = np.column_stack([phi, theta, dphi, dtheta, rho])
    gt_t = np.asarray(gt_t, float)
    js_t = np.asarray(js_t, float)

    def at_gt(a):
        a = np.asarray(a, float).reshape(len(js_t), -1)
        if len(js_t) == 0:
            return np.zeros((len(gt_t), g.n))
        return np.column_stack([np.interp(gt_t, js_t, a[:, i]) for i in range(a.shape[1])])
    p_steer, p_sr = at_gt(js_steer), at_gt(js_steer_rate)
    p_dpos, p_dr = at_gt(js_drive_pos), at_gt(js_drive_rate)
    _, res = rigid_fit(g, p_steer, g.radius * (p_dr - g.f * p_sr))
    k = len(jc_t)
    from ..icm.potentials import clearance as _clearance
    from ..model.twist_space import singular_copies
    if k:
        pts = singular_copies(g, float(phi.min()), float(phi.max()))
        clr = _clearance(phi, theta, pts[:, :2], cfg.mpc.a, cfg.mpc.b)
    else:
        clr = np.zeros(0)
    return RunLog(cfg=cfg, t=jc_t, cmd=command_at(list(events), jc_t, cfg.cmd_vel_timeout),
                  steer=steer, steer_rate=sr, drive_rate=dr, icm=icm,
                  target=np.full((k, 3), np.nan), scale=np.ones(k), clearance=clr,
                  solve_ms=np.zeros(k), iterations=np.zeros(k), aligning=np.zeros(k, bool),
                  limited=np.zeros(k, bool), plant_t=gt_t, plant_steer=p_steer,
                  plant_steer_rate=p_sr, plant_drive_pos=p_dpos, plant_drive_rate=p_dr,
                  pose=np.asarray(gt_pose, float).reshape(-1, 3),
                  twist=np.asarray(gt_twist, float).reshape(-1, 3), residual=res,
                  events=list(events))
