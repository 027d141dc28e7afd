"""
Pictures of closed-loop runs (matplotlib, Agg canvas, no pyplot state, no display needed).

``plot_compare`` is the paper's figure 4 made better: the ICM path of every controller in
the (phi, theta) plane over the map of the repulsive potentials, with the singular points
(and their 2 pi copies in view) and the targets; the steering rates of all wheels over time,
one panel per controller on a common scale; phi and theta over time. ``plot_run`` shows one
run: commanded against achieved twist, steering rates and the ICM path.
"""

import math
from typing import Dict, Mapping, NamedTuple, Optional, Sequence

import numpy as np

from ..icm.potentials import potential_value
from ..model.twist_space import fold_poles, singular_copies, to_sph
from ..sim.runlog import RunLog


class Style(NamedTuple):
    """How one controller is drawn: line colour, line style and legend label."""

    colour: str
    line: str
    label: str


# one entry per name of config.CONTROLLERS (a test checks it); other names get EXTRA_COLOURS
CONTROLLER_STYLES: Dict[str, Style] = {
    'mpc': Style('#1f77b4', '-', 'MPC (Gauss-Newton, local)'),
    'mpc_route': Style('#2ca02c', '--', 'MPC + least-steering route (default)'),
    'mpc_paper': Style('#9467bd', '-.', 'MPC, paper solver (PMP, K = 0.065)'),
    'pf': Style('#d62728', ':', 'PF (potential field)'),
    'per_wheel': Style('#7f7f7f', '-', 'per-wheel inverse kinematics, clamped per wheel'),
}
WHEEL_COLOURS = ('#ff7f0e', '#17becf', '#8c564b', '#e377c2', '#7f7f7f', '#bcbd22')
EXTRA_COLOURS = ('#ff7f0e', '#8c564b', '#17becf', '#e377c2')
TWIST_NAMES = (('vx', 'm/s'), ('vy', 'm/s'), ('w', 'rad/s'))


