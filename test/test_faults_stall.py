"""
mpc_controller and mock_plant held up by the machine (SIGSTOP, then SIGCONT) while moving.

A busy PC or a virtual machine stalls a process for 0.1-0.2 s now and then. The controller's
timer then fires once, late. Oracles: the steer targets published across the stall move as
their rates say over the time that really passed (the setpoint timeline keeps to the clock:
no jump against the driver, which carried the last setpoint on meanwhile), the stall is not
taken for lost feedback or a timed-out command (the messages sent meanwhile wait in the
queue), and the drives do not dip. The plant stalled likewise steps every period that
passed: its joints keep to the clock. A plant held up past the feedback timeout while the
wheels steer: the controller stops the base and restarts from where the wheels are (the
driver carried the last setpoint on meanwhile: they are not where the last target was).
"""

import math
import os
import re
import signal
import time

from cob_mpc_base.config import default_config
from cob_mpc_base.model.kinematics import forward
from cob_mpc_base.pipeline.timeline import MAX_CATCH_UP
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from ros_helpers import (check_joint_commands, commanded_fighting, fault_source, joint_arrays,
                         JOINTS, odom_arrays, on_time, pause, PERIOD, restart_times,
                         RosTest, StallPlan, stamp_s, STEER_ACC, STEER_JUMP_TOL, steer_jumps,
                         TEST_CONTROLLER, twist, wait_until)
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


HELD_UP = 0.5                  # s: beyond the catch-up bound (MAX_CATCH_UP)
SPIN = 0.4                     # rad/s the base turns meanwhile (the wheels steer unequally)
FIGHT_TOL = 0.005              # m/s: rigid-fit residual of the measured wheels


def _fighting(pos, vel) -> np.ndarray:
    """Return the rigid-fit residual [m/s] of each row of steer angles and joint rates."""
    g = default_config().geometry
    return np.array([forward(g, p[:4], v[:4], v[4:])[1] for p, v in zip(pos, vel)])


@pytest.mark.timeout(60)
def test_a_controller_held_past_the_catch_up_bound_goes_on_from_the_wheels(ros):
    """
    The controller held up 0.5 s while the base turns and the wheels steer.

    The mock driver carries the last setpoint on meanwhile, each wheel at its own rate, so
    the wheels leave the common ICM (they fight, the machine's doing) and go on beyond
    where the controller's plan is. The first target after the hold-up must be where the
    wheels are, one period on at their rates, within what one period's acceleration
    changes (the plan of the inputs the node had lagged them by about 0.5 rad: a pull back);
    the commands bring the wheels back onto one ICM (fighting less, on the way, than the
    wheels did when it went on), and 0.15 s later they are on one ICM and the measured
    wheels no longer fight. Judged on the stamps of joint_command and of joint_states.
    """
    jc = ros.record('joint_command', JointState)
    ros.plant()
    # (the timeouts are not the subject: a loaded machine holding the plant or this test
    # up for a moment must not stop the base)
    ctrl = ros.controller(controller=TEST_CONTROLLER, joint_state_timeout=0.6,
                          cmd_vel_timeout=0.6)
    pub = ros.publisher('cmd_vel', Twist)
    ros.wait_for_subscriber(pub)
    ros.wait_for_messages(jc, 5, what='joint_command')
    k = [0]

    def sweep():                          # the direction of travel turns, the base turns
        k[0] += 1
        a = TURN * k[0] / 50.0
        return twist(SPEED * math.cos(a), SPEED * math.sin(a), SPIN)
    ros.stream(pub, sweep, 2.0)           # up to speed, steering under way
    plan = StallPlan(ctrl, starts=[0.3], duration=HELD_UP)
    try:
        ros.stream(pub, sweep, 2.0, on_tick=plan)
    finally:
        plan.resume()
    restarted = 'restarted from the measured wheel state'
    wait_until(lambda: restarted in ctrl.output(), 5.0, 'the restart in the log')
    assert len(plan.stalls) == 1 and plan.stalls[0][1] - plan.stalls[0][0] >= 0.9 * HELD_UP
    out = ctrl.output()
    assert 'beyond the catch-up bound' in out, out[-2000:]
    out = out[out.index('beyond the catch-up bound'):]
    assert 'joint_states lost' not in out and 'cmd_vel timed out' not in out, out[-2000:]
    msgs = [m for _, m in list(jc)]
    t, steer, rates = check_joint_commands(msgs)
    gaps = np.diff(t)
    held = int(np.argmax(gaps))
    assert gaps[held] > MAX_CATCH_UP + PERIOD, f'the hold-up does not show: {gaps[held]:.3f} s'
    first = held + 1
    assert first + 20 < len(t), 'too few commands after the hold-up'
    assert np.abs(rates[held, :4]).max() > 0.5 * TURN       # the wheels were steering
    # where the wheels are at the first command's stamp: the newest joint_states before
    # it, gone on at its rates (the driver carried a setpoint on: constant rates)
    m_t, m_pos, m_vel = joint_arrays([m for _, m in list(ros.measured)])
    i = np.flatnonzero(m_t <= t[first])[-1]
    wheels = m_pos[i, :4] + (t[first] - m_t[i]) * m_vel[i, :4]
    off = np.abs(steer[first, :4] - wheels - PERIOD * m_vel[i, :4]).max()
    assert off < STEER_ACC * PERIOD ** 2 + 0.05, \
        (f'the first target after the hold-up is {off:.3f} rad from the wheels: '
         f'{steer[first, :4]} against {wheels}')
    # the commands take the wheels from where they are (off one ICM) back onto one: on the
    # way they fight less than the wheels did when the controller went on, then not at all
    found = _fighting(m_pos[i:i + 1], m_vel[i:i + 1])[0]
    bridge = _fighting(steer[first:], rates[first:]).max()
    assert bridge <= found + 0.005, (bridge, found)
    late = t >= t[first] + 0.15
    cmd_fight = _fighting(steer[late], rates[late]).max()
    assert cmd_fight < 1e-6, f'commands fight each other at {cmd_fight * 1e3:.2f} mm/s'
    # the measured wheels: no fighting from 0.15 s after the restart on (samples after a
    # hold-up of the plant, or a late setpoint, the machine's, left out)
    ok = on_time(m_t, t, settle=0.15) & (m_t >= t[first] + 0.15) & (m_t <= t[first] + 1.0)
    assert ok.sum() >= 10, f'only {ok.sum()} joint_states on time after the restart'
    fight = _fighting(m_pos[ok], m_vel[ok])
    assert fight.max() < FIGHT_TOL, f'the wheels fight at {fight.max() * 1e3:.1f} mm/s'
    # the test holds what it is about: during the hold-up the wheels went on, off one ICM
    during = (m_t > t[held]) & (m_t < t[first])
    assert _fighting(m_pos[during], m_vel[during]).max() > 2 * FIGHT_TOL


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


