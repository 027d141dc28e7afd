#!/usr/bin/env python3
"""
Where the slip energy on the MuJoCo plant comes from, and the creep floor under it.

For each controller on a sweep of the direction of travel (as ``bench/physics.py``: phi
from 0 to 2 pi in 8 s at fixed theta, 0.3 m/s; or a built-in sweep command), the friction
work is split
- by wheel, and along the wheel's heading (longitudinal) against along its axle (lateral);
- in time: within +-``--window`` s of the command passing a singular point (where a wheel's
  heading turns fast) against the rest (steady turning);
- by force: the work of the least-norm distribution of the net horizontal force and moment
  over the contact points (what moving the base needs) against the work of the rest (the
  internal force, which cancels across wheels).
The creep floor is what soft friction needs to carry the motion: soft contacts pass a
horizontal force F only with a creep u = F / b, so a motion that needs the net force m a and
the moment I alpha dissipates at least sum_i |F_i|^2 / b with F_i their least-norm
distribution over the contact points. b is measured on a steady circle of the same plant
(0.3 m/s, 0.3 rad/s, ideal rigid wheel states); the floor is computed in closed form for
the command and for each controller's realised motion (its true twist), and checked on the
same plant driven by the ideal rigid wheel states of the command (inverse kinematics, rates
the angle steps over the period, the joint limits lifted), away from the singular
crossings where those states ask for rates no wheel has.

    python bench/physics_split.py [--controllers pf,mpc,mpc_paper,mpc_route,per_wheel]
                                  [--theta 0.79] [--noise] [--kind-sweep SEED]
                                  [--window 0.25] [--json FILE]
"""

import argparse
import dataclasses
import json
import math
import os
import sys

from cob_mpc_base.config import default_config
from cob_mpc_base.evaluation import commands as cm
from cob_mpc_base.model.kinematics import inverse_twist
from cob_mpc_base.model.mujoco import MujocoPlant
from cob_mpc_base.model.twist_space import singular_points, to_sph
from cob_mpc_base.sim import closed_loop
from cob_mpc_base.tools.compare import available
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import physics as bench_physics  # noqa: E402  (the sweeps of bench/physics.py)


class RecordingPlant(MujocoPlant):
    """A MujocoPlant that keeps every physics step's sensor row."""

    def __init__(self, *a, **kw):
        self.rows = []
        super().__init__(*a, **kw)

    def _flush(self):
        if self._row:
            self.rows.append(self._buf[:self._row].copy())
        super()._flush()


def per_step(plant):
    """Return per-step, per-wheel arrays: slip u, force F (world), heading, axle, pos."""
    rows = np.concatenate(plant.rows)
    c, r = plant._cols, plant.g.radius
    found = rows[:, c['found']] > 0.5
    fl, nrm, t1 = rows[:, c['force']], rows[:, c['normal']], rows[:, c['tangent']]
    force = fl[..., 0:1] * nrm + fl[..., 1:2] * t1 + fl[..., 2:3] * np.cross(nrm, t1)
    force[~found] = 0.0
    centre = rows[:, c['centre']]
    rim = centre.copy()
    rim[..., 2] -= r
    pos = np.where(found[..., None], rows[:, c['pos']], rim)
    u = rows[:, c['linvel']] + np.cross(rows[:, c['angvel']], pos - centre)
    return {'u': u, 'F': force, 'heading': rows[:, c['heading']], 'axle': rows[:, c['axle']],
            'pos': pos, 'h': plant.h}


