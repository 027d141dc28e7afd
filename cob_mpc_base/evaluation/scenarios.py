"""
Comparison scenarios: target twists held in turn, starting at rest (doc/design.md, 16).

A scenario is a list of target twists, each held for ``hold_s`` seconds, followed by a stop
(zero twist for ``stop_s`` seconds). The built-in one and the random variants are of the
kind the paper compared its controllers on: four targets whose straight paths in the
(phi, theta) plane pass close to singular points, so the wheel whose steering axis the
ICM passes has to turn fast.

Construction (as the contract harness does, but near instead of through the singular
point): T_1 is a pure translation (theta = 0) at heading phi_0. For k = 2..4 a singular
point S_k is picked (a different wheel each time, both rotation signs among the targets);
the straight line from T_{k-1} towards S_k is turned sideways so that it passes at a
distance d_k of 0.01-0.05 rad from S_k (Euclidean in (phi, theta)), and T_k lies on that
line beyond S_k, the classic T_k = S_k + lam (S_k - T_{k-1}) with the sideways offset.

**Fairness: where the targets lie.** The potential-field baseline (design.md, 6) is the robot's
controller as it is: its repulsive potential (eta = 8, d0 = 1 in its ellipse a = 0.75,
b = 0.45) pushes the ICM away from every singular point within d0, so a target inside such a
region is never reached exactly (its equilibrium sits where attraction and repulsion
balance, often 0.2-0.5 rad off), and its time to target is ``None``. The MPC fades its
potentials near the target and would reach it: a comparison on such targets measures a
property of the PF's potential, not the two methods. The paper tuned both controllers "to
be similar fast" and reports both reaching every target, so its targets were reachable by
the PF. We therefore keep the baseline untouched (no target fade added to the PF; that would
be a different controller) and choose lam instead so that every target lies just outside
the PF's repulsive region: its normalised PF distance to every singular point (and every
2 pi copy) is ``PF_CLEARANCE`` = 1.05-1.3 times d0. The segments still pass 0.01-0.05 rad
from their singular point, so both controllers meet the singular regions on the way. A
scenario file may contain any targets; ``pf_unreachable`` lists those inside the PF's
regions, and the comparison says so beside PF's ``None``.

A design is also checked against the pipeline's own choice among the equivalent targets
(phi + pi, -theta, -rho) and the 2 pi copies: if the pipeline would pick another
representation whose straight path avoids S_k, the scenario would not test what it says,
so it is rejected.
"""

from dataclasses import dataclass, field
import json
import math
import random
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..config import Config, default_config
from ..icm.potentials import clearance
from ..model.twist_space import from_sph, singular_copies, singular_points, to_sph, wrap

HOLD_S = 3.0                  # s each target is held
STOP_S = 1.0                  # s of zero twist after the last target
RHO = 0.3                     # m/s, speed of the built-in targets
OFFSET_RANGE = (0.01, 0.05)   # rad, distance of each segment from its singular point
PF_CLEARANCE = (1.05, 1.3)    # targets' normalised PF distance to singular points, times d0
THETA_MAX = 1.45              # rad, |theta| of a target at most (pure rotation is pi/2)
AXIS_ANGLE = 12.0             # deg, least angle of a segment from the PF ellipse's axes
RATE = 50.0                   # Hz of the command events (cmd_vel as a joystick sends it)
MAX_TARGETS = 100
MAX_HOLD_S = 120.0
MAX_SPEED = 10.0              # |v| [m/s] or |w| [rad/s] a scenario file may ask for

# The built-in scenario: phi_0, the three singular points passed, their signed sideways
# offsets [rad] and the targets' PF clearances (checked by ``check_design``).
BUILTIN = {
    'phi0': 0.0,
    'crossings': ('bl+', 'br+', 'fl-'),
    'offsets': (0.03, -0.02, 0.04),
    'clearances': (1.1, 1.1, 1.1),
    'rho': RHO,
}


class ScenarioError(ValueError):
    """A scenario file or design is not usable; the message says where and why."""


@dataclass(frozen=True)
class Target:
    """One target twist (vx, vy, w) [m/s, m/s, rad/s] held for ``hold_s`` seconds."""

    twist: Tuple[float, float, float]
    hold_s: float = HOLD_S