HELD = 0.4                     # s: past the feedback timeout (0.1 s) and the braking


@pytest.mark.timeout(60)
def test_a_plant_held_past_the_feedback_timeout_restarts_from_the_wheels(ros):
    """
    The plant held up 0.4 s while the wheels steer towards a new command.

    The controller stops the base (the feedback is lost), and when the joint states come
    back it restarts from the measured wheel state: the mock driver carried the last
    setpoint's rates on while held up, so the wheels are not where the last target was, and
    the first target after the restart is where they are (no pull back, no jump against the
    wheels). Then the base goes on to the command; no command fights.
    """
    jc, gt = ros.record('joint_command', JointState), ros.record('ground_truth/odom', Odometry)
    plant = ros.plant()
    ctrl = ros.controller(controller=TEST_CONTROLLER)
    ros.wait_flowing(jc, gt)
    cmd = (0.15, 0.1, 0.2)
    fault_source(ros, 'twist', '--rate', 50, '--twist', *cmd, name='cmd_vel')
    wait_until(lambda: np.abs(jc[-1][1].velocity[:4]).max() > 1.0, 10.0, 'the wheels to steer')
    t0 = time.time()
    os.kill(plant.pid, signal.SIGSTOP)
    try:
        time.sleep(HELD)
    finally:
        os.kill(plant.pid, signal.SIGCONT)
    held = time.time() - t0
    wait_until(lambda: 'joint_states are back' in ctrl.output(), 5.0, 'the feedback back')

    def moving_with_cmd():
        tw = odom_arrays(gt.msgs(gt.times()[-1] - 0.5))[2]
        return np.abs(tw.mean(axis=0) - cmd).max() < 0.03
    wait_until(lambda: len(gt) > 60 and moving_with_cmd(), 15.0, 'the base to move with cmd')
    pause(0.2)
    assert held >= 0.9 * HELD
    # one warning for the hold-up (a loaded machine may hold the plant up at other times)
    lost = [float(x) for x in re.findall(r'\[WARN\] \[([0-9.]+)\] \[[^]]*\]: joint_states lost',
                                         ctrl.output())]
    assert sum(t0 <= x <= t0 + held for x in lost) == 1, (t0, held, lost)
    msgs = [m for _, m in list(jc) if stamp_s(m) >= t0 - 1.0]
    check_joint_commands(msgs)           # a jump only to the measured wheel state
    t = np.array([stamp_s(m) for m in msgs])
    _, steer, rates = joint_arrays(msgs)
    rest = np.flatnonzero((t > t0) & np.all(rates == 0.0, axis=1))
    assert len(rest), 'the base was not stopped without feedback'
    first = rest[-1] + 1                 # the restart: the first command after the stop
    assert first < len(msgs) and not np.all(rates[first] == 0.0)
    # where the wheels are: the joint_states the controller took (one of those stamped in
    # the 50 ms before the command: the newest it had received by its tick)
    m_t, m_pos, _ = joint_arrays([m for _, m in list(ros.measured)])
    near = np.flatnonzero((m_t <= t[first]) & (m_t >= t[first] - 0.05))
    assert len(near), 'no joint_states just before the restart'
    ahead = steer[first, :4] - PERIOD * rates[first, :4]
    errs = np.abs(m_pos[near, :4] - ahead).max(axis=1)
    took = near[int(np.argmin(errs))]
    assert errs.min() < STEER_JUMP_TOL, (steer[first, :4], m_pos[took, :4])
    # where the wheels went on, away from the held target (by the last rate for up to
    # 0.1 s; not where a loaded machine delivered the SIGSTOP late, as the steering eased,
    # or the plant had pulled them back before the controller took them), the restart went
    # to them, not to that target
    moved = np.abs(m_pos[took, :4] - steer[rest[-1], :4]).max()
    if moved > 2 * STEER_JUMP_TOL:
        assert errs.min() < 0.5 * moved, (errs.min(), moved)
    assert _fighting(steer, rates).max() < 1e-6, 'commands fight each other'


