"""
The physics plant: ``Plant``'s interface over a MuJoCo simulation of the base.

The drivers are modelled as on the robot and computed here, once per physics step: the
setpoint queue, transport delay and setpoint interpolation (steer angle and the drive
rate's rolling part) of the kinematic plant; the steer driver's servo law (``joint_state``
interface: commanded rate plus a position correction; ``velocity`` interface: the commanded
rate only) and the drive's commanded rate, each shaped by the joint rate and acceleration
limits into a reference; then velocity loops with inertia feed-forward and a torque limit:
proportional only for the drives (an integral term holds opposing torques between wheels
after each transient), with a bounded integral for the steer (it holds the steering torque
the drive force makes about the caster offset). The drive motor acts through the
steer/drive coupling of the gearbox. Measured joints are the motor-side positions and
rates; pose and twist are MuJoCo's true ones; ``residual`` is the rigid-fit residual of the
measured joints, as the kinematic plant reports it.

Besides, every physics step records what the wheels do to the floor: the slip of each
contact (longitudinal along the wheel heading, lateral along the axle), the horizontal
contact forces and the part of them that cancels across wheels (internal force), and the
power friction dissipates (slip energy); ``physics_log`` returns them per plant sample.
"""

from array import array
from collections import deque
import math
from typing import Dict, Optional, Sequence

import numpy as np

from .mjcf import build_mjcf, PhysicsParams
from ..plant import SetpointInput
from ...config import Geometry, Limits

MAX_SETPOINT_PERIOD = 0.1      # s: setpoints further apart than this count as this far
COMMAND_INTERFACES = ('joint_state', 'velocity')
PLANT_MODELS = ('kinematic', 'mujoco')   # the plant models a closed loop can run on
SETTLE_S = 0.5                 # s the base settles on its springs before time 0
INSTALL_HINT = 'pip install mujoco (it is in scripts/setup_venv.sh)'


class MujocoUnavailable(RuntimeError):
    """The Python package ``mujoco`` cannot be imported."""


def require_mujoco():
    """Return the ``mujoco`` module, or raise MujocoUnavailable with what to do."""
    try:
        import mujoco
    except ImportError as e:
        raise MujocoUnavailable(f'the MuJoCo plant needs the Python package mujoco, which '
                                f'cannot be imported ({e}); install it: {INSTALL_HINT}'
                                ) from None
    return mujoco


def _yaw_quat(yaw: float) -> list:
    return [math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)]