@dataclass(frozen=True)
class Scenario:
    """Targets held in turn from rest, then a stop; plus how it was made."""

    name: str
    targets: Tuple[Target, ...]
    stop_s: float = STOP_S
    description: str = ''
    design: Dict[str, Any] = field(default_factory=dict)

    @property
    def twists(self) -> List[Tuple[float, float, float]]:
        """Return the target twists in order."""
        return [t.twist for t in self.targets]

    @property
    def switches(self) -> List[float]:
        """Return the time each target starts, then the time the stop starts [s]."""
        out, t = [], 0.0
        for tg in self.targets:
            out.append(round(t, 9))
            t += _quantise(tg.hold_s)
        out.append(round(t, 9))
        return out

    @property
    def duration(self) -> float:
        """Return the time the stop ends [s]."""
        return self.switches[-1] + _quantise(self.stop_s)

    def to_json(self) -> Dict[str, Any]:
        """Return the scenario in the file format (plus name, description and design)."""
        out: Dict[str, Any] = {
            'name': self.name,
            'targets': [{'twist': [float(v) for v in t.twist], 'hold_s': float(t.hold_s)}
                        for t in self.targets],
            'stop_s': float(self.stop_s),
        }
        if self.description:
            out['description'] = self.description
        if self.design:
            out['design'] = self.design
        return out


def _quantise(seconds: float) -> float:
    """Return a duration rounded to whole command periods (as the events are sent)."""
    return round(float(seconds) * RATE) / RATE


def sim_inputs(scenario: Scenario) -> Tuple[list, List[float], List[Tuple[float, float, float]]]:
    """
    Turn a scenario into what ``sim.simulate`` and ``metrics.figures`` take.

    Returns (events, switches, targets): the 50 Hz command events (targets, then zero twist
    for ``stop_s``), the switch times (one per target plus the start of the stop, so the
    last target's reach window ends where the stop begins) and the target twists.
    """
    from ..sim.closed_loop import hold_schedule
    plan = [(t.twist, t.hold_s) for t in scenario.targets]
    plan.append(((0.0, 0.0, 0.0), scenario.stop_s))
    return hold_schedule(plan, RATE), scenario.switches, scenario.twists


# ====================================================================== design
def singular_labels(cfg: Optional[Config] = None) -> Dict[str, Tuple[float, float]]:
    """Return the singular points by label: wheel name + '+' (theta > 0) or '-'."""
    cfg = cfg or default_config()
    g = cfg.geometry
    out = {}
    for phi, theta, w in singular_points(g):
        out[g.names[int(w)] + ('+' if theta > 0 else '-')] = (float(phi), float(theta))
    return out


def pf_distance(cfg: Config, phi: float, theta: float) -> float:
    """Return the smallest PF distance of (phi, theta) to a singular point, in units of d0."""
    pts = singular_copies(cfg.geometry, phi, phi)
    return float(clearance(phi, theta, pts[:, :2], cfg.pf.a, cfg.pf.b)) / cfg.pf.d0


def segment_distance(p0, p1, q) -> float:
    """Return the Euclidean distance of point q from the segment p0-p1 in (phi, theta)."""
    p0, p1, q = (np.asarray(v, dtype=float) for v in (p0, p1, q))
    d = p1 - p0
    s = float(np.clip(np.dot(q - p0, d) / max(np.dot(d, d), 1e-300), 0.0, 1.0))
    return float(np.hypot(*(p0 + s * d - q)))


def design_points(cfg: Config, phi0: float, crossings: Sequence[str],
                  offsets: Sequence[float], clearances: Sequence[float]
                  ) -> List[Tuple[float, float]]:
    """
    Return the (phi, theta) of the targets of a design (see the module docstring).

    ``crossings`` are singular-point labels (``singular_labels``), ``offsets`` the signed
    sideways distances [rad] (positive: S_k lies to the right of the line), ``clearances``
    the normalised PF distance of each target from its S_k.
    """
    labels = singular_labels(cfg)
    a, b = cfg.pf.a * cfg.pf.d0, cfg.pf.b * cfg.pf.d0
    pts = [np.array([float(phi0), 0.0])]
    for name, off, rt in zip(crossings, offsets, clearances):
        if name not in labels:
            raise ScenarioError(f'unknown singular point {name!r}; known: '
                                + ', '.join(sorted(labels)))
        prev = pts[-1]
        sp = np.array(labels[name])
        sp[0] = prev[0] + float(wrap(sp[0] - prev[0]))       # nearest 2 pi copy of S_k
        v = sp - prev
        length = float(np.hypot(*v))
        if length <= abs(off):
            raise ScenarioError(f'target {len(pts)} lies within the offset of {name}')
        u = v / length
        al = math.asin(off / length)                        # turn the line by alpha
        c, s = math.cos(al), math.sin(al)
        u2 = np.array([c * u[0] - s * u[1], s * u[0] + c * u[1]])
        # S_k is at distance length*sin(al) = off from the turned line; walk along it past
        # the foot point until the PF distance from S_k is rt (bisection: r grows beyond)
        lo, hi = length * c, length * c + 10.0
        for _ in range(80):
            m = 0.5 * (lo + hi)
            q = prev + m * u2 - sp
            lo, hi = (m, hi) if math.hypot(q[0] / a, q[1] / b) < rt else (lo, m)
        pts.append(prev + hi * u2)
    return [(float(p), float(t)) for p, t in pts]


