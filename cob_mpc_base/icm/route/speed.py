"""
The speed profile of a route: how fast the ICM may move along it, and when it is where.

``speed_profile`` samples a route finely and gives every sample the fastest speed within the
route's caps (steering rate, ICM speed, corners, the turning of the wheels' contact
velocities, acceleration), and the time it is reached. ``horizon_reference`` reads the
time-parametrised route over the MPC's horizon, ``project`` finds the state's place on it.

Speed paths, each beside the formula it replaces (the tests compare them bit for bit):
``_speed_profile_scalar`` is ``speed_profile`` in plain floats for routes of a few samples;
``ProfileData`` keeps a profile as float lists and one table, for ``ProfileData.project``
(``project`` in floats) and ``ProfileData.reference`` (``horizon_reference`` as one gather);
``interp1`` is ``np.interp`` of one float, ``c_interp`` numpy's compiled interpolation.
"""

import bisect
from dataclasses import dataclass
import math
from typing import NamedTuple, Optional, Tuple

import numpy as np
try:                     # np.interp's compiled core, without its Python wrapper (same result)
    from numpy._core.multiarray import interp as c_interp
except ImportError:      # pragma: no cover (numpy < 2)
    def c_interp(x, xp, fp, left, right):
        """Return ``np.interp(x, xp, fp, left, right)``."""
        return np.interp(x, xp, fp, left, right)

from .metric import Metric, wheel_max

CORNER_DV = 1.2          # rad/s: velocity change a corner of the route may ask at once
PROFILE_STEP = 0.02      # rad: the route is sampled this finely for its speed profile
SCALAR_PROFILE = 12      # speed_profile: up to this many samples in plain floats


class HorizonReference(NamedTuple):
    """The time-parametrised route over the MPC's horizon."""

    pos: np.ndarray          # (N, 2) positions
    vel: np.ndarray          # (N, 2) velocities


@dataclass
class Profile:
    """A route sampled finely, with its speed profile and time along it."""

    pts: np.ndarray         # (J+1, 2) samples
    s: np.ndarray           # (J+1,) arc length
    v: np.ndarray           # (J+1,) speed [rad/s]
    t: np.ndarray           # (J+1,) time from the start [s]
    tangent: np.ndarray     # (J+1, 2) unit direction of travel at each sample
    steer_density: np.ndarray   # (J,) max_i |d beta_i / ds| per step

    @property
    def length(self) -> float:
        """Return the route's arc length."""
        return float(self.s[-1])

    @property
    def duration(self) -> float:
        """Return the time the profile takes."""
        return float(self.t[-1])


