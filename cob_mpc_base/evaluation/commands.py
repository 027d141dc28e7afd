"""
Command runs for the comparison: held steps, moving and noisy set points, recorded bags.

A command run is what the closed loop is driven with: timed twist events (each held until
the next, from rest, ``base_link``), a duration and, for held steps, the targets whose
time to target is measured. Sources:

- ``steps``: targets held in turn (the built-in scenario or a random variant of it, or a
  scenario file with ``"targets"``);
- ``sweep``: the direction of travel phi swept once round (0 to 2 pi, either way) at a
  theta on or near a row of singular points, at constant speed, with joystick jitter;
- ``noisy``: targets held for a few seconds each, with joystick-like noise (a slow drift
  of the stick plus fast jitter), some of them near a singular point;
- ``teleop``: a synthetic teleoperation session: the stick ramps to a new position, is
  held, released (zeros, or the stream stops as on a dead-man release), reversed;
- an events file ``{"events": [[t, vx, vy, w], ...], "duration": T}`` (optional
  ``"name"``), or a bag's velocity commands.

Every built-in kind is deterministic per seed. Nothing here needs ROS.
"""

from dataclasses import dataclass, field
import json
import math
import os
import random
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from . import scenarios as sc
from ..config import Config, default_config
from ..model.twist_space import from_sph, singular_points

KINDS = ('steps', 'sweep', 'noisy', 'teleop')
RATE = sc.RATE                 # Hz at which the built-in kinds send commands
MAX_EVENTS = 200_000
MAX_DURATION = 3600.0          # s
BAG_TAIL_S = 1.0               # s simulated after a bag's last command
EVENT_KEYS = {'events', 'duration', 'name', 'description', 'comment'}
SWEEP_NOISE = 0.01             # rad: uniform jitter of phi and theta in the sweeps
# kind-specific offsets of the random streams (the same seed gives different kinds)
_STREAM = {'sweep': 1_000_003, 'noisy': 2_000_003, 'teleop': 3_000_017}

Twist = Tuple[float, float, float]
Event = Tuple[float, Twist]


@dataclass(frozen=True)
class CommandRun:
    """Twist events from rest, a duration and, for held steps, the targets."""

    name: str
    kind: str                                  # steps, sweep, noisy, teleop, events, bag
    events: Tuple[Event, ...]
    duration: float
    switches: Tuple[float, ...] = ()           # start of each target, then of the stop
    targets: Tuple[Twist, ...] = ()            # held targets (time_to_targets), may be empty
    description: str = ''
    design: Dict[str, Any] = field(default_factory=dict)
    scenario: Optional[sc.Scenario] = None     # the held-steps scenario it came from

    def sim_inputs(self) -> Tuple[List[Event], List[float], List[Twist]]:
        """Return (events, switches, targets) for ``simulate`` and ``figures``."""
        return list(self.events), list(self.switches), list(self.targets)

    def to_json(self) -> Dict[str, Any]:
        """Return the run as JSON: a steps scenario's own format, else the events format."""
        if self.scenario is not None:
            out = self.scenario.to_json()
            out['kind'] = self.kind
            return out
        out: Dict[str, Any] = {
            'name': self.name, 'kind': self.kind,
            'events': [[round(t, 6), *[float(v) for v in tw]] for t, tw in self.events],
            'duration': float(self.duration)}
        if self.description:
            out['description'] = self.description
        if self.design:
            out['design'] = self.design
        return out


# ====================================================================== steps and files
def from_scenario(scenario: sc.Scenario, kind: str = 'steps') -> CommandRun:
    """Return the command run of a held-targets scenario."""
    events, switches, targets = sc.sim_inputs(scenario)
    return CommandRun(scenario.name, kind, tuple(events), scenario.duration, tuple(switches),
                      tuple(targets), scenario.description, dict(scenario.design), scenario)