def check_design(cfg: Config, points: Sequence[Tuple[float, float]],
                 crossings: Sequence[str], rho: float) -> List[str]:
    """
    Return what is wrong with a design (empty list: it is of the built-in kind).

    Rules: every segment passes 0.01-0.05 rad from its singular point and no closer than
    0.01 rad to any other; targets lie outside the PF's repulsive regions with
    |theta| <= THETA_MAX and |delta phi| <= pi per segment; three different wheels and
    both rotation signs; the pipeline picks the designed representation of each target.
    And no segment runs (in the PF's normalised coordinates phi/a, theta/b) within
    AXIS_ANGLE of an axis of the ellipse: approached head-on along an axis, attraction and
    repulsion are collinear and the ICM stalls on the saddle behind the singular point (a
    property of every gradient-following controller, design.md 4, "Traps"), not a race.
    """
    problems = []
    labels = singular_labels(cfg)
    g = cfg.geometry
    wheels = {c[:-1] for c in crossings}
    if len(wheels) < min(3, len(crossings)):
        problems.append('the segments must pass singular points of 3 different wheels')
    thetas = [t for _, t in points[1:]]
    if not (any(t > 0 for t in thetas) and any(t < 0 for t in thetas)):
        problems.append('the targets must rotate both ways')
    for k, (p, t) in enumerate(points):
        if abs(t) > THETA_MAX:
            problems.append(f'target {k + 1}: |theta| = {abs(t):.3f} > {THETA_MAX}')
        r = pf_distance(cfg, p, t)
        if r < PF_CLEARANCE[0] - 1e-6:
            problems.append(f'target {k + 1}: inside the PF repulsive region (r = {r:.3f})')
        prev = points[k - 1] if k else (0.0, 0.0)
        if abs(p - prev[0]) > math.pi:
            problems.append(f'segment {k + 1}: |delta phi| > pi')
        if k == 0:
            continue
        ang = math.degrees(math.atan2(abs(t - prev[1]) / cfg.pf.b, abs(p - prev[0]) / cfg.pf.a))
        if not AXIS_ANGLE <= ang <= 90.0 - AXIS_ANGLE:
            problems.append(f'segment {k + 1} runs {min(ang, 90 - ang):.1f} deg from an axis '
                            'of the PF ellipse')
        name = crossings[k - 1]
        sk = np.array(labels[name])
        sk[0] = prev[0] + float(wrap(sk[0] - prev[0]))      # the copy the design aims at
        for q in singular_copies(g, min(p, prev[0]), max(p, prev[0])):
            d = segment_distance(prev, (p, t), q[:2])
            if np.hypot(*(q[:2] - sk)) < 1e-9:
                if not OFFSET_RANGE[0] - 1e-9 <= d <= OFFSET_RANGE[1] + 1e-9:
                    problems.append(f'segment {k + 1} passes {d:.4f} rad from {name}')
            elif d < OFFSET_RANGE[0]:
                problems.append(f'segment {k + 1} passes {d:.4f} rad from another '
                                'singular point')
    if problems:
        return problems
    from ..pipeline.controller import BaseController
    bc = BaseController(cfg.replace(controller='pf'))
    prev, prev_rho = (0.0, 0.0), 0.0
    for k, (p, t) in enumerate(points):
        bc.place(prev[0], prev[1], prev_rho)
        choice = bc.choose_target(from_sph(rho, p, t, g.d_max))
        if not (abs(choice[0] - p) < 1e-6 and abs(choice[1] - t) < 1e-6 and choice[2] > 0):
            problems.append(f'target {k + 1}: the pipeline picks the equivalent '
                            f'({choice[0]:.3f}, {choice[1]:.3f}, {choice[2]:.3f}) instead')
        prev, prev_rho = (p, t), rho
    return problems