def _commands(steer, rates, t0=100.0):
    msgs = []
    for i, (p, v) in enumerate(zip(steer, rates)):
        m = JointState(name=list(JOINTS), position=list(p) + [math.nan] * 4,
                       velocity=list(v) + [0.0] * 4)
        m.header.stamp.sec, m.header.stamp.nanosec = int(t0), int(round(i * PERIOD * 1e9))
        msgs.append(m)
    return msgs


def test_the_jump_check_takes_only_a_move_to_the_measured_wheels():
    """A target step passes only to the measured angles, and from or to zero rates."""
    a, b = [0.5] * 4, [0.7] * 4
    still, moving = [0.0] * 4, [0.3] * 4
    wheels = _commands([b], [still], t0=100.0)      # measured at 100 s: the wheels at b
    wheels[0].header.stamp.nanosec = int(0.015e9)
    check_joint_commands(_commands([a, a, b, b], [still] * 4), measured=wheels)
    check_joint_commands(_commands([a, a, b], [moving, still, still]), measured=wheels)
    for steer, rates in (([a, a, [0.9] * 4], [still] * 3),          # not where they are
                         ([a, a, b], [moving] * 3)):                # a jump while moving
        with pytest.raises(AssertionError, match='jumped'):
            check_joint_commands(_commands(steer, rates), measured=wheels)
    with pytest.raises(AssertionError, match='jumped'):              # no wheels measured
        check_joint_commands(_commands([a, a, b], [still] * 3), measured=[])
    # a restart after a hold-up the controller logged: to the wheels, at any rates
    near = [0.75] * 4                                   # the wheels at b, 0.05 rad on
    check_joint_commands(_commands([a, a, near], [moving] * 3), measured=wheels,
                         restarts=[100.04])
    for steer, restarts in (([a, a, near], [99.5]),             # no restart logged near it
                            ([a, a, [0.85] * 4], [100.04])):    # not where the wheels are
        with pytest.raises(AssertionError, match='jumped'):
            check_joint_commands(_commands(steer, [moving] * 3), measured=wheels,
                                 restarts=restarts)


def test_the_fighting_check_leaves_out_only_the_periods_after_a_logged_restart():
    """Commands off one ICM count, but in the 0.15 s after a restart the controller logged."""
    rigid, off = [0.0] * 4, [0.0, 0.0, 0.0, 0.5]        # one wheel steered alone
    msgs = _commands([[0.0] * 4] * 3, [rigid, off, rigid], t0=100.0)
    for m, v in zip(msgs, ([0.0] * 4, [1.0] * 4, [0.0] * 4)):
        m.velocity = list(m.velocity[:4]) + v             # the drives roll straight ahead
    log = ('[INFO] [100.010000000] [mpc_controller]: restarted from the measured wheel '
           'state after a hold-up of 0.500 s\n')
    assert restart_times(log) == [100.01]
    assert commanded_fighting(msgs) > 1e-3
    assert commanded_fighting(msgs, log) < 1e-9
    assert commanded_fighting(msgs, log.replace('100.010', '99.800')) > 1e-3