class MujocoPlant(SetpointInput):
    """The wheel modules and the base they carry, simulated by MuJoCo."""

    def __init__(self, geometry: Geometry, limits: Limits, dt: float = 0.01, delay: float = 0.01,
                 pose: Sequence[float] = (0.0, 0.0, 0.0), steer: Optional[Sequence[float]] = None,
                 position_gain: float = 10.0, noise_steer: float = 0.0, noise_rate: float = 0.0,
                 seed: int = 0, command_interface: str = 'joint_state',
                 steer_rate_bias: Optional[Sequence[float]] = None,
                 physics: Optional[PhysicsParams] = None, timestep: Optional[float] = None):
        mujoco = require_mujoco()
        if command_interface not in COMMAND_INTERFACES:
            raise ValueError(f'command_interface must be one of {", ".join(COMMAND_INTERFACES)}'
                             f', got {command_interface!r}')
        self._mj = mujoco
        self.g, self.lim, self.dt, self.delay = geometry, limits, float(dt), float(delay)
        self.params = p = physics or PhysicsParams()
        h = float(timestep or p.timestep)
        self.substeps = max(1, int(round(self.dt / h)))
        self.h = self.dt / self.substeps
        self.command_interface = command_interface
        self.kp = float(position_gain)
        self.noise_steer, self.noise_rate = float(noise_steer), float(noise_rate)
        self.rng = np.random.default_rng(seed)
        g, n = geometry, geometry.n
        self._bias = [0.0] * n if steer_rate_bias is None else \
            np.asarray(steer_rate_bias, dtype=float).reshape(n).tolist()
        self.model = m = mujoco.MjModel.from_xml_string(build_mjcf(g, p))
        m.opt.timestep = self.h
        self.data = d = mujoco.MjData(m)
        jid = [m.joint(name).id for name in g.steer_joints]
        wid = [m.joint(name).id for name in g.drive_joints]
        self._s_q = np.array([m.jnt_qposadr[j] for j in jid])
        self._w_q = np.array([m.jnt_qposadr[j] for j in wid])
        self._s_v = np.array([m.jnt_dofadr[j] for j in jid])
        self._w_v = np.array([m.jnt_dofadr[j] for j in wid])
        self._steer_body = np.array([m.body(w + '_steer').id for w in g.names])
        self._wheel_body = np.array([m.body(w + '_wheel').id for w in g.names])
        self._base = m.body('base').id
        self._s_ql, self._s_vl, self._w_vl = (a.tolist() for a in (self._s_q, self._s_v,
                                                                   self._w_v))
        self._steer_bl, self._wheel_bl = self._steer_body.tolist(), self._wheel_body.tolist()
        self._wheel_of_geom_l = [-1] * m.ngeom
        self._qf = [0.0] * m.nv
        self._wheel_of_geom = np.full(m.ngeom, -1)
        for i, w in enumerate(g.names):
            self._wheel_of_geom[m.geom(w + '_wheel').id] = i
            self._wheel_of_geom_l[m.geom(w + '_wheel').id] = i
        r = g.radius
        share = p.total_mass(n) / n
        self._jd = 0.4 * p.wheel_mass * (r + p.radius_margin) ** 2 + share * r * r + \
            p.drive_armature
        self._js = p.steer_inertia + p.wheel_mass * g.offset ** 2 + p.steer_armature
        self._c = g.coupling
        self._ax, self._ay = g.axes[:, 0].tolist(), g.axes[:, 1].tolist()
        # start: pose, steer angles; the base settles on its springs with the wheels held
        x, y, yaw = (float(v) for v in pose)
        d.qpos[0:3] = [x, y, p.base_height]
        d.qpos[3:7] = _yaw_quat(yaw)
        s0 = [0.0] * n if steer is None else [float(v) for v in np.asarray(steer).ravel()]
        if len(s0) != n:
            raise ValueError(f'steer needs {n} values, got {len(s0)}')
        d.qpos[self._s_q] = s0
        mujoco.mj_forward(m, d)
        self.t = 0.0
        self._tp = 0.0                 # time of the next physics step
        self._w0 = [0.0] * n
        self._ref_s, self._ref_d = [0.0] * n, [0.0] * n
        self._int_s = [0.0] * n        # steer loop: integral of the rate error [rad]
        self._queue = deque()
        self._active = (list(s0), [0.0] * n, [0.0] * n)
        self._since, self._period = 0.0, 0.02
        self._roll_from, self._roll = [0.0] * n, [0.0] * n   # drive rates' rolling part
        self._measuring = False
        for _ in range(int(round(SETTLE_S / self.h))):
            self._substep()
        # the settled state is kept (resetting it would start a transient), moved back to
        # the start position (the floor is the same everywhere); the drive positions count
        # from here
        d.qpos[0:2] = [x, y]
        mujoco.mj_forward(m, d)
        self._w0 = [w - self._c * q for w, q in zip(d.qpos[self._w_q].tolist(),
                                                    d.qpos[self._s_q].tolist())]
        self._tp, self._since = 0.0, 0.0
        if command_interface == 'velocity':    # no position loop: rate 0 (plus bias) from now
            self._active = ([math.nan] * n, list(self._bias), [0.0] * n)
            # its drive rolls only with the coupling from now: rate 0, no interpolation
            self._roll = [-self.g.f * b for b in self._bias]
            self._roll_from = self._roll
        self._measuring = True
        self._rec = {k: array('d') for k in (
            't', 'slip_long_rms', 'slip_long_max', 'slip_lat_rms', 'slip_lat_max',
            'internal_rms', 'internal_max', 'energy', 'normal_min', 'normal_max')}
        self._acc_reset()
        self._measure_now()

    # ------------------------------------------------------------------ stepping
    # (commands: ``SetpointInput``, as the kinematic plant)
    def step(self):
        """Advance one plant period and return the state."""
        self.advance()
        return self.state()

    def advance(self) -> None:
        """Advance one plant period (``substeps`` physics steps)."""
        self._acc_reset()
        for _ in range(self.substeps):
            self._substep()
        self.t += self.dt
        self._tp = self.t
        self._store()
        self._measure_now()

    def _substep(self) -> None:
        d = self.data
        while self._queue and self._queue[0][0] <= self._tp:
            self._active = self._queue.popleft()[1:]
            self._roll_from = self._roll
            gap = self._tp - self._since
            self._since = self._tp
            self._period = min(max(gap, self.dt), MAX_SETPOINT_PERIOD)
        s_cmd, sr_cmd, dr_cmd = self._active
        lead = self._tp - self._since - self._period
        h, lim, c = self.h, self.lim, self._c
        f = self.g.f
        # as the kinematic plant: the rolling part of the drive rate moves to the setpoint's
        # over one period, as the angle it belongs to does; the coupling's share goes with
        # the commanded steer rate
        frac = (self._tp + h - self._since) / self._period
        if frac >= 1.0:
            roll = [dc - f * r for dc, r in zip(dr_cmd, sr_cmd)]
        else:
            roll = [a + frac * (dc - f * r - a) for a, dc, r in zip(self._roll_from, dr_cmd,
                                                                    sr_cmd)]
        self._roll = roll
        kp = self.kp if self.command_interface == 'joint_state' else 0.0
        two_pi, pi = 2.0 * math.pi, math.pi
        smax, dmax = lim.steer_rate, lim.drive_rate
        ds, dd = lim.steer_acc * h, lim.drive_acc * h
        p = self.params
        ks, kd, js, jd = p.steer_gain, p.drive_gain, self._js, self._jd
        ts_max, td_max = p.steer_torque, p.drive_torque
        kis, wind = p.steer_stiffness, p.steer_windup
        # whole arrays to lists, then picked in Python: one numpy call each instead of a
        # fancy index per joint group (the driver code sets this plant's speed)
        qpos, qvel = d.qpos.tolist(), d.qvel.tolist()
        qs = [qpos[i] for i in self._s_ql]
        vs = [qvel[i] for i in self._s_vl]
        vw = [qvel[i] for i in self._w_vl]
        q_s, q_w, ref_s, ref_d, int_s = [], [], [], [], []
        for sc, src, rl, st, sv, wv, rs0, rd0, i0 in zip(s_cmd, sr_cmd, roll, qs, vs, vw,
                                                         self._ref_s, self._ref_d,
                                                         self._int_s):
            drc = rl + f * src
            err = sc + src * lead - st
            err = 0.0 if err != err else (err + pi) % two_pi - pi
            want = src + kp * err
            want = smax if want > smax else -smax if want < -smax else want
            dv = want - rs0
            rs = rs0 + (ds if dv > ds else -ds if dv < -ds else dv)
            want = dmax if drc > dmax else -dmax if drc < -dmax else drc
            dv = want - rd0
            rd = rd0 + (dd if dv > dd else -dd if dv < -dd else dv)
            acc_s, acc_d = (rs - rs0) / h, (rd - rd0) / h
            td = jd * (acc_d + c * acc_s) + kd * (rd - (wv - c * sv))
            td = td_max if td > td_max else -td_max if td < -td_max else td
            i0 += h * (rs - sv)
            i0 = wind if i0 > wind else -wind if i0 < -wind else i0
            ts = js * acc_s + ks * (rs - sv) + kis * i0 + c * td
            ts = ts_max if ts > ts_max else -ts_max if ts < -ts_max else ts
            q_s.append(ts - c * td)
            q_w.append(td)
            ref_s.append(rs)
            ref_d.append(rd)
            int_s.append(i0)
        self._ref_s, self._ref_d, self._int_s = ref_s, ref_d, int_s
        qf = self._qf
        for i, v in zip(self._s_vl, q_s):
            qf[i] = v
        for i, v in zip(self._w_vl, q_w):
            qf[i] = v
        d.qfrc_applied[:] = qf
        self._mj.mj_step(self.model, d)
        self._tp += h
        if self._measuring:
            self._measure_step()

    # ------------------------------------------------------------------ floor figures
    def _acc_reset(self) -> None:
        n = self.g.n
        self._a_long2, self._a_lat2 = [0.0] * n, [0.0] * n
        self._a_long_max, self._a_lat_max = [0.0] * n, [0.0] * n
        self._a_int2 = 0.0
        self._a_int_max = 0.0
        self._a_energy = 0.0
        self._a_fn_min = math.inf
        self._a_fn_max = 0.0

    def _measure_step(self) -> None:
        """Add one physics step's slip, forces and friction work to the period's figures."""
        d, n, h = self.data, self.g.n, self.h
        # contact forces on each wheel (world frame) and contact points, as floats: for a
        # handful of contacts scalar code is several times cheaper than numpy calls
        fx, fy, fz = [0.0] * n, [0.0] * n, [0.0] * n
        pts: list = [None] * n
        k = d.ncon
        if k:
            con = d.contact
            wheel_of = self._wheel_of_geom_l
            efc = d.efc_force.tolist()
            for (g1, g2), adr, fr, pos in zip(con.geom.tolist(), con.efc_address.tolist(),
                                              con.frame.tolist(), con.pos.tolist()):
                i, sign = wheel_of[g2], 1.0           # the force acts on geom2 along the frame
                if i < 0:
                    i, sign = wheel_of[g1], -1.0
                if i < 0 or adr < 0:
                    continue
                f0, f1, f2 = efc[adr:adr + 3]
                fx[i] += sign * (f0 * fr[0] + f1 * fr[3] + f2 * fr[6])
                fy[i] += sign * (f0 * fr[1] + f1 * fr[4] + f2 * fr[7])
                fz[i] += sign * (f0 * fr[2] + f1 * fr[5] + f2 * fr[8])
                pts[i] = pos
        xmat, cvel = d.xmat.tolist(), d.cvel.tolist()
        xm = [xmat[b] for b in self._steer_bl]       # rows of 9: columns heading, axle, z
        vel = [cvel[b] for b in self._wheel_bl]      # rotation, translation at subtree com
        rx, ry, rz = d.subtree_com[self._base].tolist()
        centres = None
        energy, slip_long, slip_lat, px, py = 0.0, [], [], [], []
        for i in range(n):
            pt = pts[i]
            if pt is None:                           # airborne: the lowest rim point
                if centres is None:
                    centres = d.xpos[self._wheel_body].tolist()
                cx, cy, cz = centres[i]
                pt = (cx, cy, cz - self.g.radius)
            wx, wy, wz, vx, vy, vz = vel[i]
            ax_, ay_, az_ = pt[0] - rx, pt[1] - ry, pt[2] - rz
            ux = vx + wy * az_ - wz * ay_
            uy = vy + wz * ax_ - wx * az_
            uz = vz + wx * ay_ - wy * ax_
            m = xm[i]
            slip_long.append(ux * m[0] + uy * m[3] + uz * m[6])
            slip_lat.append(ux * m[1] + uy * m[4] + uz * m[7])
            energy -= fx[i] * ux + fy[i] * uy
            px.append(pt[0])
            py.append(pt[1])
        # internal force: what is left of the horizontal forces after the least-norm
        # distribution of their net force and moment over the contact points
        mx, my = sum(px) / n, sum(py) / n
        nx, ny = sum(fx) / n, sum(fy) / n
        mz = rr = 0.0
        for i in range(n):
            qx, qy = px[i] - mx, py[i] - my
            mz += qx * fy[i] - qy * fx[i]
            rr += qx * qx + qy * qy
        wm = mz / rr if rr > 0 else 0.0
        f_int2 = 0.0
        for i in range(n):
            qx, qy = px[i] - mx, py[i] - my
            ex, ey = fx[i] - nx + wm * qy, fy[i] - ny - wm * qx
            f_int2 += ex * ex + ey * ey
        f_int2 /= n
        self._a_energy += h * energy
        a_l2, a_t2, a_lm, a_tm = self._a_long2, self._a_lat2, self._a_long_max, self._a_lat_max
        for i in range(n):
            sl, st = slip_long[i], slip_lat[i]
            a_l2[i] += sl * sl
            a_t2[i] += st * st
            sl, st = abs(sl), abs(st)
            if sl > a_lm[i]:
                a_lm[i] = sl
            if st > a_tm[i]:
                a_tm[i] = st
        self._a_int2 += f_int2
        if f_int2 > self._a_int_max:
            self._a_int_max = f_int2
        lo, hi = min(fz), max(fz)
        if lo < self._a_fn_min:
            self._a_fn_min = lo
        if hi > self._a_fn_max:
            self._a_fn_max = hi

    def _store(self) -> None:
        k, rec = self.substeps, self._rec
        rec['t'].append(self.t)
        rec['slip_long_rms'].extend([math.sqrt(v / k) for v in self._a_long2])
        rec['slip_lat_rms'].extend([math.sqrt(v / k) for v in self._a_lat2])
        rec['slip_long_max'].extend(self._a_long_max)
        rec['slip_lat_max'].extend(self._a_lat_max)
        rec['internal_rms'].append(math.sqrt(self._a_int2 / k))
        rec['internal_max'].append(math.sqrt(self._a_int_max))
        rec['energy'].append(self._a_energy)
        rec['normal_min'].append(self._a_fn_min)
        rec['normal_max'].append(self._a_fn_max)

    def physics_log(self) -> Dict[str, np.ndarray]:
        """
        Return the floor figures per plant sample since time 0, as arrays.

        ``t`` (P,) sample times; ``slip_long_rms``, ``slip_long_max``, ``slip_lat_rms``,
        ``slip_lat_max`` (P, n) per wheel over the physics steps of each sample period
        [m/s]; ``internal_rms``, ``internal_max`` (P,) the internal horizontal force (RMS
        over wheels of each wheel's share that cancels across wheels) [N]; ``energy`` (P,)
        friction work in each period [J]; ``normal_min``, ``normal_max`` (P,) the smallest
        and largest wheel load [N]; ``dt`` the physics step [s].
        """
        n = self.g.n
        out = {}
        for key, buf in self._rec.items():
            a = np.frombuffer(buf, dtype=float).copy()
            out[key] = a.reshape(-1, n) if key.startswith('slip') else a
        out['dt'] = np.array(self.h)
        return out

    # ------------------------------------------------------------------ measurement
    def _measure_now(self) -> None:
        """Read joints, pose and twist from the simulation (after a step)."""
        d, c = self.data, self._c
        qs = d.qpos[self._s_q].tolist()
        qw = d.qpos[self._w_q].tolist()
        vs = d.qvel[self._s_v].tolist()
        vw = d.qvel[self._w_v].tolist()
        self._steer, self._steer_rate = qs, vs
        self._drive_pos = [w - c * s - w0 for w, w0, s in zip(qw, self._w0, qs)]
        self._drive_rate = [w - c * s for w, s in zip(vw, vs)]
        qw0, _, _, qz = d.qpos[3:7].tolist()
        x, y = d.qpos[0:2].tolist()
        yaw = 2.0 * math.atan2(qz, qw0)
        self._pose = [x, y, yaw]
        vx_w, vy_w = d.qvel[0:2].tolist()
        wz = float(d.qvel[5])
        cy, sy = math.cos(yaw), math.sin(yaw)
        self._twist = [cy * vx_w + sy * vy_w, -sy * vx_w + cy * vy_w, wz]
        self.residual = self._fit_residual(qs, vs, self._drive_rate)

    def _fit_residual(self, steer, srate, drate) -> float:
        g, n = self.g, self.g.n
        f, radius, e = g.f, g.radius, g.offset
        scx = scy = srr = sbx = sby = sm = 0.0
        fit = []
        for st, sr, dr, ax, ay in zip(steer, srate, drate, self._ax, self._ay):
            cb, sb = math.cos(st), math.sin(st)
            vc = radius * (dr - f * sr)
            cx, cy = ax + e * sb, ay - e * cb
            bx, by = vc * cb, vc * sb
            fit.append((cx, cy, bx, by))
            scx += cx
            scy += cy
            srr += cx * cx + cy * cy
            sbx += bx
            sby += by
            sm += cx * by - cy * bx
        w = (sm - (scx * sby - scy * sbx) / n) / (srr - (scx * scx + scy * scy) / n)
        vx = (sbx + scy * w) / n
        vy = (sby - scx * w) / n
        res = sum([(vx - w * cy - bx) ** 2 + (vy + w * cx - by) ** 2 for cx, cy, bx, by in fit])
        return math.sqrt(res / n)

    @property
    def steer(self) -> np.ndarray:
        """Return the steer angles [rad] (a copy)."""
        return np.array(self._steer)

    @property
    def pose(self) -> np.ndarray:
        """Return the true base pose x, y, yaw in the world (a copy)."""
        return np.array(self._pose)

    @property
    def twist(self) -> np.ndarray:
        """Return the true base twist vx, vy, w in base_link (a copy)."""
        return np.array(self._twist)

    def sample(self, noisy: bool = True) -> tuple:
        """Return the fields of ``state`` as floats and lists (as ``Plant.sample``)."""
        steer, sr, dr = list(self._steer), list(self._steer_rate), list(self._drive_rate)
        if noisy and self.noise_steer > 0:
            noise = self.rng.normal(0.0, self.noise_steer, len(steer)).tolist()
            steer = [v + e for v, e in zip(steer, noise)]
        if noisy and self.noise_rate > 0:
            noise = self.rng.normal(0.0, self.noise_rate, len(sr)).tolist()
            sr = [v + e for v, e in zip(sr, noise)]
            noise = self.rng.normal(0.0, self.noise_rate, len(dr)).tolist()
            dr = [v + e for v, e in zip(dr, noise)]
        return (self.t, steer, sr, list(self._drive_pos), dr, list(self._pose),
                list(self._twist), self.residual)

    def state(self, noisy: bool = True):
        """Return the current state as a ``PlantState``."""
        from ..plant import PlantState
        t, steer, sr, dpos, dr, pose, twist, res = self.sample(noisy)
        return PlantState(t, np.array(steer), np.array(sr), np.array(dpos), np.array(dr),
                          np.array(pose), np.array(twist), res)