def scenario_from_points(cfg: Config, name: str, points: Sequence[Tuple[float, float]],
                         rho: float, design: Dict[str, Any], description: str = ''
                         ) -> Scenario:
    """Return a scenario holding the twists of (phi, theta) points at speed rho."""
    d = cfg.geometry.d_max
    targets = tuple(Target(tuple(round(float(v), 6) + 0.0 for v in from_sph(rho, p, t, d)),
                           HOLD_S) for p, t in points)
    info = dict(design)
    info['points'] = [[round(p, 6), round(t, 6)] for p, t in points]
    return Scenario(name, targets, STOP_S, description, info)


def builtin(cfg: Optional[Config] = None) -> Scenario:
    """
    Return the built-in comparison scenario.

    Forward at 0.3 m/s, then three targets whose straight paths pass 0.03, 0.02 and 0.04 rad
    from the singular points of wheels bl (+), br (+) and fl (-): turning left, then a
    wide left curve backwards, then turning right on the spot, 3 s each, then a 1 s stop.
    """
    cfg = cfg or default_config()
    b = BUILTIN
    pts = design_points(cfg, b['phi0'], b['crossings'], b['offsets'], b['clearances'])
    design = {'crossings': list(b['crossings']), 'offsets': list(b['offsets']),
              'pf_clearances': list(b['clearances']), 'rho': b['rho'], 'seed': None}
    return scenario_from_points(
        cfg, 'builtin', pts, b['rho'], design,
        'four targets from rest, straight ICM paths 0.02-0.04 rad from the singular points '
        'of wheels bl, br and fl, targets just outside the PF repulsive regions')


def random_scenario(seed: int, cfg: Optional[Config] = None, tries: int = 2000) -> Scenario:
    """
    Return a random scenario of the built-in kind, the same for the same seed.

    Random heading of T_1, three singular points of different wheels, offsets in
    OFFSET_RANGE with random side, PF clearances in PF_CLEARANCE, rho in [0.2, 0.4];
    designs that break a rule of ``check_design`` are drawn again.
    """
    cfg = cfg or default_config()
    labels = sorted(singular_labels(cfg))
    rng = random.Random(int(seed))
    for _ in range(tries):
        phi0 = rng.uniform(-math.pi / 2, math.pi / 2)
        crossings = []
        for _k in range(3):
            free = [n for n in labels if n[:-1] not in {c[:-1] for c in crossings}]
            crossings.append(rng.choice(free))
        offsets = [rng.choice((-1.0, 1.0)) * rng.uniform(*OFFSET_RANGE) for _k in range(3)]
        clear = [rng.uniform(*PF_CLEARANCE) for _k in range(3)]
        rho = rng.uniform(0.2, 0.4)
        try:
            pts = design_points(cfg, phi0, crossings, offsets, clear)
        except ScenarioError:
            continue
        if check_design(cfg, pts, crossings, rho):
            continue
        design = {'crossings': crossings, 'offsets': [round(o, 4) for o in offsets],
                  'pf_clearances': [round(c, 4) for c in clear], 'rho': round(rho, 6),
                  'seed': int(seed)}
        return scenario_from_points(
            cfg, f'random-{seed}', pts, rho, design,
            f'random variant (seed {seed}) of the built-in kind: paths near '
            + ', '.join(crossings))
    raise ScenarioError(f'no valid random scenario found for seed {seed} in {tries} tries')


def pf_unreachable(cfg: Config, scenario: Scenario) -> List[int]:
    """Return the indices of targets inside the PF's repulsive regions (PF cannot reach)."""
    out = []
    for i, tw in enumerate(scenario.twists):
        rho, phi, theta = to_sph(*tw, cfg.geometry.d_max)
        if rho > cfg.rho_epsilon and pf_distance(cfg, phi, theta) < 1.0:
            out.append(i)
    return out


