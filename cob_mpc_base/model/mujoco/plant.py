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
``record=False`` keeps none of them (a plant that runs for hours, as ``mock_plant``'s, would
otherwise grow by them without end).
The model's sensors (``mjcf.SENSORS``) give the raw quantities; each physics step copies
them into a buffer, and the figures are computed from it a hundred plant periods at a time,
with numpy over all steps and wheels at once (``floor_figures``). ``reference_step`` is the
same computation for one step, written out from MuJoCo's contact list, as a reference.
"""

from array import array
from collections import deque
import math
from typing import Dict, Optional, Sequence

import numpy as np

from .floor import floor_figures
from .mjcf import build_mjcf, PhysicsParams, SENSORS
from ..plant import fit_twist, SetpointInput
from ...config import Geometry, Limits

COMMAND_INTERFACES = ('joint_state', 'velocity')
PLANT_MODELS = ('kinematic', 'mujoco')   # the plant models a closed loop can run on
SETTLE_S = 0.5                 # s the base settles on its springs before time 0
INSTALL_HINT = 'pip install mujoco (it is in scripts/setup_venv.sh)'
FLUSH_PERIODS = 100            # plant periods of raw sensor rows per figure computation
REC_KEYS = ('slip_long_rms', 'slip_long_max', 'slip_lat_rms', 'slip_lat_max',
            'internal_rms', 'internal_max', 'energy', 'energy_internal', 'normal_min',
            'normal_max')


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
                 physics: Optional[PhysicsParams] = None, timestep: Optional[float] = None,
                 record: bool = True):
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
        self._s_ql, self._w_ql, self._s_vl, self._w_vl = (
            a.tolist() for a in (self._s_q, self._w_q, self._s_v, self._w_v))
        self._steer_bl, self._wheel_bl = self._steer_body.tolist(), self._wheel_body.tolist()
        self._wheel_of_geom_l = [-1] * m.ngeom
        for i, w in enumerate(g.names):
            self._wheel_of_geom_l[m.geom(w + '_wheel').id] = i
        # views of MjData's buffers (they stay in place): no attribute look-up per step
        self._qpos, self._qvel, self._sens = d.qpos, d.qvel, d.sensordata
        self._qfrc = d.qfrc_applied
        # where the drivers act: steer and drive of each wheel in turn
        self._torque_dofs = np.array([v for pair in zip(self._s_vl, self._w_vl) for v in pair])
        self._joints = list(zip(self._s_ql, self._s_vl, self._w_vl))
        # the sensors' columns, (n, dim) per quantity; the contact's 13 split by field
        cols = {}
        for suffix, _, dim in SENSORS:
            cols[suffix] = np.array([np.arange(dim) + m.sensor_adr[m.sensor(f'{w}_{suffix}').id]
                                     for w in g.names])
        con = cols.pop('contact')
        for key, a, b in (('found', 0, 1), ('force', 1, 4), ('pos', 4, 7), ('normal', 7, 10),
                          ('tangent', 10, 13)):
            cols[key] = con[:, a:b]
        cols['found'] = cols['found'][:, 0]
        self._cols = cols
        r = g.radius
        share = p.total_mass(n) / n
        self._jd = 0.4 * p.wheel_mass * (r + p.radius_margin) ** 2 + share * r * r + \
            p.drive_armature
        self._js = p.steer_inertia + p.wheel_mass * g.offset ** 2 + p.steer_armature
        self._c, self._f = g.coupling, g.f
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
        # per wheel: the steer and drive rate references [rad/s] and the steer loop's
        # integral of the rate error [rad]
        self._loops = [(0.0, 0.0, 0.0)] * n
        self._queue = deque()
        self._active = (list(s0), [0.0] * n, [0.0] * n)
        self._since, self._period = 0.0, 0.02
        self._roll_from, self._roll = [0.0] * n, [0.0] * n   # drive rates' rolling part
        self._measuring = False
        # the driver's constants, unpacked once per physics step
        lim = limits
        self._drv = (self.h, g.f, self._c, self.kp if command_interface == 'joint_state' else 0.0,
                     lim.steer_rate, lim.drive_rate, lim.steer_acc * self.h,
                     lim.drive_acc * self.h, p.steer_gain, p.drive_gain, self._js, self._jd,
                     p.steer_torque, p.drive_torque, p.steer_stiffness, p.steer_windup)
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
        self._measuring = bool(record)   # the floor figures kept per sample (physics_log)
        self._t_rec = array('d')                    # sample times
        self._chunks = []                           # floor figures, FLUSH_PERIODS at a time
        self._buf = np.empty((FLUSH_PERIODS * self.substeps, m.nsensordata))
        self._row = 0
        self._measure_now()

    # ------------------------------------------------------------------ stepping
    # (commands: ``SetpointInput``, as the kinematic plant)
    def step(self):
        """Advance one plant period and return the state."""
        self.advance()
        return self.state()

    def advance(self) -> None:
        """Advance one plant period (``substeps`` physics steps)."""
        for _ in range(self.substeps):
            self._substep()
        self.t += self.dt
        self._tp = self.t
        if self._measuring:
            self._t_rec.append(self.t)
            if self._row == len(self._buf):
                self._flush()
        self._measure_now()

    def _substep(self) -> None:
        tp = self._tp
        queue = self._queue
        if queue and queue[0][0] <= tp:
            self._take_setpoints(tp)
        s_cmd, sr_cmd, _ = self._active
        h, f, c, kp, smax, dmax, ds, dd, ks, kd, js, jd, ts_max, td_max, kis, wind = self._drv
        # as the kinematic plant: the drive rates' rolling part interpolated over the
        # setpoint period (``_rolling``); the coupling's share goes with the commanded
        # steer rate
        roll = self._rolling(tp + h)
        lead = tp - self._since - self._period
        two_pi, pi = 2.0 * math.pi, math.pi
        # the whole state vectors as lists, picked in the loop: one numpy call each
        qpos, qvel = self._qpos.tolist(), self._qvel.tolist()
        torques, loops = [], []
        for sc, src, rl, (js_q, js_v, jw_v), (rs0, rd0, i0) in zip(
                s_cmd, sr_cmd, roll, self._joints, self._loops):
            st, sv, wv = qpos[js_q], qvel[js_v], qvel[jw_v]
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
            torques.append(ts - c * td)             # on the steer joint, and the drive
            torques.append(td)
            loops.append((rs, rd, i0))
        self._loops = loops
        self._qfrc[self._torque_dofs] = torques
        self._mj.mj_step(self.model, self.data)
        self._tp = tp + h
        if self._measuring:                         # the sensors of the step just taken
            self._buf[self._row] = self._sens
            self._row += 1

    # ------------------------------------------------------------------ floor figures
    def _flush(self) -> None:
        """Compute the floor figures of the buffered physics steps (whole periods)."""
        rows = self._row
        if rows:
            self._chunks.append(floor_figures(self._buf[:rows], self._cols, self.substeps,
                                              self.h, self.g.radius))
        self._row = 0

    def physics_log(self) -> Dict[str, np.ndarray]:
        """
        Return the floor figures per plant sample since time 0, as arrays.

        ``t`` (P,) sample times; ``slip_long_rms``, ``slip_long_max``, ``slip_lat_rms``,
        ``slip_lat_max`` (P, n) per wheel over the physics steps of each sample period
        [m/s]; ``internal_rms``, ``internal_max`` (P,) the internal horizontal force (RMS
        over wheels of each wheel's share that cancels across wheels) [N]; ``energy`` (P,)
        friction work in each period [J] and ``energy_internal`` (P,) the part of it the
        internal force does (scrubbing) [J]; ``normal_min``, ``normal_max`` (P,) the
        smallest and largest wheel load [N]; ``dt`` the physics step [s].
        """
        self._flush()
        n = self.g.n
        out = {'t': np.frombuffer(self._t_rec, dtype=float).copy()}
        for key in REC_KEYS:
            parts = [c[key] for c in self._chunks]
            shape = (0, n) if key.startswith('slip') else (0,)
            out[key] = np.concatenate(parts) if parts else np.zeros(shape)
        out['dt'] = np.array(self.h)
        return out

    # ------------------------------------------------------------------ measurement
    def _measure_now(self) -> None:
        """Read joints, pose and twist from the simulation (after a step)."""
        c = self._c
        qpos, qvel = self._qpos.tolist(), self._qvel.tolist()
        qs = [qpos[i] for i in self._s_ql]
        qw = [qpos[i] for i in self._w_ql]
        vs = [qvel[i] for i in self._s_vl]
        vw = [qvel[i] for i in self._w_vl]
        self._steer, self._steer_rate = qs, vs
        self._drive_pos = [w - c * s - w0 for w, w0, s in zip(qw, self._w0, qs)]
        self._drive_rate = [w - c * s for w, s in zip(vw, vs)]
        x, y, _, qw0, _, _, qz = qpos[0:7]
        yaw = 2.0 * math.atan2(qz, qw0)
        self._pose = [x, y, yaw]
        vx_w, vy_w = qvel[0:2]
        wz = qvel[5]
        cy, sy = math.cos(yaw), math.sin(yaw)
        self._twist = [cy * vx_w + sy * vy_w, -sy * vx_w + cy * vy_w, wz]
        g = self.g
        self.residual = fit_twist(qs, vs, self._drive_rate, self._ax, self._ay,
                                  g.f, g.radius, g.offset)[3]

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
