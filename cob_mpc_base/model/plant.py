"""
Kinematic plant model: 8 actuators with limits, transport delay, coupling, base motion.

Steer actuators follow the commanded rate plus a position correction towards the commanded
angle (a setpoint's angle is where the wheel is to be one setpoint period after it takes
effect: the correction pulls towards the point moving there at the commanded rate, as a servo
drive interpolating its setpoints does). Drive actuators interpolate alike: a setpoint's
drive rate belongs to its angle, so its rolling part (the rate minus the coupling's share of
the commanded steer rate) moves from where it was to the new value over one setpoint period,
as the angle does, and the coupling's share follows the commanded steer rate. Both are
clipped to the rate limit and then to the acceleration limit, so the plant never exceeds its
limits whatever it is sent.
Commands take effect after the transport delay. The base moves with the least-squares
twist of the four contact-point velocities; the fit residual is the slip the wheels would
fight with.

``command_interface`` says what kind of driver the plant stands for: ``joint_state`` (the
default) follows position targets with the commanded rates as feed-forward, as above;
``velocity`` is a driver in velocity mode, which ignores positions and realises the
commanded rates only, plus ``steer_rate_bias`` (an uncalibrated velocity loop): nothing
corrects the steer angles but the commands. The drive interpolates its rate in either
interface alike.
"""

from collections import deque
from dataclasses import dataclass
import math
from typing import Optional, Sequence

import numpy as np

from ..config import Geometry, Limits

MAX_SETPOINT_PERIOD = 0.1      # s: setpoints further apart than this count as this far
COMMAND_INTERFACES = ('joint_state', 'velocity')


@dataclass
class PlantState:
    """What the plant shows after a step (arrays of length n, twist in base_link)."""

    t: float
    steer: np.ndarray
    steer_rate: np.ndarray
    drive_pos: np.ndarray
    drive_rate: np.ndarray
    pose: np.ndarray
    twist: np.ndarray
    residual: float


def _list_property(name: str, doc: str) -> property:
    """
    Make an array attribute stored as the list of floats ``_<name>``.

    The plant steps with scalar math on lists (see ``Plant.advance``); reading the
    attribute returns a new array, assigning it stores a copy.
    """
    attr = '_' + name

    def get(self) -> np.ndarray:
        return np.array(getattr(self, attr))

    def put(self, value) -> None:
        setattr(self, attr, np.asarray(value, dtype=float).ravel().tolist())
    return property(get, put, doc=doc)


