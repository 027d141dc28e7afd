"""
What the wheels do to the floor, from the physics plant's sensors: slip, forces, energy.

``floor_figures`` computes the figures of many physics steps at once from the rows of
sensor data the plant buffers (one row per step, the sensors of ``mjcf.SENSORS``), with
numpy over all steps and wheels: per wheel, the slip of the contact point (the wheel's
material point there) along the steer body's heading (longitudinal) and axle (lateral);
the contact force on the wheel in the world frame; the work friction does on the contact
points; and the internal force, the part of the horizontal forces that cancels across
wheels (what is left after the least-norm distribution of their net force and moment over
the contact points, RMS over the wheels), and the part of the friction work that force
does (``energy_internal``: scrubbing; the rest is the work of the least-norm part, the creep
that carrying the motion needs). A wheel without contact has no force and its lowest rim
point stands in for the contact point.

``reference_step`` is the same computation for one step, written out per wheel from
MuJoCo's contact list and the bodies' com-based velocities: the readable formula the
batched one is held to.
"""

from typing import Dict

import numpy as np


def floor_figures(rows: np.ndarray, cols: Dict[str, np.ndarray], k: int, h: float,
                  radius: float) -> Dict[str, np.ndarray]:
    """
    Return the floor figures per plant period of ``rows`` (P * k physics steps).

    ``cols`` maps each sensor quantity (``heading``, ``axle``, ``centre``, ``linvel``,
    ``angvel``, ``found``, ``force``, ``pos``, ``normal``, ``tangent``) to its columns of
    ``rows``, (n, 3) or (n,) for ``found``; ``k`` physics steps of ``h`` seconds make one
    plant period. Keys as ``MujocoPlant.physics_log`` (without ``t`` and ``dt``).
    """
    n = cols['found'].shape[0]
    heading, axle = rows[:, cols['heading']], rows[:, cols['axle']]
    centre = rows[:, cols['centre']]
    found = rows[:, cols['found']] > 0.5                          # (R, n)
    fl = rows[:, cols['force']]
    nrm, t1 = rows[:, cols['normal']], rows[:, cols['tangent']]
    t2 = np.cross(nrm, t1)
    force = fl[..., 0:1] * nrm + fl[..., 1:2] * t1 + fl[..., 2:3] * t2
    force[~found] = 0.0
    pos = rows[:, cols['pos']]
    rim = centre.copy()
    rim[..., 2] -= radius
    pos = np.where(found[..., None], pos, rim)
    u = rows[:, cols['linvel']] + np.cross(rows[:, cols['angvel']], pos - centre)
    slip_long = np.einsum('rij,rij->ri', u, heading)
    slip_lat = np.einsum('rij,rij->ri', u, axle)
    fx, fy = force[..., 0], force[..., 1]
    energy = -(fx * u[..., 0] + fy * u[..., 1]).sum(axis=1)
    qx = pos[..., 0] - pos[..., 0].mean(axis=1, keepdims=True)
    qy = pos[..., 1] - pos[..., 1].mean(axis=1, keepdims=True)
    mz = (qx * fy - qy * fx).sum(axis=1)
    rr = (qx * qx + qy * qy).sum(axis=1)
    wm = np.divide(mz, rr, out=np.zeros_like(mz), where=rr > 0)[:, None]
    ex = fx - fx.mean(axis=1, keepdims=True) + wm * qy
    ey = fy - fy.mean(axis=1, keepdims=True) - wm * qx
    f_int2 = (ex * ex + ey * ey).sum(axis=1) / n
    energy_int = -(ex * u[..., 0] + ey * u[..., 1]).sum(axis=1)
    periods = rows.shape[0] // k
    sl, st = slip_long.reshape(periods, k, n), slip_lat.reshape(periods, k, n)
    fi, fz = f_int2.reshape(periods, k), force[..., 2].reshape(periods, k * n)
    return {
        'slip_long_rms': np.sqrt((sl * sl).sum(axis=1) / k),
        'slip_long_max': np.abs(sl).max(axis=1),
        'slip_lat_rms': np.sqrt((st * st).sum(axis=1) / k),
        'slip_lat_max': np.abs(st).max(axis=1),
        'internal_rms': np.sqrt(fi.sum(axis=1) / k),
        'internal_max': np.sqrt(fi.max(axis=1)),
        'energy': (h * energy).reshape(periods, k).sum(axis=1),
        'energy_internal': (h * energy_int).reshape(periods, k).sum(axis=1),
        'normal_min': fz.min(axis=1),
        'normal_max': np.maximum(fz.max(axis=1), 0.0),
    }