class ProfileData:
    """
    A profile's samples as float lists and one table, for the per-cycle speed paths.

    The profile changes only when the route is planned, while the projection and the
    horizon reference run every cycle on its (mostly few) samples, where plain floats are
    much cheaper than numpy calls on tiny arrays (~1 us each).
    """

    def __init__(self, p: Profile):
        self.profile = p
        pts = p.pts
        d = pts[1:] - pts[:-1]
        self.s, self.t = p.s.tolist(), p.t.tolist()
        self.p0, self.p1 = pts[:, 0].tolist(), pts[:, 1].tolist()
        self.d0, self.d1 = d[:, 0].tolist(), d[:, 1].tolist()
        self.ll = np.maximum((d * d).sum(axis=1), 1e-18).tolist()
        # per sample j: slopes over [s_j, s_j+1] of (phi, theta, v) as np.interp computes
        # them (0 at the last sample, where np.interp returns the value itself), the values,
        # the tangent, s_j: one gather per cycle interpolates all three (``reference``)
        f = np.column_stack([pts, p.v])
        slope = np.zeros_like(f)
        slope[:-1] = (f[1:] - f[:-1]) / (p.s[1:] - p.s[:-1])[:, None]
        table = np.concatenate([slope, f, p.tangent, p.s[:, None]], axis=1)
        # row j + 1 is sample j's (searchsorted's answer indexes it directly)
        self.table = np.concatenate([table[:1], table])

    def project(self, lo: int, x0: float, x1: float) -> Optional[Tuple[float, float]]:
        """
        Return ``project`` of the state (x0, x1), in plain floats (for a few segments).

        The same operations in the same order as ``project``: bit for bit equal. None if no
        distance is finite (``project`` handles that).
        """
        s, a0, a1, d0, d1, ll = self.s, self.p0, self.p1, self.d0, self.d1, self.ll
        best, bu, bk = math.inf, 0.0, lo
        for k in range(lo, len(s) - 1):
            u = ((x0 - a0[k]) * d0[k] + (x1 - a1[k]) * d1[k]) / ll[k]
            u = u if u > 0.0 else 0.0
            u = u if u < 1.0 else 1.0
            e0 = a0[k] + u * d0[k] - x0
            e1 = a1[k] + u * d1[k] - x1
            d2 = e0 * e0 + e1 * e1
            if d2 < best:
                best, bu, bk = d2, u, k
        if best == math.inf:
            return None
        return s[bk] + bu * (s[bk + 1] - s[bk]), math.sqrt(best)

    def reference(self, s0: float, kdt: np.ndarray) -> HorizonReference:
        """
        Return ``horizon_reference`` (a route of two samples or more) with one gather.

        np.interp(sk, s, .) of phi, theta and v at once, the same arithmetic: the interval
        j (the last s_j <= sk; s_0 = 0 <= sk, so 0 <= j <= len - 1), then
        slope_j (sk - s_j) + f_j; that j also picks the tangent (and s_j): row j + 1.
        """
        p = self.profile
        sk = c_interp(interp1(s0, self.s, self.t) + kdt, p.t, p.s, None, None)
        g = self.table[p.s.searchsorted(sk, side='right')]
        r = g[:, 0:3] * (sk - g[:, 8])[:, None] + g[:, 3:6]
        return HorizonReference(r[:, :2], r[:, 2:3] * g[:, 6:8])


def _passes(ucap: np.ndarray, s: np.ndarray, accel: float) -> np.ndarray:
    """
    Squared speeds u <= ucap with |du/ds| <= 2 accel (accelerating from u[0], braking).

    Forward u_j = min_k<=j (ucap_k + 2a (s_j - s_k)) and backward u_j = min_k>=j (ucap_k +
    2a (s_k - s_j)): two running minima, no loop.
    """
    a2s = 2.0 * accel * s                  # = (2 a) s; and (-2 a) s = -(2 a s) exactly
    u = a2s + np.minimum.accumulate(ucap - a2s)
    return np.minimum(u, np.minimum.accumulate((u + a2s)[::-1])[::-1] - a2s)