class SetpointInput:
    """
    The command side of a plant model: setpoints queued for the transport delay.

    Shared by ``Plant`` and the physics plant; the class using it sets ``g`` (geometry),
    ``t`` (now), ``dt`` (the plant period), ``_f`` (the geometry's ``f``: the drive rate per
    steer rate of the coupling and the caster offset), ``delay``, ``command_interface``,
    ``_bias`` (the velocity loops' steer rate bias), ``_queue`` (a deque of (time it takes
    effect, steer, steer_rate, drive_rate)), ``_active`` (the setpoint in effect), ``_since`` and
    ``_period`` (when it took effect and the setpoint period it is interpolated over) and
    ``_roll``, ``_roll_from`` (the drive rates' rolling part, now and when the setpoint took
    effect). ``_take_setpoints`` and ``_rolling`` are the setpoint interpolation both plants
    step with.
    """

    def command(self, steer, steer_rate, drive_rate, t: Optional[float] = None) -> bool:
        """Queue a setpoint (sent at time t, default now). Malformed input is refused."""
        n = self.g.n
        try:
            s, sr, dr = (np.asarray(v, dtype=float).reshape(n)
                         for v in (steer, steer_rate, drive_rate))
        except (ValueError, TypeError):
            return False
        return self.command_lists(s.tolist(), sr.tolist(), dr.tolist(), t)

    def command_lists(self, steer: list, steer_rate: list, drive_rate: list,
                      t: Optional[float] = None) -> bool:
        """
        Queue a setpoint given as lists of n floats each (what ``command`` makes of it).

        For callers that hold the setpoint as lists already (the simulation loop, which
        logs them too): no conversion. The lists are kept (not copied) until the setpoint
        is replaced, so they must not be changed afterwards. Non-finite rates are refused.
        A ``velocity`` plant ignores ``steer`` and realises ``steer_rate`` plus its bias.
        """
        if not (all(map(math.isfinite, steer_rate)) and all(map(math.isfinite, drive_rate))):
            return False
        if self.command_interface == 'velocity':
            steer = [math.nan] * len(steer_rate)
            steer_rate = [v + b for v, b in zip(steer_rate, self._bias)]
        nan = math.nan                                # NaN position: follow the rate only
        s = [v if math.isfinite(v) else nan for v in steer]
        self._queue.append(((self.t if t is None else t) + self.delay - 1e-9, s, steer_rate,
                            drive_rate))
        return True

    @property
    def steer_rate_bias(self) -> np.ndarray:
        """Steer rate bias of the velocity loops [rad/s] (a copy; ``velocity`` plants only)."""
        return np.array(self._bias)

    def _take_setpoints(self, now: float) -> tuple:
        """
        Put the setpoints due at ``now`` into effect; return the active (steer, rate, drive).

        The period a setpoint is interpolated over is the time since the one before, at
        least one plant period and at most MAX_SETPOINT_PERIOD.
        """
        queue = self._queue
        while queue and queue[0][0] <= now:
            self._active = queue.popleft()[1:]
            self._roll_from = self._roll
            gap = now - self._since
            self._since = now
            self._period = min(max(gap, self.dt), MAX_SETPOINT_PERIOD)
        return self._active

    def _rolling(self, end: float) -> list:
        """
        Return (and keep) the drive rates' rolling part for a step ending at ``end``.

        The rolling part of a drive rate (the rate minus the coupling's share of the
        commanded steer rate) moves from where it was to the active setpoint's over one
        setpoint period, as the angle it belongs to does (where the step ends); the
        coupling's share goes with the commanded steer rate. Holding the whole rate from
        the start instead would pair the new wheel speeds with the old angles for a period:
        a sawtooth of slip that no drive interpolating its setpoints has.
        """
        _, sr_cmd, dr_cmd = self._active
        f = self._f
        frac = (end - self._since) / self._period
        if frac >= 1.0:
            roll = [dc - f * r for dc, r in zip(dr_cmd, sr_cmd)]
        else:
            roll = [a + frac * (dc - f * r - a) for a, dc, r in zip(self._roll_from, dr_cmd,
                                                                    sr_cmd)]
        self._roll = roll
        return roll


def fit_twist(steer, srate, drate, ax, ay, f: float, radius: float, e: float) -> tuple:
    """
    Return the least-squares twist of the wheels and its residual: vx, vy, w, rms [m/s].

    Scalar Python over lists of floats (steer angles, steer and drive rates, steering axis
    positions ``ax``, ``ay``), the same fit as ``kinematics.rigid_fit``: each contact point
    (the axis plus the caster offset ``e`` across the heading) moves at the wheel's rolling
    speed ``radius * (drate - f * srate)`` along its heading (``f`` the coupling).
    """
    n = len(steer)
    scx = scy = srr = sbx = sby = sm = 0.0
    fit = []
    for st, sr, dr, px, py in zip(steer, srate, drate, ax, ay):
        cb, sb = math.cos(st), math.sin(st)
        vc = radius * (dr - f * sr)
        cx, cy = px + e * sb, py - e * cb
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
    return vx, vy, w, math.sqrt(res / n)