def reference_step(model, data, wheel_of_geom, steer_bodies, wheel_bodies, base: int,
                   radius: float) -> tuple:
    """
    Return one step's (slip_long, slip_lat, f_int2, energy rate, loads, internal rate).

    Read from MuJoCo's contact list, the contact forces and the bodies' com-based
    velocities after ``mj_step`` (all of the step's forward pass): lists of n floats for
    the slips [m/s] and the wheel loads [N], the squared internal force [N^2] and the
    power of friction on the contact points [W] and the part of it the internal force
    does [W]. ``wheel_of_geom`` maps geom ids to wheel indices (-1: not a wheel).
    """
    d = data
    n = len(steer_bodies)
    fx, fy, fz = [0.0] * n, [0.0] * n, [0.0] * n
    pts: list = [None] * n
    if d.ncon:
        con = d.contact
        efc = d.efc_force.tolist()
        for (g1, g2), adr, fr, pos in zip(con.geom.tolist(), con.efc_address.tolist(),
                                          con.frame.tolist(), con.pos.tolist()):
            i, sign = wheel_of_geom[g2], 1.0            # the force acts on geom2 along the frame
            if i < 0:
                i, sign = wheel_of_geom[g1], -1.0
            if i < 0 or adr < 0:
                continue
            f0, f1, f2 = efc[adr:adr + 3]
            fx[i] += sign * (f0 * fr[0] + f1 * fr[3] + f2 * fr[6])
            fy[i] += sign * (f0 * fr[1] + f1 * fr[4] + f2 * fr[7])
            fz[i] += sign * (f0 * fr[2] + f1 * fr[5] + f2 * fr[8])
            pts[i] = pos
    xmat, cvel = d.xmat.tolist(), d.cvel.tolist()
    rx, ry, rz = d.subtree_com[base].tolist()
    energy, slip_long, slip_lat, px, py, ux_, uy_ = 0.0, [], [], [], [], [], []
    for i in range(n):
        pt = pts[i]
        if pt is None:                                  # airborne: the lowest rim point
            cx, cy, cz = d.xpos[wheel_bodies[i]].tolist()
            pt = (cx, cy, cz - radius)
        wx, wy, wz, vx, vy, vz = cvel[wheel_bodies[i]]  # rotation, translation at the com
        ax_, ay_, az_ = pt[0] - rx, pt[1] - ry, pt[2] - rz
        ux = vx + wy * az_ - wz * ay_
        uy = vy + wz * ax_ - wx * az_
        uz = vz + wx * ay_ - wy * ax_
        m = xmat[steer_bodies[i]]                       # rows of 9: columns heading, axle, z
        slip_long.append(ux * m[0] + uy * m[3] + uz * m[6])
        slip_lat.append(ux * m[1] + uy * m[4] + uz * m[7])
        energy -= fx[i] * ux + fy[i] * uy
        ux_.append(ux)
        uy_.append(uy)
        px.append(pt[0])
        py.append(pt[1])
    mx, my = sum(px) / n, sum(py) / n
    nx, ny = sum(fx) / n, sum(fy) / n
    mz = rr = 0.0
    for i in range(n):
        qx, qy = px[i] - mx, py[i] - my
        mz += qx * fy[i] - qy * fx[i]
        rr += qx * qx + qy * qy
    wm = mz / rr if rr > 0 else 0.0
    f_int2 = energy_int = 0.0
    for i in range(n):
        qx, qy = px[i] - mx, py[i] - my
        ex, ey = fx[i] - nx + wm * qy, fy[i] - ny - wm * qx
        f_int2 += ex * ex + ey * ey
        energy_int -= ex * ux_[i] + ey * uy_[i]
    return slip_long, slip_lat, f_int2 / n, energy, fz, energy_int
