"""
The command conditioned against noise: the direction of travel held while it only jitters.

A joystick or a planner sends a new twist every period, and its direction on the twist
sphere (phi, theta) jitters by a few hundredths of a radian. Followed as it is, every bit of
jitter is a new target, and the stiff reference gains turn it into a reversal of the ICM.
``CommandConditioner`` keeps the direction of the command that set it while the new
commands stay within a band of it (the speed always passes, it has its own filter), and
lets a command outside the band through unchanged, at once: a clean step gets no lag at all.
The band follows the jitter it sees (``BAND_GAIN`` times the median jitter over the last
``JITTER_WINDOW`` commands, between ``BAND_MIN`` and ``BAND_MAX``; the jitter is measured
by the second difference of the directions, so a steady motion does not count). Within
the band, the least-squares line through the last ``MEAN_WINDOW`` directions tells a
steady motion (more than a band over the window: it is followed at the line's newest
point, without the jitter and without lag) from a command that stays (its direction is
held; a small step inside the band is taken once the mean of the window has moved
``MEAN_STEP`` bands away from the held direction).

Given the wheels (``axes``), the same jitter is judged by what it costs them: near a
singular point a wheel's steering angle turns by the order of 1 / (its speed per unit rho)
per radian of the direction. While a direction is held, the band widens by ``SENS_REF`` /
the slowest wheel's speed there (at most ``SENS_MAX`` times), and the direction is moved
off the point by at most the plain band (``keep_away``), to the side the ICM is on. With no
jitter (a clean command) both leave the command as it is; the test for a steady motion
keeps the plain band, and no direction is moved off a point while a steady motion is
followed (doc/design.md, section 8).
"""

from collections import deque
import math
from operator import mul
from typing import Optional, Sequence, Tuple

BAND_MIN = 0.003          # rad: the smallest band (a clean command: steps above this pass)
BAND_MAX = 0.2            # rad: the largest band
BAND_GAIN = 3.5           # band = BAND_GAIN x the median jitter per command
JITTER_WINDOW = 25        # commands over which the jitter is measured (0.5 s at 50 Hz)
MEAN_WINDOW = 10          # commands whose mean (or trend) may move the held direction
MEAN_STEP = 0.75          # bands the window's mean must move to replace the held direction
FIT_MIN = 4               # commands needed before a trend is followed
SENS_REF = 0.5            # wheel speed per unit rho below which the band widens
SENS_MAX = 3.0            # the band widens at most this many times near a singular point
KEEP_GAIN = 3.5           # a held direction moves at most KEEP_GAIN x the jitter off a point

SQRT3 = math.sqrt(3.0)


def _fit_constants(n: int) -> Tuple[float, float, Tuple[float, ...]]:
    """Return (kc, skk, the weights k - kc) of the line fit through n directions."""
    kc = 0.5 * (n - 1)
    return kc, sum((k - kc) ** 2 for k in range(n)), tuple(k - kc for k in range(n))


# the fit's constants per window length (the fast path's table; the same numbers)
_FIT = {n: _fit_constants(n) for n in range(FIT_MIN, MEAN_WINDOW + 1)}

Twist = Tuple[float, float, float]


def _unit(twist: Sequence[float], d: float) -> Tuple[float, Tuple[float, float, float]]:
    """Return (rho, the unit direction (vx, vy, w d) / rho) of a twist."""
    vx, vy, w = (float(v) for v in twist)
    wd = w * d
    rho = math.sqrt(vx * vx + vy * vy + wd * wd)
    if rho == 0.0:
        return 0.0, (0.0, 0.0, 0.0)
    return rho, (vx / rho, vy / rho, wd / rho)


def _angle(u, v) -> float:
    """Return the angle between two unit vectors (accurate for small angles)."""
    dx, dy, dz = u[0] - v[0], u[1] - v[1], u[2] - v[2]
    return 2.0 * math.asin(min(1.0, 0.5 * math.sqrt(dx * dx + dy * dy + dz * dz)))