def speed_profile(metric: Metric, points: np.ndarray, steer_rate: float, speed: float,
                  accel: float, v0: float = 0.0, step: float = PROFILE_STEP,
                  corner_dv: float = CORNER_DV, rho_t: Optional[np.ndarray] = None,
                  contact_acc: float = math.inf) -> Profile:
    """
    Arc-length speed profile of a polyline: the fastest motion within the route's caps.

    Speed <= ``speed``; steering rate max_i |d beta_i/dt| <= ``steer_rate`` (speed <=
    steer_rate / steering density); a velocity change of at most ``corner_dv`` at a corner;
    the turning rate of each wheel's contact velocity |rho| |w_i| |d beta_i/dt| <=
    ``contact_acc`` (w_i the wheel's velocity per unit rho: a wheel that turns while it
    rolls fast is what the four wheels fight over, a wheel near its singular point barely
    rolls), with rho(t) from ``rho_t`` = (times, |rho|) (the rho filter's prediction; the
    cap is applied at the time each point is reached, found by iterating the profile);
    |acceleration| <= ``accel`` along the path, from v0 at the start to rest at the end.
    Time by the trapezoid rule.
    """
    # (np.r_, np.vstack, np.diff, np.angle are avoided: called on a few samples per plan,
    # their Python overhead was most of the cost)
    points = np.asarray(points, dtype=float)
    seg = points[1:] - points[:-1]
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    keep = seg_len > 1e-12
    if not keep.all():
        if not keep.any():
            z = np.zeros(1)
            return Profile(points[:1].copy(), z, z, z.copy(), np.zeros((1, 2)), np.zeros(0))
        points = np.concatenate([points[:1], points[1:][keep]])
        seg, seg_len = seg[keep], seg_len[keep]
    n = np.maximum(1, np.ceil(seg_len / step).astype(int))
    if int(n.sum()) <= SCALAR_PROFILE:
        return _speed_profile_scalar(metric, points, seg, seg_len, n.tolist(), steer_rate,
                                     speed, accel, v0, corner_dv, rho_t, contact_acc)
    which = np.repeat(np.arange(len(n)), n)
    first = np.cumsum(n) - n
    t_in = (np.arange(len(which)) - first[which]) / n[which]
    pts = np.empty((len(which) + 1, 2))
    pts[:-1] = points[which] + t_in[:, None] * seg[which]
    pts[-1] = points[-1]
    ds = np.repeat(seg_len / n, n)
    s = np.empty(len(ds) + 1)
    s[0] = 0.0
    np.cumsum(ds, out=s[1:])
    z = metric.headings(pts[:, 0], pts[:, 1])
    w = z[1:] * np.conj(z[:-1])
    dbeta = np.abs(np.arctan2(w.imag, w.real))                   # (J, n)
    density = wheel_max(dbeta) / ds
    tan_step = seg[which] / seg_len[which, None]
    vcap_step = np.minimum(speed, steer_rate / np.maximum(density, 1e-9))
    # corners: the velocity vector turns by alpha -> |dv| = 2 v sin(alpha / 2)
    corner = np.full(len(s), np.inf)
    if len(n) > 1:
        c = np.clip((seg[:-1] * seg[1:]).sum(axis=1) / (seg_len[:-1] * seg_len[1:]), -1, 1)
        half = np.sqrt(np.maximum(0.0, 0.5 * (1.0 - c)))
        corner[first[1:]] = corner_dv / np.maximum(2.0 * half, 1e-9)
    turn = None
    if rho_t is not None and math.isfinite(contact_acc):
        turn = wheel_max(dbeta * 0.5 * (np.abs(z[1:]) + np.abs(z[:-1]))) / ds
        if float(rho_t[1].max()) * float((turn * vcap_step).max()) <= contact_acc:
            turn = None                              # the cap cannot bind anywhere
    rho_step = None
    for _ in range(3 if turn is not None else 1):
        vs = vcap_step
        if turn is not None and rho_step is not None:
            vs = np.minimum(vs, contact_acc / np.maximum(rho_step * turn, 1e-9))
        vcap = np.empty(len(s))
        vcap[0], vcap[-1] = vs[0], 0.0
        np.minimum(vs[:-1], vs[1:], out=vcap[1:-1])
        np.minimum(vcap, corner, out=vcap)
        vcap[0] = min(vcap[0], max(0.0, v0))
        v = np.sqrt(np.maximum(_passes(vcap ** 2, s, accel), 0.0))
        dt = 2.0 * ds / np.maximum(v[:-1] + v[1:], 1e-9)
        t = np.empty(len(s))
        t[0] = 0.0
        np.cumsum(dt, out=t[1:])
        if turn is not None:
            rho_step = np.interp(0.5 * (t[:-1] + t[1:]), rho_t[0], rho_t[1])
    tangent = np.empty((len(s), 2))
    tangent[:-1] = tan_step
    tangent[-1] = tan_step[-1]
    return Profile(pts, s, v, t, tangent, density)


def _mn(a: float, b: float) -> float:
    """Return ``np.minimum(a, b)`` of two floats (NaN propagates)."""
    return a if a <= b or a != a else b