def events_from_json(doc: Any, name: str = 'file') -> CommandRun:
    """
    Return the command run of an events document, or raise ScenarioError saying why not.

    ``{"events": [[t, vx, vy, w], ...], "duration": T}``: each twist (m/s, rad/s,
    base_link) holds from its time t [s] until the next one (times non-decreasing, from 0);
    the run starts at rest and lasts T seconds (at least the last t). Optional ``"name"``,
    ``"description"``, ``"comment"``.
    """
    if not isinstance(doc, dict):
        raise sc.ScenarioError('the top level must be a JSON object with an "events" list')
    unknown = sorted(set(doc) - EVENT_KEYS)
    if unknown:
        raise sc.ScenarioError(f'unknown key(s) {", ".join(map(repr, unknown))} at the top '
                               f'level of an events file; known: {", ".join(sorted(EVENT_KEYS))}')
    raw = doc.get('events')
    if not isinstance(raw, list) or not raw:
        raise sc.ScenarioError('"events" must be a non-empty list of [t, vx, vy, w]')
    if len(raw) > MAX_EVENTS:
        raise sc.ScenarioError(f'"events": at most {MAX_EVENTS} events (got {len(raw)})')
    events: List[Event] = []
    last = 0.0
    for i, ev in enumerate(raw):
        where = f'events[{i}]'
        if not isinstance(ev, list) or len(ev) != 4:
            raise sc.ScenarioError(f'{where}: must be a list [t, vx, vy, w] of 4 numbers '
                                   f'(got {ev!r})')
        t = sc._number(ev[0], f'{where}[0] (t)', 0.0, MAX_DURATION)
        if t < last:
            raise sc.ScenarioError(f'{where}[0] (t): times must not decrease '
                                   f'({t} after {last})')
        last = t
        tw = tuple(sc._number(v, f'{where}[{j + 1}]', -sc.MAX_SPEED, sc.MAX_SPEED)
                   for j, v in enumerate(ev[1:]))
        events.append((t, tw))
    if 'duration' not in doc:
        raise sc.ScenarioError('"duration" (seconds) is missing')
    duration = sc._number(doc['duration'], 'duration', 0.0, MAX_DURATION)
    if duration < last or duration <= 0.0:
        raise sc.ScenarioError(f'duration: must be positive and at least the last event '
                               f'time {last} (got {duration})')
    nm, desc = doc.get('name', name), doc.get('description', '')
    if not isinstance(nm, str) or not isinstance(desc, str):
        raise sc.ScenarioError('"name" and "description" must be strings')
    return CommandRun(nm, 'events', tuple(events), duration, description=desc)


def load_commands(path: str) -> CommandRun:
    """Read a scenario file (``"targets"``) or an events file (``"events"``)."""
    try:
        with open(path, encoding='utf-8') as fh:
            text = fh.read()
    except OSError as e:
        raise sc.ScenarioError(f'{path}: cannot read the scenario file ({e.strerror})') from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise sc.ScenarioError(f'{path}: not valid JSON: {e.msg} at line {e.lineno} '
                               f'column {e.colno}') from None
    name = os.path.splitext(os.path.basename(path))[0]
    try:
        if isinstance(doc, dict) and 'events' in doc:
            return events_from_json(doc, name)
        return from_scenario(sc.scenario_from_json(doc, name))
    except sc.ScenarioError as e:
        raise sc.ScenarioError(f'{path}: {e}') from None


def from_bag(path: str, topic: Optional[str] = None, tail: float = BAG_TAIL_S) -> CommandRun:
    """Return a bag's velocity commands as a run (raises ``bags.BagError``)."""
    from ..interface import bags
    vb = bags.read_velocity(path, topic)
    name = os.path.basename(os.path.normpath(str(path))) or 'bag'
    return CommandRun(name, 'bag', tuple(vb.events), vb.duration + max(0.0, float(tail)),
                      description=f'{len(vb.events)} commands on {vb.topic} ({vb.msgtype})')


# ====================================================================== built-in kinds
def singular_rows(cfg: Optional[Config] = None) -> List[float]:
    """Return the distinct |theta| of the singular points (the rows they lie on)."""
    cfg = cfg or default_config()
    rows = sorted({round(abs(float(t)), 6) for t in singular_points(cfg.geometry)[:, 1]})
    return rows


def _twist(rho: float, phi: float, theta: float, d: float) -> Twist:
    vx, vy, w = from_sph(rho, phi, theta, d)
    return float(vx), float(vy), float(w)


def _events(samples: Sequence[Optional[Twist]], rate: float = RATE) -> Tuple[Event, ...]:
    """Return events at ``rate`` Hz; None samples send nothing (the stream pauses)."""
    return tuple((k / rate, tw) for k, tw in enumerate(samples) if tw is not None)