def split(s, t_steps, windows, window):
    """Return the energy split of one run's per-step data."""
    u, F, hd, ax, pos, h = s['u'], s['F'], s['heading'], s['axle'], s['pos'], s['h']
    hz = np.array([0.0, 0.0, 1.0])
    # horizontal directions of heading and axle (the base hardly tilts)
    hd = hd - hd[..., 2:3] * hz
    hd /= np.linalg.norm(hd, axis=-1, keepdims=True)
    ax = ax - ax[..., 2:3] * hz
    ax /= np.linalg.norm(ax, axis=-1, keepdims=True)
    p_long = -h * np.einsum('rij,rij->ri', F, hd) * np.einsum('rij,rij->ri', u, hd)
    p_lat = -h * np.einsum('rij,rij->ri', F, ax) * np.einsum('rij,rij->ri', u, ax)
    total = -h * (F[..., 0] * u[..., 0] + F[..., 1] * u[..., 1])            # (R, n)
    # least-norm distribution of the net horizontal force and moment (as the internal
    # force of the floor figures) and its work
    fx, fy = F[..., 0], F[..., 1]
    qx = pos[..., 0] - pos[..., 0].mean(axis=1, keepdims=True)
    qy = pos[..., 1] - pos[..., 1].mean(axis=1, keepdims=True)
    mz = (qx * fy - qy * fx).sum(axis=1)
    rr = (qx * qx + qy * qy).sum(axis=1)
    wm = (mz / np.where(rr > 0, rr, 1.0))[:, None]
    ext_x = fx.mean(axis=1, keepdims=True) - wm * qy
    ext_y = fy.mean(axis=1, keepdims=True) + wm * qx
    w_ext = -h * (ext_x * u[..., 0] + ext_y * u[..., 1])
    near = np.zeros(len(t_steps), dtype=bool)
    for tc in windows:
        near |= np.abs(t_steps - tc) <= window
    out = {
        'total': float(total.sum()),
        'per_wheel': total.sum(axis=0).round(4).tolist(),
        'long': float(p_long.sum()), 'lat': float(p_lat.sum()),
        'long_per_wheel': p_long.sum(axis=0).round(4).tolist(),
        'lat_per_wheel': p_lat.sum(axis=0).round(4).tolist(),
        'near_singular': float(total[near].sum()), 'steady': float(total[~near].sum()),
        'near_singular_s': float(near.sum() * h),
        'external_work': float(w_ext.sum()), 'internal_work': float((total - w_ext).sum()),
        'lat_slip_rms_steady': float(np.sqrt(np.mean(
            np.einsum('rij,rij->ri', u, ax)[~near] ** 2))),
        'long_slip_rms_steady': float(np.sqrt(np.mean(
            np.einsum('rij,rij->ri', u, hd)[~near] ** 2))),
        'net_force_rms_steady': float(np.sqrt(np.mean(
            (fx.sum(axis=1) ** 2 + fy.sum(axis=1) ** 2)[~near]))),
    }
    return out


def singular_times(cfg, events, delay=0.02):
    """Return the times the command passes a singular point (within 0.05 rad)."""
    sing = singular_points(cfg.geometry)
    out, last = [], -1.0
    for t, tw in events:
        rho, phi, theta = to_sph(*tw, cfg.geometry.d_max)
        if rho < 1e-6:
            continue
        d = np.hypot(np.angle(np.exp(1j * (sing[:, 0] - phi))), sing[:, 1] - theta)
        if d.min() < 0.05 and t - last > 0.3:
            out.append(t + delay)
            last = t
    return out


def closed_loop_run(cfg, events, duration, name):
    """Run the closed loop on a RecordingPlant; return (log, plant)."""
    made = {}

    def factory(model, *a, **kw):
        made['p'] = RecordingPlant(*a, **kw)
        return made['p']
    orig = closed_loop.make_plant
    closed_loop.make_plant = factory
    try:
        log = closed_loop.simulate(cfg, events, duration=duration, controller=name,
                                   plant_model='mujoco')
    finally:
        closed_loop.make_plant = orig
    return log, made['p']


def ideal_run(cfg, twists, dt, duration):
    """
    Drive the plant with the ideal rigid wheel states of ``twists`` (one per ``dt``).

    The setpoint sent at t is the wheel state of the twist at t + dt (where the wheels are
    to be one period later), its steer rates the angle steps over the period; the joint
    rate and acceleration limits are lifted (x100).
    """
    g = cfg.geometry
    lim = cfg.limits
    big = dataclasses.replace(lim, steer_rate=lim.steer_rate * 100,
                              steer_acc=lim.steer_acc * 100, drive_rate=lim.drive_rate * 100,
                              drive_acc=lim.drive_acc * 100)
    first = inverse_twist(g, *twists[0])
    p = RecordingPlant(g, big, dt=dt, delay=dt, steer=first.steer)
    prev = np.asarray(first.steer)
    steps = int(round(duration / dt))
    for k in range(steps):
        tw = twists[min(k + 1, len(twists) - 1)]
        wc = inverse_twist(g, *tw, prev_steer=prev)
        step = np.angle(np.exp(1j * (wc.steer - prev)))
        rate = step / dt
        drive = np.asarray(wc.drive_rate) + g.f * rate          # the coupling's share
        p.command(prev + step, rate, drive)
        prev = prev + step
        p.advance()
    return p