class Plant(SetpointInput):
    """The wheel modules and the base they carry."""

    def __init__(self, geometry: Geometry, limits: Limits, dt: float = 0.01, delay: float = 0.01,
                 pose: Sequence[float] = (0.0, 0.0, 0.0), steer: Optional[Sequence[float]] = None,
                 position_gain: float = 10.0, noise_steer: float = 0.0, noise_rate: float = 0.0,
                 seed: int = 0, command_interface: str = 'joint_state',
                 steer_rate_bias: Optional[Sequence[float]] = None):
        if command_interface not in COMMAND_INTERFACES:
            raise ValueError(f'command_interface must be one of {", ".join(COMMAND_INTERFACES)}'
                             f', got {command_interface!r}')
        self.g, self.lim, self.dt, self.delay = geometry, limits, float(dt), float(delay)
        self._ax, self._ay = geometry.axes[:, 0].tolist(), geometry.axes[:, 1].tolist()
        self._f = geometry.f
        n = geometry.n
        self.t = 0.0
        # the state is kept as lists of floats (see ``advance``); the array attributes
        # (steer, steer_rate, ...) are properties that copy them out
        self.steer = np.zeros(n) if steer is None else steer
        self.steer_rate = np.zeros(n)
        self.drive_pos = np.zeros(n)
        self.drive_rate = np.zeros(n)
        self.pose = pose
        self.twist = np.zeros(3)
        self.residual = 0.0
        self.kp = float(position_gain)
        self.noise_steer, self.noise_rate = float(noise_steer), float(noise_rate)
        self.rng = np.random.default_rng(seed)
        self._queue = deque()          # (time it takes effect, steer, steer_rate, drive_rate)
        self._active = (list(self._steer), [0.0] * n, [0.0] * n)
        self._since, self._period = 0.0, 0.02
        self.command_interface = command_interface
        self._bias = [0.0] * n if steer_rate_bias is None else \
            np.asarray(steer_rate_bias, dtype=float).reshape(n).tolist()
        if command_interface == 'velocity':    # no position loop: rate 0 (plus bias) at start
            self._active = ([math.nan] * n, list(self._bias), [0.0] * n)
        # drive rates' rolling part (rate minus the coupling's share of the steer rate), from
        # the setpoint active at start: a velocity plant's drive starts at rate 0, too
        self._roll = [dr - self._f * sr for sr, dr in zip(self._active[1], self._active[2])]
        self._roll_from = self._roll

    steer = _list_property('steer', 'Steer angles [rad] (a copy).')
    steer_rate = _list_property('steer_rate', 'Steer rates [rad/s] (a copy).')
    drive_pos = _list_property('drive_pos', 'Drive positions [rad] (a copy).')
    drive_rate = _list_property('drive_rate', 'Drive rates [rad/s] (a copy).')
    pose = _list_property('pose', 'Base pose x, y, yaw in the world (a copy).')
    twist = _list_property('twist', 'Base twist vx, vy, w in base_link (a copy).')

    def step(self) -> PlantState:
        """Advance one plant period."""
        self.advance()
        return self.state()

    def advance(self) -> None:
        """
        Advance one plant period without building a PlantState.

        Written with scalar math per wheel: for four wheels this is several times faster
        than numpy's per-call overhead, which matters for replays far faster than real time.
        """
        queue = self._queue
        if queue and queue[0][0] <= self.t:        # (else ``_take_setpoints`` does nothing)
            self._take_setpoints(self.t)
        s_cmd, sr_cmd, dr_cmd = self._active
        # the drive rate's rolling part interpolated over the setpoint period: ``_rolling``,
        # taken in the wheels' loop below (the same operations; a test holds them together)
        frac = (self.t + self.dt - self._since) / self._period
        full = frac >= 1.0
        roll = []
        # A setpoint's angle is where the wheel is to be one setpoint period after it took
        # effect, its rate how to get there: the position loop pulls towards that moving
        # point (as a servo drive interpolating its setpoints), not to the end point early.
        lead = self.t - self._since - self._period
        dt, lim, g = self.dt, self.lim, self.g
        kp, two_pi, pi = self.kp, 2.0 * math.pi, math.pi
        smax, dmax = lim.steer_rate, lim.drive_rate
        ds, dd = lim.steer_acc * dt, lim.drive_acc * dt
        half_dt = 0.5 * dt
        f, radius, e = self._f, g.radius, g.offset
        steer, srate, dpos, drate = [], [], [], []
        # ``fit_twist`` of the new state, its sums taken in the same loop (the same
        # operations in the same order; test_core_cycle_fast_paths holds the two together)
        scx = scy = srr = sbx = sby = sm = 0.0
        fit = []
        cos, sin = math.cos, math.sin
        # clipping written as conditionals: the same values as min(max(v, -m), m), cheaper
        for sc, src, dc, a, st0, sr0, dp0, dr0, px, py in zip(
                s_cmd, sr_cmd, dr_cmd, self._roll_from, self._steer, self._steer_rate,
                self._drive_pos, self._drive_rate, self._ax, self._ay):
            rl = dc - f * src if full else a + frac * (dc - f * src - a)
            roll.append(rl)
            drc = rl + f * src
            err = sc + src * lead - st0
            err = 0.0 if err != err else (err + pi) % two_pi - pi
            want = src + kp * err
            want = smax if want > smax else -smax if want < -smax else want
            dv = want - sr0
            sr = sr0 + (ds if dv > ds else -ds if dv < -ds else dv)
            want = dmax if drc > dmax else -dmax if drc < -dmax else drc
            dv = want - dr0
            dr = dr0 + (dd if dv > dd else -dd if dv < -dd else dv)
            st = st0 + half_dt * (sr0 + sr)
            steer.append(st)
            srate.append(sr)
            dpos.append(dp0 + half_dt * (dr0 + dr))
            drate.append(dr)
            cb, sb = cos(st), sin(st)
            vc = radius * (dr - f * sr)
            cx, cy = px + e * sb, py - e * cb
            bx, by = vc * cb, vc * sb
            fit.append((cx, cy, bx, by))
            scx += cx
            scy += cy
            srr += cx * cx + cy * cy
            sbx += bx
            sby += by
            sm += cx * by - cy * bx
        self._roll = roll
        self._steer, self._steer_rate, self._drive_pos, self._drive_rate = \
            steer, srate, dpos, drate
        n = len(steer)
        w = (sm - (scx * sby - scy * sbx) / n) / (srr - (scx * scx + scy * scy) / n)
        vx = (sbx + scy * w) / n
        vy = (sby - scx * w) / n
        res = sum([(vx - w * cy - bx) ** 2 + (vy + w * cx - by) ** 2
                   for cx, cy, bx, by in fit])
        self.residual = math.sqrt(res / n)
        self._twist = [vx, vy, w]
        # odometry.integrate_pose, on lists
        x, y, yaw = self._pose
        mid = yaw + 0.5 * w * dt
        c, s = math.cos(mid), math.sin(mid)
        self._pose = [x + (c * vx - s * vy) * dt, y + (s * vx + c * vy) * dt, yaw + w * dt]
        self.t += dt

    def sample(self, noisy: bool = True) -> tuple:
        """
        Return the fields of ``state`` as floats and new lists of floats (no arrays).

        Measurement noise is added when configured, with the same random draws as ``state``.
        """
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

    def sample_into(self, buf) -> None:
        """
        Append the fields of ``sample`` to ``buf`` (an ``array.array('d')``), flattened.

        The same numbers in the same order as ``sample`` (t, steer, steer rates, drive
        positions, drive rates, pose, twist, residual), without the copies it makes, for
        the simulation loop's log; with measurement noise configured, ``sample`` itself
        (the same random draws).
        """
        if self.noise_steer > 0 or self.noise_rate > 0:
            t, steer, sr, dpos, dr, pose, twist, res = self.sample()
            buf.fromlist([t, *steer, *sr, *dpos, *dr, *pose, *twist, res])
            return
        buf.append(self.t)
        buf.fromlist(self._steer)
        buf.fromlist(self._steer_rate)
        buf.fromlist(self._drive_pos)
        buf.fromlist(self._drive_rate)
        buf.fromlist(self._pose)
        buf.fromlist(self._twist)
        buf.append(self.residual)

    def state(self, noisy: bool = True) -> PlantState:
        """Return the current state; measurement noise is added when configured."""
        t, steer, sr, dpos, dr, pose, twist, res = self.sample(noisy)
        return PlantState(t, np.array(steer), np.array(sr), np.array(dpos), np.array(dr),
                          np.array(pose), np.array(twist), res)