# ====================================================================== files
def _number(x: Any, where: str, lo: float, hi: float) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise ScenarioError(f'{where}: must be a number (got {x!r})')
    v = float(x)
    if not math.isfinite(v):
        raise ScenarioError(f'{where}: must be finite (got {x!r})')
    if not lo <= v <= hi:
        raise ScenarioError(f'{where}: must be in [{lo}, {hi}] (got {x!r})')
    return v


TOP_KEYS = {'targets', 'stop_s', 'name', 'description', 'design', 'comment'}
TARGET_KEYS = {'twist', 'hold_s', 'comment'}


def scenario_from_json(doc: Any, name: str = 'file') -> Scenario:
    """
    Return the scenario of a parsed JSON document, or raise ScenarioError saying why not.

    Format: ``{"targets": [{"twist": [vx, vy, w], "hold_s": 3.0}, ...]}``, optional
    ``"stop_s"`` (default 1.0), ``"name"``, ``"description"``, ``"comment"``. Twists in
    m/s and rad/s, base_link; the run starts at rest.
    """
    if not isinstance(doc, dict):
        raise ScenarioError('the top level must be a JSON object with a "targets" list')
    unknown = sorted(set(doc) - TOP_KEYS)
    if unknown:
        raise ScenarioError(f'unknown key(s) {", ".join(map(repr, unknown))} at the top level; '
                            f'known: {", ".join(sorted(TOP_KEYS))}')
    raw = doc.get('targets')
    if not isinstance(raw, list) or not raw:
        raise ScenarioError('"targets" must be a non-empty list of '
                            '{"twist": [vx, vy, w], "hold_s": seconds}')
    if len(raw) > MAX_TARGETS:
        raise ScenarioError(f'"targets": at most {MAX_TARGETS} targets (got {len(raw)})')
    targets = []
    for i, item in enumerate(raw):
        where = f'targets[{i}]'
        if not isinstance(item, dict):
            raise ScenarioError(f'{where}: must be an object {{"twist": [vx, vy, w], '
                                f'"hold_s": seconds}} (got {item!r})')
        unknown = sorted(set(item) - TARGET_KEYS)
        if unknown:
            raise ScenarioError(f'{where}: unknown key(s) {", ".join(map(repr, unknown))}; '
                                f'known: {", ".join(sorted(TARGET_KEYS))}')
        tw = item.get('twist')
        if not isinstance(tw, list) or len(tw) != 3:
            raise ScenarioError(f'{where}.twist: must be a list [vx, vy, w] of 3 numbers '
                                f'(got {tw!r})')
        twist = tuple(_number(v, f'{where}.twist[{j}]', -MAX_SPEED, MAX_SPEED)
                      for j, v in enumerate(tw))
        if 'hold_s' not in item:
            raise ScenarioError(f'{where}: "hold_s" (seconds) is missing')
        hold = _number(item['hold_s'], f'{where}.hold_s', 0.0, MAX_HOLD_S)
        if _quantise(hold) <= 0.0:
            raise ScenarioError(f'{where}.hold_s: must be at least {1.0 / RATE} s '
                                f'(got {hold!r})')
        targets.append(Target(twist, hold))
    stop = _number(doc.get('stop_s', STOP_S), 'stop_s', 0.0, MAX_HOLD_S)
    nm = doc.get('name', name)
    desc = doc.get('description', '')
    if not isinstance(nm, str) or not isinstance(desc, str):
        raise ScenarioError('"name" and "description" must be strings')
    design = doc.get('design') if isinstance(doc.get('design'), dict) else {}
    return Scenario(nm, tuple(targets), stop, desc, design)


def load_scenario(path: str) -> Scenario:
    """Read a scenario JSON file; ScenarioError names the file and the problem."""
    import os
    try:
        with open(path, encoding='utf-8') as fh:
            text = fh.read()
    except OSError as e:
        raise ScenarioError(f'{path}: cannot read the scenario file ({e.strerror})') from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise ScenarioError(f'{path}: not valid JSON: {e.msg} at line {e.lineno} '
                            f'column {e.colno}') from None
    try:
        return scenario_from_json(doc, os.path.splitext(os.path.basename(path))[0])
    except ScenarioError as e:
        raise ScenarioError(f'{path}: {e}') from None


def save_scenario(scenario: Scenario, path: str) -> None:
    """Write a scenario as JSON (readable by ``load_scenario``)."""
    with open(path, 'w', encoding='utf-8') as fh:
        json.dump(scenario.to_json(), fh, indent=2)
        fh.write('\n')