def creep_coefficient(cfg):
    """Return b [N s/m]: sum |F_i|^2 over the friction power on a steady circle."""
    tw = (0.3, 0.0, 0.3)
    p = ideal_run(cfg, [tw] * 300, 0.01, 2.5)
    s = per_step(p)
    sel = slice(len(s['u']) // 2, None)                        # after 1.25 s
    F, u = s['F'][sel], s['u'][sel]
    power = -(F[..., 0] * u[..., 0] + F[..., 1] * u[..., 1]).sum()
    return float((F[..., 0] ** 2 + F[..., 1] ** 2).sum() / power)


def floor_power(cfg, twists, dt, b, smooth=0.05):
    """
    Return the creep floor's power [W] per sample of a base-frame twist sequence.

    The net horizontal force m a and the moment I alpha of the motion (accelerations by
    finite differences, averaged over ``smooth`` seconds), distributed least-norm over the
    contact points (the steering axes), each passed with the creep |F_i| / b.
    """
    from cob_mpc_base.model.mujoco import PhysicsParams
    g, pp = cfg.geometry, PhysicsParams()
    n = g.n
    m = pp.total_mass(n)
    sx, sy, _ = pp.base_size
    q = g.axes - g.axes.mean(axis=0)
    inertia = pp.base_mass * (sx ** 2 + sy ** 2) / 12 + \
        (pp.module_mass + pp.wheel_mass) * float((q ** 2).sum())
    tw = np.asarray(twists, dtype=float)
    k = max(1, int(round(smooth / dt)))
    if k > 1:
        kernel = np.ones(k) / k
        tw = np.stack([np.convolve(tw[:, j], kernel, mode='same') for j in range(3)], axis=1)
    vx, vy, w = tw[:, 0], tw[:, 1], tw[:, 2]
    dvx, dvy, dw = (np.gradient(a, dt) for a in (vx, vy, w))
    ax, ay = dvx - w * vy, dvy + w * vx                         # base frame, CoM at the centre
    mz = inertia * dw
    rr = float((q ** 2).sum())
    fx = m * ax[:, None] / n - (mz / rr)[:, None] * q[None, :, 1]
    fy = m * ay[:, None] / n + (mz / rr)[:, None] * q[None, :, 0]
    return (fx ** 2 + fy ** 2).sum(axis=1) / b


def main(argv=None) -> int:
    """Run the split; print it; write JSON when asked."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--controllers', default='pf,mpc,mpc_paper,mpc_route,per_wheel')
    ap.add_argument('--theta', type=float, default=0.79)
    ap.add_argument('--noise', action='store_true', help='the noisy sweep (seed 1)')
    ap.add_argument('--kind-sweep', type=int, default=None,
                    help='the built-in sweep command of this seed instead of a phi sweep')
    ap.add_argument('--window', type=float, default=0.25,
                    help='half width of the windows around singular crossings [s]')
    ap.add_argument('--json')
    args = ap.parse_args(argv)
    cfg = default_config()
    if args.kind_sweep is not None:
        run = cm.sweep(args.kind_sweep, cfg)
        events, _, _ = run.sim_inputs()
        duration = run.duration
        label = f'kind sweep {args.kind_sweep}'
    else:
        events, duration = bench_physics.sweep(cfg, args.theta,
                                               bench_physics.NOISE if args.noise else 0.0,
                                               seed=1)
        label = f'{"noisy " if args.noise else ""}sweep theta {args.theta:g}'
    windows = singular_times(cfg, events)
    b = creep_coefficient(cfg)
    print(f'{label}: {duration:.1f} s, singular crossings at '
          + ', '.join(f'{t:.2f}' for t in windows) + f' s (windows +-{args.window:g} s); '
          f'creep coefficient b = {b:.0f} N s/m')
    doc = {'label': label, 'windows': windows, 'creep_coefficient': b, 'runs': {}}
    dt = cfg.period / 2
    times = np.arange(int(round(duration / dt)) + 2) * dt
    cmd = closed_loop.command_at(events, times, cfg.cmd_vel_timeout)
    cmd = [tuple(0.0 if math.isnan(v) else v for v in c) for c in cmd.tolist()]
    # cruise: from 1 s after the start to 0.5 s before the last command (start and stop
    # are accelerations of their own), away from the singular crossings (+-0.6 s: the
    # ideal states' transients there)
    t_end = events[-1][0] - 0.5

    def cruise(t):
        ok = (t > 1.0) & (t < t_end)
        for tc in windows:
            ok &= np.abs(t - tc) > 0.6
        return ok
    floor_cmd = floor_power(cfg, cmd, dt, b)
    cruise_s = float(np.sum((times > 1.0) & (times < t_end)) * dt)
    p = ideal_run(cfg, cmd, dt, duration)
    s = per_step(p)
    power = -(s['F'][..., 0] * s['u'][..., 0] + s['F'][..., 1] * s['u'][..., 1]).sum(axis=1)
    t_steps = (np.arange(len(power)) + 1) * p.h
    plant_w = float(power[cruise(t_steps)].mean())
    closed_w = float(floor_cmd[cruise(times + 2 * dt)].mean())
    doc['floor_command'] = {'ideal_plant_W': plant_w, 'closed_form_W': closed_w,
                            'cruise_s': cruise_s, 'ideal_plant_J': plant_w * cruise_s,
                            'closed_form_J': closed_w * cruise_s}
    print(f'creep floor of the commanded cruise ({cruise_s:.1f} s): ideal plant {plant_w:.4f} W '
          f'({plant_w * cruise_s:.3f} J), closed form {closed_w:.4f} W '
          f'({closed_w * cruise_s:.3f} J)')
    for name in [c.strip() for c in args.controllers.split(',') if c.strip()]:
        if available(cfg, name) is not None:
            continue
        log, plant = closed_loop_run(cfg, events, duration, name)
        t_steps = (np.arange(sum(len(r) for r in plant.rows)) + 1) * plant.h
        steps = per_step(plant)
        res = split(steps, t_steps, windows, args.window)
        # the same over the cruise part: the run's friction power, the work of its
        # external part, and the closed-form floor of its realised motion
        tp = np.asarray(log.plant_t)
        sel = cruise(t_steps)
        cut = {k: (v[sel] if k != 'h' else v) for k, v in steps.items()}
        cr = split(cut, t_steps[sel], [], 0.0)
        res['cruise_W'] = cr['total'] / (sel.sum() * plant.h)
        res['cruise_external_W'] = cr['external_work'] / (sel.sum() * plant.h)
        res['floor_motion_W'] = float(floor_power(cfg, log.twist, dt, b)[cruise(tp)].mean())
        res['speed_rms'] = float(np.sqrt(np.mean(log.twist[:, 0] ** 2 + log.twist[:, 1] ** 2)))
        doc['runs'][name] = res
    keys = ('total', 'long', 'lat', 'steady', 'near_singular', 'external_work',
            'internal_work', 'speed_rms', 'cruise_W', 'cruise_external_W', 'floor_motion_W')
    print(f'{"run":<12}' + ''.join(f'{k[:13]:>14}' for k in keys))
    for name, res in doc['runs'].items():
        print(f'{name:<12}' + ''.join(f'{res[k]:>14.4g}' for k in keys))
    print('per wheel (total / long / lat) [J]:')
    for name, res in doc['runs'].items():
        print(f'  {name:<10} {res["per_wheel"]} / {res["long_per_wheel"]} / '
              f'{res["lat_per_wheel"]}')
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as fh:
            json.dump(doc, fh, indent=2)
            fh.write('\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
