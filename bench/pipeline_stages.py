#!/usr/bin/env python3
"""
Where a control cycle of the bag replay spends its CPU time, stage by stage.

Runs the closed loop of ``cob_mpc_replay`` (``sim.simulate`` on the bag's commands, the
plant model at 100 Hz) per controller and prints, per 50 Hz cycle, the thread CPU time
(``time.thread_time``) of each stage of ``BaseController.update`` (the command conditioning,
the target choice, the ICM controller's step, the rho goal and step, the desaturation and,
within it, its lookahead over the horizon, the clearance), the rest of ``update``, and the
loop around it (two plant steps and the log). The stages are timed by wrapping them, which
adds about a microsecond per wrapped call; ``total`` is the same loop timed without the
wrappers, in the same process, and ``wrapped`` the wrapped loop (its excess over ``total``
is what the wrappers cost). The median over ``--repeat`` runs, after one warm-up run.

    python bench/pipeline_stages.py [--bag DIR] [--controllers mpc_route,pf] [--repeat 5]
                                    [--json FILE]
"""

import argparse
import json
from pathlib import Path
import statistics
import sys
import time
import types

from cob_mpc_base.config import default_config
from cob_mpc_base.interface.bags import read_velocity
from cob_mpc_base.sim import closed_loop

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_BAG = ROOT / 'test' / 'data' / 'bags' / 'neato_person_follower'
TAIL_S = 2.0                 # simulated after the last command, as the replay tool does
# (label, attribute path on the BaseController) of the stages timed inside update
STAGES = (('conditioner', '_conditioner'), ('target choice', 'choose_target'),
          ('icm step', 'icm.step'), ('rho goal + step', '_rho_goal'),
          ('rho goal + step', '_rho_step'), ('desaturation', 'desaturation.desaturate'),
          ('  of it lookahead', 'desaturation.lookahead_cap'), ('clearance', '_clearance'))
INSIDE = ('conditioner', 'target choice', 'icm step', 'rho goal + step', 'desaturation',
          'clearance')


def _timed(fn, label, acc):
    """Return fn wrapped to add its thread CPU time to acc[label]."""
    clock = time.thread_time

    def wrapped(*args, **kwargs):
        t0 = clock()
        out = fn(*args, **kwargs)
        acc[label] = acc.get(label, 0.0) + clock() - t0
        return out
    return wrapped


class _TimedCall:
    """A callable object whose calls are timed; everything else goes to the object."""

    def __init__(self, obj, label, acc):
        self._obj, self._call = obj, _timed(obj.__call__, label, acc)

    def __call__(self, *args, **kwargs):
        return self._call(*args, **kwargs)

    def __getattr__(self, name):
        return getattr(self._obj, name)


def _instrument(bc, acc):
    """Wrap the stages of one BaseController (instance attributes only) and its update."""
    for label, path in STAGES:
        *owner_path, name = path.split('.')
        owner = bc
        for part in owner_path:
            owner = getattr(owner, part)
        fn = getattr(owner, name)
        method = isinstance(fn, (types.MethodType, types.FunctionType))
        setattr(owner, name, _timed(fn, label, acc) if method else _TimedCall(fn, label, acc))
    bc.update = _timed(bc.update, 'update', acc)


def run(cfg, events, duration, controller: str, wrap: bool):
    """Return (run log, {stage: seconds}, loop seconds) of one closed-loop run."""
    acc = {}
    orig = closed_loop.make_pipeline

    def make(*args, **kwargs):
        bc = orig(*args, **kwargs)
        if wrap:
            _instrument(bc, acc)
        return bc
    closed_loop.make_pipeline = make
    try:
        t0 = time.thread_time()
        log = closed_loop.simulate(cfg, events, duration=duration, controller=controller)
        loop = time.thread_time() - t0
    finally:
        closed_loop.make_pipeline = orig
    return log, acc, loop


def stages(bag, controllers, repeat):
    """Return {controller: {stage: microseconds per cycle}} (medians over the runs)."""
    cfg = default_config()
    vb = read_velocity(bag)
    events = vb.events
    duration = (max(t for t, _ in events) if events else 0.0) + TAIL_S
    out = {}
    for c in controllers:
        run(cfg, events, duration, c, True)                  # warm up
        per = {}
        for _ in range(max(1, repeat)):
            log, _, plain = run(cfg, events, duration, c, False)
            _, acc, loop = run(cfg, events, duration, c, True)
            cycles = len(log.t)
            inside = sum(acc.get(k, 0.0) for k in INSIDE)
            rows = dict(acc)
            rows['rest of update'] = acc['update'] - inside
            rows['plant steps + log'] = loop - acc['update']
            rows['wrapped'] = loop
            rows['total'] = plain
            for k, v in rows.items():
                per.setdefault(k, []).append(1e6 * v / cycles)
        out[c] = {k: round(statistics.median(v), 1) for k, v in per.items()}
        out[c]['cycles'] = cycles
    return out


ORDER = ('conditioner', 'target choice', 'icm step', 'rho goal + step', 'desaturation',
         '  of it lookahead', 'clearance', 'rest of update', 'update', 'plant steps + log',
         'wrapped', 'total')


def main(argv=None) -> int:
    """Entry point."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--bag', default=str(DEFAULT_BAG), help='bag to replay (the Neato one)')
    ap.add_argument('--controllers', default='mpc_route,pf', help='comma-separated')
    ap.add_argument('--repeat', type=int, default=5, help='runs per controller')
    ap.add_argument('--json', help='also write the figures to this file')
    a = ap.parse_args(argv)
    controllers = [c for c in a.controllers.split(',') if c]
    res = stages(a.bag, controllers, a.repeat)
    print(f'thread CPU per 50 Hz cycle [us], median of {a.repeat} runs')
    print(f"{'stage':<20}" + ''.join(f'{c:>12}' for c in controllers))
    for k in ORDER:
        print(f'{k:<20}' + ''.join(f'{res[c].get(k, 0.0):>12.1f}' for c in controllers))
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps({'bag': a.bag, 'repeat': a.repeat,
                                            'controllers': res}, indent=2) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