def _mx(a: float, b: float) -> float:
    """Return ``np.maximum(a, b)`` of two floats (NaN propagates)."""
    return a if a >= b or a != a else b


def _speed_profile_scalar(metric: Metric, points: np.ndarray, seg: np.ndarray,
                          seg_len: np.ndarray, n: list, steer_rate: float, speed: float,
                          accel: float, v0: float, corner_dv: float,
                          rho_t: Optional[np.ndarray], contact_acc: float) -> Profile:
    """
    ``speed_profile`` for a few samples: the same operations on plain floats.

    The headings and their changes (transcendental functions, complex abs) stay numpy's,
    on all samples at once; everything per sample (sampling, caps, the two passes, time)
    is done in floats, in the same order as the vectorised code: bit for bit equal.
    """
    pl = points.tolist()
    sl = seg.tolist()
    ll = seg_len.tolist()
    ph, th, ds, tan = [], [], [], []
    for (p0, p1), (d0, d1), ln, k in zip(pl, sl, ll, n):
        step = ln / k
        u0, u1 = d0 / ln, d1 / ln
        for i in range(k):
            f = i / k
            ph.append(p0 + f * d0)
            th.append(p1 + f * d1)
            ds.append(step)
            tan.append((u0, u1))
    ph.append(pl[-1][0])
    th.append(pl[-1][1])
    pts = np.empty((len(ph), 2))            # C order: the columns strided as numpy's
    pts[:, 0] = ph
    pts[:, 1] = th
    s = [0.0]
    acc = 0.0
    for d in ds:
        acc = acc + d
        s.append(acc)
    # metric.headings(pts[:, 0], pts[:, 1]) without its conversions (the same ufunc calls)
    col = pts[:, :, None]
    z = np.cos(col[:, 1]) * np.exp(1j * col[:, 0]) + np.sin(col[:, 1]) * metric.jp
    w = z[1:] * np.conj(z[:-1])
    dbeta = np.abs(np.arctan2(w.imag, w.real))                   # (J, n)
    density = [b / d for b, d in zip(wheel_max(dbeta).tolist(), ds)]
    vcap_step = [_mn(speed, steer_rate / _mx(x, 1e-9)) for x in density]
    jj = len(ds)
    corner = [math.inf] * (jj + 1)
    if len(n) > 1:
        at = 0
        for i in range(len(n) - 1):
            at += n[i]
            (a0, a1), (b0, b1) = sl[i], sl[i + 1]
            c = (a0 * b0 + a1 * b1) / (ll[i] * ll[i + 1])
            c = _mn(_mx(c, -1.0), 1.0)
            half = math.sqrt(_mx(0.0, 0.5 * (1.0 - c)))
            corner[at] = corner_dv / _mx(2.0 * half, 1e-9)
    turn = None
    if rho_t is not None and math.isfinite(contact_acc):
        tm = wheel_max(dbeta * 0.5 * (np.abs(z[1:]) + np.abs(z[:-1]))).tolist()
        turn = [x / d for x, d in zip(tm, ds)]
        top = -math.inf
        for x, c in zip(turn, vcap_step):
            top = _mx(top, x * c)
        if float(rho_t[1].max()) * top <= contact_acc:
            turn = None                              # the cap cannot bind anywhere
    rho_step = None
    a2 = 2.0 * accel
    a2s = [a2 * x for x in s]
    last_vs = None
    for _ in range(3 if turn is not None else 1):
        vs = vcap_step
        if turn is not None and rho_step is not None:
            vs = [_mn(c, contact_acc / _mx(r * x, 1e-9))
                  for c, r, x in zip(vcap_step, rho_step, turn)]
        if vs == last_vs:
            break                        # the same caps as the last pass: the same profile
        last_vs = vs
        # vcap (the step caps at the samples, the corners, v0) and _passes' forward running
        # minimum, then its backward one and the speeds, then the time: three loops
        # (min / max written out as np.minimum / np.maximum: NaN propagates)
        u = [0.0] * (jj + 1)
        run = 0.0
        prev = vs[0]
        for j in range(jj + 1):
            if j == 0:
                c = prev
            elif j < jj:
                c = vs[j]
                c, prev = (prev if prev <= c or prev != prev else c), c
            else:
                c = 0.0
            k = corner[j]
            c = c if c <= k or c != c else k
            if j == 0:
                c = min(c, max(0.0, v0))
            x = c * c - a2s[j]
            run = x if j == 0 else (run if run <= x or run != run else x)
            u[j] = a2s[j] + run
        v = [0.0] * (jj + 1)
        for j in range(jj, -1, -1):
            x = u[j] + a2s[j]
            run = x if j == jj else (run if run <= x or run != run else x)
            x = run - a2s[j]
            x = u[j] if u[j] <= x or u[j] != u[j] else x
            v[j] = math.sqrt(x if x >= 0.0 or x != x else 0.0)
        t = [0.0] * (jj + 1)
        acc = 0.0
        for j in range(jj):
            x = v[j] + v[j + 1]
            acc = acc + 2.0 * ds[j] / (x if x >= 1e-9 or x != x else 1e-9)
            t[j + 1] = acc
        if turn is not None:
            rho_step = c_interp([0.5 * (a + b) for a, b in zip(t[:-1], t[1:])],
                                rho_t[0], rho_t[1], None, None).tolist()
    tan.append(tan[-1])
    return Profile(pts, np.array(s), np.array(v), np.array(t), np.array(tan),
                   np.array(density))


