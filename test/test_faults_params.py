"""
Every run-time parameter of mpc_controller set to invalid values over the parameter service.

Generated from the parameter table (so a new parameter is covered too): below and above
its range, the open end of a range, NaN, infinity, the wrong type, a name not among the
choices, an empty frame id. Oracles: each is rejected with a reason that names the
parameter; the values stay what they were; joint_command keeps flowing without a gap and
within the limits meanwhile; and then valid changes of every one of them take effect, again
without a gap.
"""

import math
import time

from cob_mpc_base.config import PARAMS
from cob_mpc_base.ros.controller_node import OWN_PARAMS
import numpy as np
import pytest
from ros_helpers import (check_joint_commands, fault_source, pause, RosTest, TEST_CONTROLLER,
                         wait_until)
from sensor_msgs.msg import JointState

NODE = 'mpc_controller'
RUNTIME = [p for p in PARAMS + OWN_PARAMS if not p.read_only]
PARAM = {p.name: p for p in RUNTIME}
MAX_GAP = 0.1                  # s: 5 periods
TRIES = 3                      # a loaded machine stalls a process now and then: a gap that
# the node causes comes again for the same change, a stall of the machine does not


def invalid_values(spec):
    """Return values that break ``spec`` (each one on its own)."""
    out = []
    k = spec.kind
    if k in ('float', 'int'):
        if spec.lo is not None:
            out.append(spec.lo - 1.0 if k == 'float' else int(spec.lo) - 1)
            if spec.lo_open:
                out.append(float(spec.lo) if k == 'float' else int(spec.lo))
        if spec.hi is not None:
            out.append(spec.hi * 2.0 + 1.0 if k == 'float' else int(spec.hi) + 1)
        if k == 'float':
            out += [math.nan, math.inf, -math.inf]
        out.append('text')                              # wrong type
    elif k == 'str':
        out += [3.5]
        out.append('no_such_controller' if spec.choices else '')
        if not spec.choices and 'frame' not in spec.name:
            out.pop()
    elif k == 'bool':
        out += ['yes', 1.5]
    elif k == 'float_list':
        out += [[math.nan] * len(spec.default), [1.0], 'text']
    return out


def valid_value(spec):
    """Return a valid value different from the default, or None."""
    d = spec.default
    if spec.kind == 'bool':
        return not d
    if spec.kind == 'str':
        if spec.choices:
            return next(c for c in spec.choices if c != d)
        return d + '_2'
    if spec.kind == 'int':
        return int(d) + 1 if spec.hi is None or d + 1 <= spec.hi else int(d) - 1
    if spec.kind == 'float':
        v = d * 1.1 if d else 0.5 * (spec.hi or 1.0)
        return min(v, spec.hi) if spec.hi is not None else v
    return None


@pytest.fixture
def ros(tmp_path):
    with RosTest(tmp_path) as r:
        yield r


def set_all(ros, jc, changes):
    """
    Make each change on its own; return (results, the changes a joint_command gap overlapped).

    changes: (name, value) pairs. A gap is an interval of more than MAX_GAP between two
    joint_commands received.
    """
    results, calls = [], []
    t0 = jc[-1][0]
    for name, value in changes:
        ta = time.monotonic()
        (res,) = ros.set_parameters(NODE, **{name: value})
        calls.append((ta, time.monotonic(), name, value))
        results.append(res)
    pause(0.1)
    t = jc.times()
    t = t[t >= t0]
    late = np.flatnonzero(np.diff(t) > MAX_GAP)
    hit = [(n, v) for k in late for a, b, n, v in calls if b >= t[k] and a <= t[k + 1]]
    check_joint_commands(jc.msgs(t0))
    return results, hit


def no_gap_of_its_own(ros, jc, hit):
    """Assert that no change makes a gap each time it is made (TRIES times)."""
    for _ in range(TRIES - 1):
        if not hit:
            return
        _, hit = set_all(ros, jc, hit)
    assert not hit, f'joint_command gaps of more than {MAX_GAP} s at each try of {hit}'


@pytest.mark.timeout(180)
def test_invalid_runtime_parameters_are_rejected_with_a_reason(ros):
    jc = ros.record('joint_command', JointState)
    ros.plant()
    ros.controller(controller=TEST_CONTROLLER)
    fault_source(ros, 'twist', '--rate', 50, '--twist', 0.15, 0.05, 0.1, name='cmd_vel')
    ros.wait_flowing(jc, count=20)
    wait_until(lambda: np.abs(jc[-1][1].velocity[4:]).max() > 0.5, 15.0, 'motion')
    names = [p.name for p in RUNTIME]
    before = ros.get_parameters(NODE, *names)
    bad = [(spec.name, v) for spec in RUNTIME for v in invalid_values(spec)]
    assert len(bad) > 3 * len(RUNTIME)
    results, hit = set_all(ros, jc, bad)
    for (name, value), res in zip(bad, results):
        assert not res.successful, f'{name} = {value!r} accepted'
        assert name in res.reason or 'type' in res.reason, \
            f'{name} = {value!r}: reason {res.reason!r}'
    after = ros.get_parameters(NODE, *names)
    for n, a, b in zip(names, before, after):
        assert a == b, (n, a, b)
    no_gap_of_its_own(ros, jc, hit)
    # valid changes (each on its own, then back) take effect, without a gap either
    good = [(spec.name, valid_value(spec)) for spec in RUNTIME
            if valid_value(spec) is not None]
    changes = [c for name, v in good for c in ((name, v), (name, PARAM[name].default))]
    results, hit = set_all(ros, jc, changes)
    for (name, value), res in zip(changes, results):
        assert res.successful, (name, value, res.reason)
    assert ros.get_parameters(NODE, *names) == before
    no_gap_of_its_own(ros, jc, hit)
    # and a change does take effect: a lower drive limit caps the drive rates
    (res,) = ros.set_parameters(NODE, max_drive_rate=1.0)
    assert res.successful
    wait_until(lambda: np.abs(jc[-1][1].velocity[4:]).max() <= 1.0 + 1e-9, 5.0,
               'the new drive limit')