def _figure(w: float, h: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(w, h), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _style(name: str, i: int):
    style = CONTROLLER_STYLES.get(name)
    if style is None:
        return EXTRA_COLOURS[i % len(EXTRA_COLOURS)], '-', name
    return style


class _View:
    """
    One picture of the (phi, theta) plane: canonical points in a single 2 pi window.

    The ICM state may leave theta in [-pi/2, pi/2] (a route over a pole: (phi + pi,
    +-pi - theta) is the same ICM) and phi is unwrapped; every point is shown in its
    canonical form with phi in the window [lo, lo + 2 pi) centred on the data, and lines
    break where that makes them jump.
    """

    def __init__(self, phis: Sequence[np.ndarray], thetas: Sequence[np.ndarray]):
        p = np.concatenate([self.canonical(a, b)[0] for a, b in zip(phis, thetas)] or
                           [np.zeros(1)])
        p = p[np.isfinite(p)]
        c = math.atan2(np.sin(p).mean(), np.cos(p).mean()) if p.size else 0.0
        self.lo = c - math.pi

    @staticmethod
    def canonical(phi, theta):
        """Return (phi, theta) with theta folded into [-pi/2, pi/2]."""
        theta = np.asarray(theta, dtype=float)
        return fold_poles(phi, (theta + math.pi) % (2 * math.pi) - math.pi)

    def points(self, phi, theta):
        """Return canonical points with phi wrapped into the window."""
        p, t = self.canonical(phi, theta)
        return self.lo + (p - self.lo) % (2 * math.pi), t

    def series(self, x, phi, theta, gap: float = 1.0):
        """Return (x, phi, theta) in the view, NaN put in where the line jumps."""
        p, t = self.points(phi, theta)
        x = np.asarray(x, dtype=float)
        if len(p) < 2:
            return x, p, t
        ok = np.isfinite(p) & np.isfinite(t)
        d = np.hypot(np.diff(p), np.diff(t))
        jump = np.flatnonzero((d > gap) & ok[1:] & ok[:-1]) + 1
        return (np.insert(x, jump, np.nan), np.insert(p, jump, np.nan),
                np.insert(t, jump, np.nan))


def _moving(log: RunLog) -> np.ndarray:
    """Ticks where the base moves (the ICM matters), and not while aligning at start-up."""
    return (np.abs(log.icm[:, 4]) > 0.01) & ~np.asarray(log.aligning, bool)


def _target_points(runs: Mapping[str, RunLog], switches: Optional[Sequence[float]],
                   targets: Sequence[Sequence[float]]):
    """(phi, theta) of each target as the runs chose it (the representation driven to)."""
    out = []
    for k, tw in enumerate(targets):
        pts = []
        for log in runs.values():
            if switches is not None and k + 1 < len(switches):
                t_end = switches[k + 1]
            else:
                t_end = log.t[-1] if len(log.t) else 0.0
            sel = np.flatnonzero(log.t < t_end - 1e-9)
            tg = log.target[sel[-1]] if len(sel) else np.full(3, np.nan)
            if np.all(np.isfinite(tg[:2])) and abs(tg[2]) > 0:
                pts.append((float(tg[0]), float(tg[1])))
        if not pts:                                    # no log knows: the plain form
            d = next(iter(runs.values())).cfg.geometry.d_max
            rho, phi, theta = to_sph(*tw, d)
            pts.append((phi, theta))
        uniq = []
        for p in pts:
            if all(math.hypot(p[0] - q[0], p[1] - q[1]) > 1e-3 for q in uniq):
                uniq.append(p)
        out.append(uniq)
    return out


def _icm_panel(ax, cfg, view, paths, target_pts=(), start=None, title='ICM path'):
    """
    Draw the potential map, singular points, paths and targets into ax.

    ``paths``: [(phi, theta, colour, style, label)], already in the view's coordinates.
    """
    from matplotlib.colors import LogNorm
    from matplotlib.patches import Ellipse
    allphi = np.concatenate([np.asarray(ph, float) for ph, _, _, _, _ in paths]
                            + [np.array([p for tp in target_pts for p, _ in tp], float)])
    allphi = allphi[np.isfinite(allphi)]
    lo = float(allphi.min()) if allphi.size else -math.pi
    hi = float(allphi.max()) if allphi.size else math.pi
    mid, half = 0.5 * (lo + hi), max(0.56 * (hi - lo) + 0.1, 1.7)     # show some context
    lo = max(mid - half, view.lo - 0.3)
    hi = min(mid + half, view.lo + 2 * math.pi + 0.3)
    m = cfg.mpc
    pts = singular_copies(cfg.geometry, lo, hi)
    P, T = np.meshgrid(np.linspace(lo, hi, 400), np.linspace(-math.pi / 2, math.pi / 2, 220))
    U = potential_value(P, T, pts[:, :2], m.k_rep, m.r0, m.a, m.b)
    U = np.ma.masked_less_equal(U, 1e-6 * max(float(U.max()), 1e-12))
    if U.count():
        mesh = ax.pcolormesh(P, T, U, cmap='Greys', shading='auto', rasterized=True,
                             norm=LogNorm(vmin=max(float(U.min()), float(U.max()) * 1e-5),
                                          vmax=float(U.max())), alpha=0.75)
        cax = ax.inset_axes([0.015, 0.955, 0.28, 0.022])
        cb = ax.figure.colorbar(mesh, cax=cax, orientation='horizontal')
        cb.ax.tick_params(labelsize=7)
        cb.set_label(f'MPC potential (log scale; r0 = {m.r0:g}, a = {m.a:g}, b = {m.b:g})',
                     fontsize=7, labelpad=1)
    names = cfg.geometry.names
    pf = cfg.pf
    for i, (p, t, w) in enumerate(pts):
        if not lo <= p <= hi:
            continue
        ax.add_patch(Ellipse((p, t), 2 * pf.a * pf.d0, 2 * pf.b * pf.d0, fill=False,
                             ls=(0, (2, 3)), lw=0.7, color='#555555'))
        ax.plot(p, t, marker='X', ms=9, color='black', mec='white', mew=0.8, zorder=6)
        ax.annotate(f'{names[int(w)]}{"+" if t > 0 else "-"}', (p, t), xytext=(5, -11),
                    textcoords='offset points', fontsize=8, zorder=7)
    for ph, th, colour, style, label in paths:
        ax.plot(ph, th, style, color=colour, lw=2.0 if style != ':' else 2.4, label=label,
                zorder=4)
    if start is not None:
        ax.plot(*start, marker='s', ms=8, color='white', mec='black', zorder=8, ls='none',
                label='start')
    for k, tp in enumerate(target_pts):
        for j, (p, t) in enumerate(tp):
            ax.plot(p, t, marker='o', ms=15, mfc='none', mec='#d62728', mew=1.6, ls='none',
                    zorder=8, label='targets' if k == 0 and j == 0 else None)
            ax.annotate(f'T{k + 1}', (p, t), xytext=(8, 6), textcoords='offset points',
                        fontsize=10, fontweight='bold', color='#d62728', zorder=9)
    ax.plot([], [], 'X', color='black', ms=8, ls='none',
            label='singular point (wheel +/- rotation)')
    ax.plot([], [], ls=(0, (2, 3)), lw=0.8, color='#555555',
            label=f'PF repulsive region (d0 = {pf.d0:g})')
    ax.set_xlim(lo, hi)
    ax.set_ylim(-math.pi / 2, math.pi / 2)
    ax.set_xlabel('phi = atan2(vy, vx) [rad]  (direction of travel)')
    ax.set_ylabel('theta = atan2(w d_max, |v|) [rad]  (0: translation, ±pi/2: rotation)')
    ax.set_title(title, fontsize=11)
    ax.legend(loc='upper center', bbox_to_anchor=(0.5, -0.07), ncol=2, fontsize=8.5,
              framealpha=0.9)
    ax.grid(alpha=0.25)


def _switch_lines(ax, switches):
    for s in switches or ():
        ax.axvline(s, color='#aaaaaa', lw=0.8, ls='--', zorder=0)


def plot_compare(runs: Dict[str, RunLog], targets: Sequence[Sequence[float]], path: str,
                 switches: Optional[Sequence[float]] = None, title: Optional[str] = None,
                 figures: Optional[Mapping[str, Mapping]] = None) -> str:
    """
    Draw the comparison of several runs of one scenario into a PNG at ``path``.

    ``runs`` maps controller name to its RunLog (same events); ``targets`` are the target
    twists, ``switches`` their start times (plus the start of the stop); ``figures``
    (optional, name -> metrics.figures) adds max steer rate and reversals to the labels.
    """
    if not runs:
        raise ValueError('plot_compare needs at least one run')
    names = list(runs)
    first = runs[names[0]]
    cfg = first.cfg
    n_c = len(names)
    fig = _figure(17, max(9.0, 2.0 * (n_c + 2) + 1.0))
    gs = fig.add_gridspec(n_c + 2, 2, width_ratios=[1.25, 1.0], wspace=0.13, hspace=0.42,
                          left=0.05, right=0.985, top=0.93, bottom=0.17)
    ax_map = fig.add_subplot(gs[:, 0])
    ax_phi = fig.add_subplot(gs[0, 1])
    ax_th = fig.add_subplot(gs[1, 1], sharex=ax_phi)
    tpts = _target_points(runs, switches, targets)
    moving = {nm: _moving(runs[nm]) for nm in names}
    view = _View([np.where(moving[nm], runs[nm].icm[:, 0], np.nan) for nm in names]
                 + [np.array([p for tp in tpts for p, _ in tp])],
                 [runs[nm].icm[:, 1] for nm in names]
                 + [np.array([t for tp in tpts for _, t in tp])])
    tpts = [[tuple(float(v) for v in view.points(p, t)) for p, t in tp] for tp in tpts]
    paths = []
    for i, name in enumerate(names):
        log = runs[name]
        colour, style, label = _style(name, i)
        if figures and name in figures:
            f = figures[name]
            label += f"  (max |steer rate| {f['max_steer_rate']:.2f} rad/s, " \
                     f"{f['reversals']} reversals)"
        mv = moving[name]                   # NaN where at rest: the lines break there
        tt, ph, th = view.series(log.t, np.where(mv, log.icm[:, 0], np.nan),
                                 np.where(mv, log.icm[:, 1], np.nan))
        paths.append((ph, th, colour, style, label))
        ax_phi.plot(tt, ph, style, color=colour, lw=1.8, label=name)
        ax_th.plot(tt, th, style, color=colour, lw=1.8, label=name)
    start = None
    if len(first.icm):
        start = tuple(float(v) for v in view.points(first.icm[0, 0], first.icm[0, 1]))
    _icm_panel(ax_map, cfg, view, paths, tpts, start,
               '(a) ICM path in the (phi, theta) plane over the repulsive potentials')
    # targets over time
    if switches is not None:
        for k, tp in enumerate(tpts):
            a = switches[k]
            b = switches[k + 1] if k + 1 < len(switches) else first.t[-1]
            for p, t in tp[:1]:
                ax_phi.plot([a, b], [p, p], color='#d62728', lw=1.0, ls='--', alpha=0.8,
                            label='target' if k == 0 else None)
                ax_th.plot([a, b], [t, t], color='#d62728', lw=1.0, ls='--', alpha=0.8)
    for ax, lab in ((ax_phi, 'phi [rad]'), (ax_th, 'theta [rad]\n(canonical)')):
        _switch_lines(ax, switches)
        ax.set_ylabel(lab)
        ax.grid(alpha=0.25)
    ax_phi.set_title('(b) phi and theta over time (dashed red: targets; grey: target '
                     'switches)', fontsize=11)
    ax_phi.legend(loc='best', fontsize=8, ncol=min(n_c + 1, 5))
    ax_th.axhline(0, color='black', lw=0.5)
    # steering rates: one panel per controller, common y scale
    peak = max(float(np.nanmax(np.abs(runs[nm].steer_rate))) if runs[nm].steer_rate.size
               else 0.0 for nm in names)
    ylim = max(1.0, 1.08 * peak)
    wheel_names = cfg.geometry.names
    right = [ax_phi, ax_th]
    for i, name in enumerate(names):
        log = runs[name]
        ax = fig.add_subplot(gs[2 + i, 1], sharex=ax_phi)
        colour, _, _ = _style(name, i)
        for w in range(log.steer_rate.shape[1]):
            ax.plot(log.t, log.steer_rate[:, w], lw=1.1,
                    color=WHEEL_COLOURS[w % len(WHEEL_COLOURS)], label=wheel_names[w])
        m = float(np.nanmax(np.abs(log.steer_rate))) if log.steer_rate.size else 0.0
        ax.text(0.005, 0.93, f'{name}: max |steer rate| = {m:.2f} rad/s', transform=ax.transAxes,
                fontsize=9, va='top', color=colour, fontweight='bold',
                bbox={'facecolor': 'white', 'alpha': 0.8, 'edgecolor': 'none', 'pad': 1.5})
        ax.set_ylim(-ylim, ylim)
        ax.set_ylabel('steer rate\n[rad/s]')
        _switch_lines(ax, switches)
        ax.grid(alpha=0.25)
        if i == 0:
            ax.set_title('(c) steering rates of all wheels (commanded), same scale for every '
                         'controller', fontsize=11)
            ax.legend(loc='upper right', fontsize=8, ncol=len(wheel_names), title='wheel',
                      title_fontsize=8)
        right.append(ax)
    for ax in right[:-1]:
        ax.tick_params(labelbottom=False)
    right[-1].set_xlabel('time [s]')
    fig.suptitle(title or 'ICM controllers on one scenario: path, angles and steering rates',
                 fontsize=14, fontweight='bold')
    fig.savefig(path)
    return path


def plot_run(log: RunLog, path: str, title: str = '') -> str:
    """
    Draw one run into a PNG at ``path``.

    Left: commanded (dashed) against achieved (true plant) twist vx, vy, w and the
    commanded steering rates of all wheels over time; right: the ICM path in (phi, theta)
    over the potential map with the singular points.
    """
    cfg = log.cfg
    fig = _figure(16, 10)
    gs = fig.add_gridspec(4, 2, width_ratios=[1.15, 1.0], wspace=0.18, hspace=0.3,
                          left=0.06, right=0.985, top=0.92, bottom=0.16)
    axes = [fig.add_subplot(gs[0, 0])]
    for r in range(1, 4):
        axes.append(fig.add_subplot(gs[r, 0], sharex=axes[0]))
    for i, (nm, unit) in enumerate(TWIST_NAMES):
        ax = axes[i]
        if len(log.plant_t):
            ax.plot(log.plant_t, log.twist[:, i], color='#1f77b4', lw=1.6,
                    label='achieved (plant)')
        if len(log.t):
            ax.plot(log.t, log.cmd[:, i], color='black', lw=1.2, ls='--', label='commanded')
            timed_out = np.isnan(log.cmd).any(axis=1)
            if timed_out.any():
                lo, hi = ax.get_ylim()
                ax.fill_between(log.t, lo, hi, where=timed_out, color='#ff7f0e', alpha=0.12,
                                step='post', label='no command (stop)')
                ax.set_ylim(lo, hi)
        ax.set_ylabel(f'{nm} [{unit}]')
        ax.grid(alpha=0.25)
        ax.tick_params(labelbottom=False)
        if i == 0:
            ax.legend(loc='best', fontsize=8, ncol=3)
            ax.set_title('commanded vs achieved twist (base_link)', fontsize=11)
    ax = axes[3]
    names = cfg.geometry.names
    for w in range(log.steer_rate.shape[1] if log.steer_rate.ndim == 2 else 0):
        ax.plot(log.t, log.steer_rate[:, w], lw=1.1, color=WHEEL_COLOURS[w % 6], label=names[w])
    m = float(np.nanmax(np.abs(log.steer_rate))) if log.steer_rate.size else 0.0
    ax.set_title(f'commanded steering rates (max |rate| {m:.2f} rad/s, limit '
                 f'{cfg.limits.steer_rate:g})', fontsize=11)
    ax.set_ylabel('steer rate [rad/s]')
    ax.set_xlabel('time [s]')
    ax.grid(alpha=0.25)
    ax.legend(loc='upper right', fontsize=8, ncol=len(names), title='wheel', title_fontsize=8)
    # ICM path
    ax_map = fig.add_subplot(gs[:, 1])
    mv = _moving(log) if len(log.t) else np.zeros(0, bool)
    view = _View([np.where(mv, log.icm[:, 0], np.nan)], [log.icm[:, 1]])
    _, ph, th = view.series(log.t, np.where(mv, log.icm[:, 0], np.nan),
                            np.where(mv, log.icm[:, 1], np.nan))
    tp = []
    tg = log.target[mv] if len(log.target) == len(log.t) else np.zeros((0, 3))
    for row in tg:
        if not (np.all(np.isfinite(row[:2])) and abs(row[2]) > 0):
            continue
        q = tuple(float(v) for v in view.points(row[0], row[1]))
        if all(math.hypot(q[0] - o[0], q[1] - o[1]) > 0.05 for o in tp):
            tp.append(q)
    paths = [(ph, th, '#1f77b4', '-', f'ICM path ({cfg.controller})')]
    first = np.flatnonzero(mv)
    start = tuple(float(v) for v in view.points(log.icm[first[0], 0], log.icm[first[0], 1])) \
        if len(first) else None
    _icm_panel(ax_map, cfg, view, paths, [[p] for p in tp][:12], start,
               'ICM path in the (phi, theta) plane (while moving)')
    fig.suptitle(title or f'closed-loop run ({cfg.controller})', fontsize=14,
                 fontweight='bold')
    fig.savefig(path)
    return path