class CommandConditioner:
    """The direction of the command held within a band of its jitter; see the module."""

    def __init__(self, d_max: float, rho_epsilon: float, axes=None):
        self.d = float(d_max)
        self.eps = float(rho_epsilon)
        self.axes = None if axes is None else tuple(
            (float(x) / self.d, float(y) / self.d) for x, y in axes)
        # each wheel's singular direction (vx, vy, w d) / rho: its steering axis stands still
        self.nulls = None if self.axes is None else tuple(
            (y / n, -x / n, 1.0 / n) for x, y, n in
            ((x, y, math.sqrt(x * x + y * y + 1.0)) for x, y in self.axes))
        self._slow_u, self._slow = None, None      # ``_slowest``'s last question and answer
        self.reset()

    def keep_away(self, u, allow: float, toward=None):
        """
        Return u moved off the nearest singular direction, by at most ``allow`` rad.

        Only where a wheel's speed per unit rho is below ``SENS_REF`` (near its singular
        direction, where the steering angle turns by 1/speed per radian of the command):
        u is turned along a great circle, by the smallest angle that brings that wheel's
        speed up to ``SENS_REF``, but by no more than ``allow`` (the command's own jitter:
        the tracking error this adds is within the noise). The side it is moved to is the
        side of ``toward`` (the ICM's current direction, a unit vector) as seen from the
        singular direction, so the move does not jump from one side to the other when the
        command's jitter crosses the point (without ``toward``, u's own side); a u on the
        other side is moved across only where that is within ``allow`` and leaves the wheel
        at least as fast, else it stays. The wheel is never slower than at u. ``allow`` 0
        (a clean command) returns u itself.
        """
        if allow <= 0.0 or self.axes is None:
            return u
        u0, u1, u2 = u
        m, i = self._slowest(u)
        if m >= SENS_REF:
            return u
        x, y = self.axes[i]
        s0, s1, s2 = self.nulls[i]
        if u0 * s0 + u1 * s1 + u2 * s2 < 0.0:
            s0, s1, s2 = -s0, -s1, -s2
        v = None
        for r in ((toward, u) if toward is not None else (u,)):
            c = r[0] * s0 + r[1] * s1 + r[2] * s2
            t0, t1, t2 = r[0] - c * s0, r[1] - c * s1, r[2] - c * s2
            nt = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
            if c > 0.0 and nt > 1e-9:
                v = (t0 / nt, t1 / nt, t2 / nt)     # away from the point, on r's side
                break
        if v is None:
            return u                        # on the singular direction: no side known
        # the great circle from u towards v: o(b) = cos b u + sin b w, w unit, w . u = 0
        c = v[0] * u0 + v[1] * u1 + v[2] * u2
        w0, w1, w2 = v[0] - c * u0, v[1] - c * u1, v[2] - c * u2
        nw = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
        if nw < 1e-12:
            return u
        w0, w1, w2 = w0 / nw, w1 / nw, w2 / nw
        # the wheel's speed along it: |cos b Pu + sin b Pw| = SENS_REF, a quadratic in tan b
        pu0, pu1 = u0 - u2 * y, u1 + u2 * x
        pw0, pw1 = w0 - w2 * y, w1 + w2 * x
        r2 = SENS_REF * SENS_REF
        qa = pw0 * pw0 + pw1 * pw1 - r2
        qb = pu0 * pw0 + pu1 * pw1
        qc = pu0 * pu0 + pu1 * pu1 - r2           # < 0: u is inside
        if qb < 0.0:
            # u lies on the other side: the move would first pass nearer the point; only
            # across it, to where the wheel is at least as fast again (within allow)
            if qa <= 0.0 or math.atan(-2.0 * qb / qa) > allow:
                return u
        b = allow
        if qa > 0.0:
            b = min(b, math.atan((-qb + math.sqrt(qb * qb - qa * qc)) / qa))
        elif qb > 0.0 and qb * qb - qa * qc >= 0.0:
            b = min(b, math.atan((-qb + math.sqrt(qb * qb - qa * qc)) / qa)
                    if qa < 0.0 else math.atan(-qc / (2.0 * qb)))
        ca, sa = math.cos(b), math.sin(b)
        return (ca * u0 + sa * w0, ca * u1 + sa * w1, ca * u2 + sa * w2)

    def _slowest(self, u) -> Tuple[float, int]:
        """
        Return (speed, index) of the slowest wheel per unit rho at direction u.

        The last answer is kept for the same tuple u: a held direction is asked about
        twice per period (``widening``, then ``keep_away``), the same numbers both times.
        """
        if u is self._slow_u:
            return self._slow
        u0, u1, u2 = u
        out = min((math.hypot(u0 - u2 * y, u1 + u2 * x), i)
                  for i, (x, y) in enumerate(self.axes))
        self._slow_u, self._slow = u, out
        return out

    def widening(self, u) -> float:
        """Return the factor the jitter band widens by at direction u (1 far from singular)."""
        if self.axes is None:
            return 1.0
        m = self._slowest(u)[0]
        return min(SENS_MAX, max(1.0, SENS_REF / m)) if m > 0.0 else SENS_MAX

    def reset(self) -> None:
        """Forget the held direction: the next command passes as it is."""
        self.held: Optional[Tuple[float, float, float]] = None
        self.source: Optional[Twist] = None        # the command that set ``held``
        self.prev: Optional[Tuple[float, float, float]] = None
        self.prev2: Optional[Tuple[float, float, float]] = None
        self.jitter: deque = deque(maxlen=JITTER_WINDOW)
        self.recent: deque = deque(maxlen=MEAN_WINDOW)
        self.trend = False      # the held direction follows a steady motion (fitted line)
        self.toward = None      # this period's ICM direction (the side to keep away to)

    @property
    def band(self) -> float:
        """Return the width (rad) within which a direction counts as jitter."""
        if len(self.jitter) < 5:
            return BAND_MIN
        wide = 1.0 if self.held is None else self.widening(self.held)
        return min(BAND_MAX, max(BAND_MIN, BAND_GAIN * wide * self.median_jitter))

    @property
    def median_jitter(self) -> float:
        """Return the median jitter per command (rad), 0 before five are measured."""
        if len(self.jitter) < 5:
            return 0.0
        return sorted(self.jitter)[len(self.jitter) // 2]

    def __call__(self, twist: Sequence[float], toward=None) -> Twist:
        """
        Return the conditioned command of this period.

        ``toward``: the ICM's current direction, a unit vector (vx, vy, w d) / rho, or None
        (see ``keep_away``). ``reference`` with the helpers inlined as plain floats, the
        fit's constants from a table and the window's means taken once: the same operations
        on the same numbers, in the same order (every period, so the call overhead counts;
        a test holds the two to each other bit for bit).
        """
        self.toward = toward
        vx, vy, w = twist
        twist = (float(vx), float(vy), float(w))
        vx, vy, w = twist
        d = self.d
        wd = w * d
        rho = math.sqrt(vx * vx + vy * vy + wd * wd)
        if rho < self.eps or not math.isfinite(rho):
            self.reset()                    # a stop: the next command starts afresh
            return twist
        u = (0.0, 0.0, 0.0) if rho == 0.0 else (vx / rho, vy / rho, wd / rho)
        u0, u1, u2 = u
        p, q = self.prev, self.prev2
        jitter = self.jitter
        if p is not None and q is not None:
            e0 = u0 - 2.0 * p[0] + q[0]
            e1 = u1 - 2.0 * p[1] + q[1]
            e2 = u2 - 2.0 * p[2] + q[2]
            jitter.append(math.sqrt(e0 * e0 + e1 * e1 + e2 * e2) / SQRT3)
        self.prev2, self.prev = p, u
        nj = len(jitter)
        med = sorted(jitter)[nj // 2] if nj >= 5 else 0.0
        allow = min(BAND_MAX, KEEP_GAIN * med)
        h = self.held
        if h is None:
            return self._emit(self._take(twist, u), u, rho, allow)
        if nj < 5:
            band = band0 = BAND_MIN
        else:
            band0 = min(BAND_MAX, max(BAND_MIN, BAND_GAIN * med))
            band = min(BAND_MAX, max(BAND_MIN, BAND_GAIN * self.widening(h) * med))
        dx, dy, dz = u0 - h[0], u1 - h[1], u2 - h[2]
        if 2.0 * math.asin(min(1.0, 0.5 * math.sqrt(dx * dx + dy * dy + dz * dz))) > band:
            return self._emit(self._take(twist, u), u, rho, allow)     # a step: at once
        recent = self.recent
        recent.append(u)
        n = len(recent)
        if n >= FIT_MIN:
            kc, skk, weights = _FIT[n]
            fit, means, motion = [], [], 0.0
            for c in zip(*recent):
                mean = sum(c) / n
                slope = sum(map(mul, weights, c)) / skk
                means.append(mean)
                fit.append(mean + slope * kc)
                motion += (slope * (n - 1)) ** 2
            if math.sqrt(motion) > band0:
                self._set(fit)
                self.trend = True
            elif n == MEAN_WINDOW:
                if self._set(means, MEAN_STEP * band):
                    recent.clear()
        if self.source == twist:
            return self._emit(twist, u, rho, allow)
        return self._emit(None, self.held, rho, allow)

    def reference(self, twist: Sequence[float], toward=None) -> Twist:
        """
        Return the conditioned command of this period (the readable formula).

        ``toward``: the ICM's current direction (a unit vector (vx, vy, w d) / rho), the
        side a held direction near a singular one is moved to (``keep_away``).
        """
        self.toward = toward
        twist = tuple(float(v) for v in twist)
        rho, u = _unit(twist, self.d)
        if rho < self.eps or not math.isfinite(rho):
            self.reset()                    # a stop: the next command starts afresh
            return twist
        if self.prev is not None and self.prev2 is not None:
            # the second difference: zero for a steady motion, sqrt(3) x the first for
            # white jitter (so the band measures the jitter, not the motion)
            p, q = self.prev, self.prev2
            e = [u[i] - 2.0 * p[i] + q[i] for i in range(3)]
            self.jitter.append(math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]) / SQRT3)
        self.prev2, self.prev = self.prev, u
        band = self.band
        med = self.median_jitter
        band0 = min(BAND_MAX, max(BAND_MIN, BAND_GAIN * med)) if len(self.jitter) >= 5 \
            else BAND_MIN
        allow = min(BAND_MAX, KEEP_GAIN * med)
        if self.held is None or _angle(u, self.held) > band:
            return self._emit(self._take(twist, u), u, rho, allow)   # a step: at once
        self.recent.append(u)
        n = len(self.recent)
        if n >= FIT_MIN:
            # the least-squares line through the recent directions, per component, at the
            # newest one: a command that moves steadily (a sweep, a ramp of the stick) is
            # followed without lag and without its jitter; one that stays is held
            kc = 0.5 * (n - 1)
            skk = sum((k - kc) ** 2 for k in range(n))
            fit, motion = [], 0.0
            for c in zip(*self.recent):
                mean = sum(c) / n
                slope = sum((k - kc) * v for k, v in enumerate(c)) / skk
                fit.append(mean + slope * kc)
                motion += (slope * (n - 1)) ** 2
            if math.sqrt(motion) > band0:
                self._set(fit)
                self.trend = True
            elif n == MEAN_WINDOW:
                mean = [sum(c) / n for c in zip(*self.recent)]
                if self._set(mean, MEAN_STEP * band):
                    self.recent.clear()
        if self.source == twist:
            return self._emit(twist, u, rho, allow)
        return self._emit(None, self.held, rho, allow)

    def _emit(self, twist: Optional[Twist], u, rho: float, allow: float) -> Twist:
        """Return the command of direction u (``twist`` itself if given and kept)."""
        k = u if self.trend else self.keep_away(u, allow, self.toward)
        if k is u and twist is not None:
            return twist
        return (rho * k[0], rho * k[1], rho * k[2] / self.d)

    def _set(self, v, beyond: float = -1.0) -> bool:
        """Hold the direction of v if it is more than ``beyond`` rad from the held one."""
        nv = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        if nv == 0.0:
            return False
        u = (v[0] / nv, v[1] / nv, v[2] / nv)
        if _angle(u, self.held) <= beyond:
            return False
        self.held, self.source, self.trend = u, None, False
        return True

    def _take(self, twist: Twist, u) -> Twist:
        self.held, self.source, self.trend = u, twist, False
        self.recent.clear()
        self.recent.append(u)
        return twist


__all__ = ['CommandConditioner']