def interp1(x: float, xp: list, fp: list) -> float:
    """
    Return ``np.interp(x, xp, fp)`` for one float x and lists xp (ascending), fp.

    The same interval choice (the last xp[j] <= x), end values and formula as numpy's, so
    the result is bit for bit the same; a scalar call of np.interp costs ~1.5 us.
    """
    if x != x:
        return x
    j = bisect.bisect_right(xp, x) - 1
    if j < 0:
        return fp[0]
    if j >= len(xp) - 1:
        return fp[-1]
    if xp[j] == x:
        return fp[j]
    return (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j]) * (x - xp[j]) + fp[j]


def project(p: Profile, lo: int, x) -> Tuple[float, float]:
    """
    Return (arc length, distance) of the point of the route nearest x, from sample lo on.

    x: the state (phi, theta, ...); the route's segments from sample ``lo`` on are searched.
    """
    a, b = p.pts[lo:-1], p.pts[lo + 1:]
    d = b - a
    ll = np.maximum((d * d).sum(axis=1), 1e-18)
    u = np.clip(((x[:2] - a) * d).sum(axis=1) / ll, 0.0, 1.0)
    c = a + u[:, None] * d
    d2 = ((c - x[:2]) ** 2).sum(axis=1)
    k = int(np.argmin(d2))
    return float(p.s[lo + k] + u[k] * (p.s[lo + k + 1] - p.s[lo + k])), float(math.sqrt(d2[k]))


def horizon_reference(p: Profile, s0: float, kdt: np.ndarray) -> HorizonReference:
    """
    Return the route's positions (N, 2) and velocities (N, 2) at times kdt from s0 on.

    The time at arc length s0, then the arc length at each later time, and there the
    position, and the speed along the tangent of the segment it lies on (np.interp).
    """
    if len(p.s) < 2:
        return HorizonReference(np.repeat(p.pts[:1], len(kdt), axis=0), np.zeros((len(kdt), 2)))
    sk = np.interp(float(np.interp(s0, p.s, p.t)) + kdt, p.t, p.s)
    pos = np.column_stack([np.interp(sk, p.s, p.pts[:, 0]), np.interp(sk, p.s, p.pts[:, 1])])
    j = np.clip(np.searchsorted(p.s, sk, side='right') - 1, 0, len(p.s) - 1)
    return HorizonReference(pos, np.interp(sk, p.s, p.v)[:, None] * p.tangent[j])