def sweep(seed: int = 0, cfg: Optional[Config] = None) -> CommandRun:
    """
    Return a sweep of phi once round at a theta on or near a singular row.

    Seed 0 is the reference case: phi from 0 to 2 pi at theta = 0.79 (through the row of
    singular points at pi/4 on Care-O-bot 3), 0.3 m/s, +-0.01 rad of jitter at 50 Hz, in
    8 s. Other seeds draw the row (either sign), an offset from it of at most 0.1 rad, the
    start and direction of phi, the speed (0.2-0.4 m/s) and the time (6-10 s). The sweep
    ends with 1 s of zero twist.
    """
    cfg = cfg or default_config()
    d = cfg.geometry.d_max
    rng = random.Random(_STREAM['sweep'] + seed)
    if seed == 0:
        theta, phi0, direction, rho, secs = 0.79, 0.0, 1.0, 0.3, 8.0
    else:
        row = rng.choice(singular_rows(cfg))
        theta = rng.choice((-1.0, 1.0)) * row + rng.uniform(-0.1, 0.1)
        phi0 = rng.uniform(-math.pi, math.pi)
        direction = rng.choice((-1.0, 1.0))
        rho, secs = rng.uniform(0.2, 0.4), rng.uniform(6.0, 10.0)
    n = int(round(secs * RATE))
    samples: List[Optional[Twist]] = []
    for k in range(n):
        phi = phi0 + direction * 2.0 * math.pi * k / max(n - 1, 1)
        samples.append(_twist(rho, phi + rng.uniform(-SWEEP_NOISE, SWEEP_NOISE),
                              theta + rng.uniform(-SWEEP_NOISE, SWEEP_NOISE), d))
    samples += [(0.0, 0.0, 0.0)] * int(RATE)
    design = {'theta': round(theta, 6), 'phi0': round(phi0, 6), 'direction': direction,
              'rho': round(rho, 6), 'sweep_s': round(n / RATE, 6), 'noise_rad': SWEEP_NOISE}
    return CommandRun(f'sweep{seed}', 'sweep', _events(samples), len(samples) / RATE,
                      description=f'phi swept once round at theta {theta:.3f}, '
                                  f'{rho:.2f} m/s, in {n / RATE:.1f} s', design=design)


class _Stick:
    """Joystick-like noise: a slow drift (first-order, 0.3 s) plus fast jitter."""

    def __init__(self, rng: random.Random, drift: float, jitter: float):
        self.rng, self.drift, self.jitter = rng, drift, jitter
        self.state = [0.0, 0.0, 0.0]
        self.alpha = 1.0 / (1.0 + 0.3 * RATE)

    def __call__(self, scale: Sequence[float]) -> List[float]:
        out = []
        for i, s in enumerate(scale):
            self.state[i] += self.alpha * (self.rng.gauss(0.0, 1.0) * 3.0 - self.state[i])
            out.append(s * (self.drift * self.state[i]
                            + self.jitter * self.rng.uniform(-1.0, 1.0)))
        return out


def noisy(seed: int = 0, cfg: Optional[Config] = None) -> CommandRun:
    """
    Return targets held 2-3 s each with joystick-like noise on every component.

    Four targets at 0.15-0.4 m/s; every other one lies within 0.05-0.3 rad of a singular
    point (held near it, so it may be approached as close as it needs). The noise: a drift
    of about 0.02 m/s (0.07 rad/s in w) and a jitter of +-0.01 m/s at 50 Hz. The targets
    count for time_to_targets with the noise-free twists; 1 s of zero twist ends it.
    """
    cfg = cfg or default_config()
    d = cfg.geometry.d_max
    rng = random.Random(_STREAM['noisy'] + seed)
    stick = _Stick(rng, 0.02, 0.01)
    pts = singular_points(cfg.geometry)
    targets, holds, samples = [], [], []
    for i in range(4):
        if i % 2 == 1:
            p, t = pts[rng.randrange(len(pts))][:2]
            ang = rng.uniform(0.0, 2.0 * math.pi)
            off = rng.uniform(0.05, 0.3)
            phi, theta = float(p) + off * math.cos(ang), float(t) + 0.5 * off * math.sin(ang)
        else:
            phi, theta = rng.uniform(-math.pi, math.pi), rng.uniform(-1.2, 1.2)
        tw = _twist(rng.uniform(0.15, 0.4), phi, theta, d)
        hold = round(rng.uniform(2.0, 3.0) * RATE) / RATE
        targets.append(tw)
        holds.append(hold)
        for _ in range(int(round(hold * RATE))):
            nx, ny, nw = stick((1.0, 1.0, 1.0 / d))
            samples.append((tw[0] + nx, tw[1] + ny, tw[2] + nw))
    switches = list(np.round(np.cumsum([0.0] + holds), 9))
    samples += [(0.0, 0.0, 0.0)] * int(RATE)
    return CommandRun(f'noisy{seed}', 'noisy', _events(samples), len(samples) / RATE,
                      tuple(float(s) for s in switches), tuple(targets),
                      description='4 targets held 2-3 s with joystick-like noise',
                      design={'holds_s': holds})


