"""
mpc_controller and mock_plant held up by the machine (SIGSTOP, then SIGCONT) while moving.

A busy PC or a virtual machine stalls a process for 0.1-0.2 s now and then. The controller's
timer then fires once, late. Oracles: the steer targets published across the stall move as
their rates say over the time that really passed (the setpoint timeline keeps to the clock:
no jump against the driver, which carried the last setpoint on meanwhile), the stall is not
taken for lost feedback or a timed-out command (the messages sent meanwhile wait in the
queue), and the drives do not dip. The plant stalled likewise steps every period that
passed: its joints keep to the clock.
"""

import math
import time

from cob_mpc_base.pipeline.timeline import MAX_CATCH_UP
from geometry_msgs.msg import Twist
import numpy as np
import pytest
from ros_helpers import (check_joint_commands, joint_arrays, JOINTS, PERIOD, RosTest,
                         StallPlan, STEER_JUMP_TOL, steer_jumps, TEST_CONTROLLER, twist)
from sensor_msgs.msg import JointState

SPEED, TURN = 0.25, 0.8        # m/s; rad/s the direction of travel turns (steering moves)
STALL = 0.15                   # s
CMD_VEL_TIMEOUT = 0.2          # s, the default


@pytest.fixture
def ros(tmp_path):
    with RosTest(tmp_path) as r:
        yield r


@pytest.mark.timeout(60)
def test_a_stalled_controller_keeps_its_setpoints_on_the_clock(ros):
    jc = ros.record('joint_command', JointState)
    ros.plant()
    ctrl = ros.controller(controller=TEST_CONTROLLER)
    pub = ros.publisher('cmd_vel', Twist)
    ros.wait_for_subscriber(pub)
    ros.wait_for_messages(jc, 5, what='joint_command')
    k = [0]

    def sweep():                          # a direction of travel that keeps turning
        k[0] += 1
        a = TURN * k[0] / 50.0
        return twist(SPEED * math.cos(a), SPEED * math.sin(a), 0.0)
    sends = []                            # when this test published (its own hold-ups)

    def sent():
        sends.append(time.monotonic())
    ros.stream(pub, sweep, 2.0, on_tick=sent)     # up to speed, steering under way
    plan = StallPlan(ctrl, starts=[0.3, 1.3, 2.3], duration=STALL)

    def tick():
        sent()
        plan()
    try:
        t0 = jc[-1][0]
        t1 = ros.stream(pub, sweep, 3.2, on_tick=tick)
    finally:
        plan.resume()
    assert len(plan.stalls) == 3 and min(b - a for a, b in plan.stalls) >= 0.9 * STALL
    msgs = jc.msgs(t0, t1)
    check_joint_commands(msgs)
    jumps, gaps = steer_jumps(msgs)
    stalled = gaps > 0.1
    assert stalled.sum() >= 3, f'the stalls do not show in the stamps: {np.sort(gaps)[-5:]}'
    # the steering was moving across the stalls (else there is nothing to see)
    _, _, vel = joint_arrays(msgs)
    rate = np.abs(vel[:-1][stalled, :4]).max()
    assert rate > 0.5 * TURN
    # The caught-up periods hold the last command the node had (the ones sent during the
    # stall are taken after it), so the steer rates change across a stall and the
    # trapezoid of the two end rates is off by about rate x period for a stall of 0.15 s.
    # A stall that a loaded machine made longer (the test's SIGCONT late) takes
    # proportionally more; a stall left uncaught would show rate x (gap - period).
    allowed = rate * PERIOD * np.maximum(1.0, gaps[stalled] / (STALL + PERIOD)) + 0.005
    assert np.all(jumps[stalled] < allowed), \
        (f'steer targets jumped {jumps[stalled]} rad across the stalls of '
         f'{gaps[stalled]} s (rate {rate:.2f}; allowed {allowed})')
    assert np.all(allowed < 0.5 * rate * (gaps[stalled] - PERIOD))   # still tells the two
    assert jumps.max() < STEER_JUMP_TOL
    # no false alarm: neither the feedback nor the command was taken for lost
    out = ctrl.output()
    assert 'joint_states lost' not in out, out[-2000:]
    # (unless the machine held this test's publisher up for half the timeout: then the
    # command may really have aged out, which is not the controller's stall)
    send_gap = float(np.diff(sends).max())
    assert 'cmd_vel timed out' not in out or send_gap > 0.5 * CMD_VEL_TIMEOUT, \
        (send_gap, out[-2000:])
    drive = np.abs(vel[:, 4:]).max(axis=1)
    assert drive.min() > 0.9 * drive.max(), (drive.min(), drive.max())


DRIVE_RATE = 4.0               # rad/s of every drive wheel (0.3 m/s ahead)


@pytest.mark.timeout(60)
def test_a_stalled_plant_catches_up_the_time_that_passed(ros):
    """
    The plant stalled three times while its drives turn at a constant rate.

    Each joint_states after a stall must show the drive positions advanced by the rate
    times the time between the stamps (the plant stepped every period that passed), not
    by one step: left behind, the simulated base would lag the clock by the stall.
    """
    js = ros.record('joint_states', JointState)
    plant = ros.plant()
    pub = ros.publisher('joint_command', JointState)
    ros.wait_for_subscriber(pub)
    ros.wait_for_messages(js, 5, what='joint_states')

    def command():
        m = JointState(name=list(JOINTS), position=[0.0] * 4 + [math.nan] * 4,
                       velocity=[0.0] * 4 + [DRIVE_RATE] * 4)
        m.header.stamp = ros.node.get_clock().now().to_msg()
        return m
    ros.stream(pub, command, 1.0)                       # up to speed
    plan = StallPlan(plant, starts=[0.3, 1.3, 2.3], duration=STALL)
    try:
        t0 = js[-1][0]
        t1 = ros.stream(pub, command, 3.2, on_tick=plan)
    finally:
        plan.resume()
    assert len(plan.stalls) == 3 and min(b - a for a, b in plan.stalls) >= 0.9 * STALL
    t, pos, vel = joint_arrays(js.msgs(t0, t1))
    assert np.abs(vel[:, 4:] - DRIVE_RATE).max() < 1e-6, 'the drives did not keep their rate'
    dt = np.diff(t)
    moved = np.diff(pos[:, 4:], axis=0)
    stalled = dt > 0.1
    assert stalled.sum() >= 3, f'the stalls do not show in the stamps: {np.sort(dt)[-5:]}'
    # the positions stand for the plant's grid time, the stamps for the send time: they
    # differ by less than one plant period (0.01 s) at each end; a stall the loaded machine
    # drew out beyond the catch-up bound is caught up to that bound
    err = np.abs(moved - DRIVE_RATE * np.minimum(dt, MAX_CATCH_UP)[:, None]).max(axis=1)
    assert err[stalled].max() < DRIVE_RATE * 0.02, \
        f'the drives moved {moved[stalled, 0]} rad across stalls of {dt[stalled]} s'
    assert err.max() < DRIVE_RATE * 0.02