class PositionSetpoints:
    """
    Position setpoints of a position controller, interpolated as a servo drive does.

    For drivers that get positions only (no rates): a new setpoint is approached from where
    the interpolation stands, at the rate that gets there in the interval since the one
    before, and then held (a position controller keeps its last command). ``command``
    gives a ``joint_state`` plant the position and rate of each plant step. Angle
    differences are taken the short way round; without an interval in
    (0, MAX_SETPOINT_PERIOD] (the first setpoint, or one after a long gap) it is a step.
    """

    def __init__(self, start: Sequence[float]):
        self._start = [float(v) for v in start]
        self._end, self._rate = list(self._start), [0.0] * len(self._start)
        self._t0, self._length = 0.0, 0.0

    def at(self, t: float) -> list:
        """Return the interpolated positions at time t."""
        tau = t - self._t0
        if tau >= self._length:
            return list(self._end)
        return [s + r * tau for s, r in zip(self._start, self._rate)]

    def take(self, target: Sequence[float], t: float, interval: float) -> None:
        """Take a new setpoint at time t, ``interval`` after the one before."""
        start = self.at(t)
        two_pi, pi = 2.0 * math.pi, math.pi
        if 0.0 < interval <= MAX_SETPOINT_PERIOD:
            rate = [((c - p + pi) % two_pi - pi) / interval for p, c in zip(start, target)]
        else:
            rate, interval = [0.0] * len(start), 0.0
        self._start, self._end, self._rate = start, [float(v) for v in target], rate
        self._t0, self._length = t, interval

    def command(self, t: float, dt: float) -> tuple:
        """Return (positions, rates) to queue at t for the plant step from t to t + dt."""
        moving = t - self._t0 < self._length - 1e-9
        return self.at(t + dt), list(self._rate) if moving else [0.0] * len(self._rate)