def teleop(seed: int = 0, cfg: Optional[Config] = None) -> CommandRun:
    """
    Return a synthetic teleoperation session of about 20 s.

    A sequence of stick moves: ramps (0.2-1 s) to a new stick position (vx up to
    0.4 m/s, vy up to 0.3 m/s, w up to 0.8 rad/s, some axes often left at zero), holds of
    0.5-2.5 s, releases (a quick ramp to zero, then zeros, or no messages at all as when a
    dead-man button is let go) and reversals (the stick pulled through to the opposite
    side), with a little jitter on every axis that is deflected. Ends at rest.
    """
    cfg = cfg or default_config()
    rng = random.Random(_STREAM['teleop'] + seed)
    stick = _Stick(rng, 0.005, 0.004)
    full = (0.4, 0.3, 0.8)
    pos = [0.0, 0.0, 0.0]
    samples: List[Optional[Twist]] = [(0.0, 0.0, 0.0)] * int(0.2 * RATE)
    moves = []

    def ramp(goal, secs):
        n = max(1, int(round(secs * RATE)))
        start = list(pos)
        for k in range(1, n + 1):
            a = k / n
            cur = [s + a * (g - s) for s, g in zip(start, goal)]
            hold(cur, 1)
        pos[:] = goal

    def hold(cur, n):
        for _ in range(n):
            noise = stick(full)
            samples.append(tuple(c + (e if c != 0.0 else 0.0) for c, e in zip(cur, noise)))

    while len(samples) < 18 * RATE:
        what = rng.random()
        if what < 0.5 or not any(pos):
            goal = [rng.uniform(-f, f) if rng.random() < 0.6 else 0.0 for f in full]
            if not any(goal):
                goal[0] = rng.choice((-1.0, 1.0)) * rng.uniform(0.1, full[0])
            ramp(goal, rng.uniform(0.2, 1.0))
            moves.append('ramp')
        elif what < 0.75:
            ramp([-v for v in pos], rng.uniform(0.3, 0.8))
            moves.append('reversal')
        else:
            ramp([0.0, 0.0, 0.0], rng.uniform(0.05, 0.2))
            if rng.random() < 0.5:
                samples.extend([(0.0, 0.0, 0.0)] * int(rng.uniform(0.3, 1.0) * RATE))
                moves.append('release')
            else:
                samples.append((0.0, 0.0, 0.0))
                samples.extend([None] * int(rng.uniform(0.3, 1.0) * RATE))
                moves.append('dead-man release')
            continue
        hold(pos, int(rng.uniform(0.5, 2.5) * RATE))
    ramp([0.0, 0.0, 0.0], 0.2)
    samples.extend([(0.0, 0.0, 0.0)] * int(RATE))
    return CommandRun(f'teleop{seed}', 'teleop', _events(samples), len(samples) / RATE,
                      description=f'synthetic teleop: {len(moves)} stick moves',
                      design={'moves': moves})


def steps(seed: Optional[int] = None, cfg: Optional[Config] = None) -> CommandRun:
    """Return the built-in held-targets scenario (seed None) or a random variant of it."""
    cfg = cfg or default_config()
    s = sc.builtin(cfg) if seed is None else sc.random_scenario(seed, cfg)
    return from_scenario(s)


def make_kind(kind: str, seed: Optional[int] = None, cfg: Optional[Config] = None
              ) -> CommandRun:
    """Return the built-in command run of ``kind`` (``KINDS``) for ``seed``."""
    if kind == 'steps':
        return steps(seed, cfg)
    makers = {'sweep': sweep, 'noisy': noisy, 'teleop': teleop}
    if kind not in makers:
        raise sc.ScenarioError(f'unknown kind {kind!r}; known: {", ".join(KINDS)}')
    return makers[kind](0 if seed is None else int(seed), cfg)
