"""The command gate: command and feedback timeouts, e-stop, exit braking (no ROS)."""

import math

from cob_mpc_base.pipeline.gate import (BRAKE, brake_step, CommandGate, FINAL, GateSettings,
                                        HOLD, HUGE_TWIST, RUN, scale_twist, WAIT)
import numpy as np
import pytest

S = GateSettings(cmd_vel_timeout=0.2, joint_state_timeout=0.1, period=0.02, steer_acc=120.0,
                 drive_acc=25.0, exit_timeout=2.0)


def running_gate(t=0.0):
    g = CommandGate(S)
    g.feedback(t)
    d = g.step(t, at_rest=True)
    assert d.action == RUN and d.reset and d.feedback_ok      # first feedback: restart
    return g


def test_nothing_before_the_first_feedback():
    g = CommandGate(S)
    g.command((0.1, 0.0, 0.0), 0.0)
    assert g.step(0.0, True).action == WAIT
    assert g.step(5.0, True).action == WAIT


def test_command_timeout_and_nonfinite_commands():
    g = running_gate()
    assert g.command((0.2, 0.0, 0.1), 1.0)
    for t in (1.0, 1.1, 1.2):
        g.feedback(t)
        d = g.step(t, False)
        assert d.action == RUN and d.twist == (0.2, 0.0, 0.1) and not d.reset
    assert not g.command((math.nan, 0.0, 0.0), 1.21)          # refused, the old one ages
    assert not g.command((0.0, math.inf, 0.0), 1.21)
    g.feedback(1.21)
    d = g.step(1.21, False)
    assert d.twist is None and d.feedback_ok                  # 0.21 s > cmd_vel_timeout
    assert any('timed out' in text for _, text in d.events)
    g.feedback(1.22)
    assert not g.step(1.22, False).events                     # said once
    g.command((0.0, 0.0, 0.3), 1.3)
    g.feedback(1.3)
    assert g.step(1.3, False).twist == (0.0, 0.0, 0.3)


def test_huge_twist_scaled_keeping_direction():
    v = scale_twist((3e300, -1.5e300, 0.0))
    assert v == pytest.approx((HUGE_TWIST, -0.5 * HUGE_TWIST, 0.0))
    assert scale_twist((0.1, 0.2, 0.3)) == (0.1, 0.2, 0.3)
    assert scale_twist((0.1, math.nan, 0.3)) is None


def test_feedback_loss_stops_and_restart_only_at_rest():
    g = running_gate()
    g.command((0.2, 0.0, 0.0), 0.5)
    g.feedback(0.5)
    assert g.step(0.5, False).feedback_ok
    d = g.step(0.61, False)                                   # 0.11 s without feedback
    assert d.action == RUN and not d.feedback_ok and d.twist == (0.2, 0.0, 0.0)
    assert any('joint_states lost' in text for _, text in d.events)
    g.command((0.2, 0.0, 0.0), 0.7)
    g.feedback(0.7)
    d = g.step(0.7, at_rest=False)                            # back, but still moving
    assert d.feedback_ok and not d.reset
    assert any('back' in text for _, text in d.events)
    g.feedback(0.72)
    assert not g.step(0.72, at_rest=True).reset               # the chance has passed
    g.step(0.9, True)                                         # lost again
    g.feedback(0.95)
    assert g.step(0.95, at_rest=True).reset                   # back at rest: restart


def test_feedback_from_the_future_within_one_period_is_fresh():
    g = running_gate()
    g.feedback(1.015)
    assert g.step(1.0, False).feedback_ok
    g.feedback(1.05)
    assert not g.step(1.0, False).feedback_ok


def test_estop_holds_whatever_the_command_and_restarts_after_release():
    g = running_gate()
    g.command((0.3, 0.0, 0.0), 1.0)
    g.feedback(1.0)
    assert g.step(1.0, False).action == RUN
    events = g.set_estop(True, 1.01)
    assert events and events[0][0] == 'warning'
    assert g.set_estop(True, 1.02) == []                      # repeated: nothing new
    for k in range(5):
        t = 1.02 + 0.02 * k
        g.command((0.1, -0.2, 0.5), t)
        g.feedback(t)
        assert g.step(t, False).action == HOLD
    g.set_estop(False, 1.2)
    g.step(1.3, False)                                        # feedback stale at release
    d = g.step(1.3, False)
    assert d.action == HOLD and not d.feedback_ok             # cannot restart blind
    g.command((0.1, -0.2, 0.5), 1.4)
    g.feedback(1.4)
    d = g.step(1.4, at_rest=False)                            # the old state is not at rest
    assert d.action == RUN and d.reset and d.twist == (0.1, -0.2, 0.5)
    g.feedback(1.42)
    assert not g.step(1.42, False).reset


def test_exit_brakes_all_rates_by_one_factor_within_the_limits():
    g = running_gate()
    sr0 = np.array([1.2, -0.6, 0.3, 0.0])
    dr0 = np.array([12.0, 11.0, -9.0, 10.5])
    g.request_exit(2.0)
    assert g.exiting
    t, rates = 2.0, [np.r_[sr0, dr0]]
    while True:
        g.feedback(t)
        d = g.step(t, False, sr0, dr0)
        if d.action == FINAL:
            break
        assert d.action == BRAKE
        r = np.r_[d.steer_rate, d.drive_rate]
        k = np.flatnonzero(np.abs(dr0) > 0)[0]
        assert np.allclose(r, r[4 + k] / dr0[k] * np.r_[sr0, dr0])   # one factor
        rates.append(r)
        t += S.period
    rates.append(np.zeros(8))                                 # the final hold
    acc = np.abs(np.diff(rates, axis=0)) / S.period
    assert acc[:, 4:].max() <= S.drive_acc * (1 + 1e-9)
    assert acc[:, :4].max() <= S.steer_acc * (1 + 1e-9)
    # closed form: 12 rad/s at 0.98 x 25 rad/s^2 -> 0.49 s
    assert t - 2.0 == pytest.approx(12.0 / (0.98 * 25.0), abs=S.period)


def test_exit_at_once_on_a_second_request_at_rest_or_during_an_estop():
    for setup in ('second', 'rest', 'estop', 'timeout', 'no_feedback'):
        g = CommandGate(S) if setup == 'no_feedback' else running_gate()
        sr, dr = np.full(4, 1.0), np.full(4, 10.0)
        if setup == 'rest':
            sr, dr = np.zeros(4), np.zeros(4)
        if setup == 'estop':
            g.set_estop(True, 0.5)
        g.request_exit(1.0)
        if setup == 'second':
            g.feedback(1.0)
            assert g.step(1.0, False, sr, dr).action == BRAKE
            g.request_exit(1.02, immediate=True)
        t = 3.1 if setup == 'timeout' else 1.02
        if setup != 'no_feedback':
            g.feedback(t)
        assert g.step(t, False, sr, dr).action == FINAL, setup


def test_brake_step_closed_form():
    assert brake_step(S, np.zeros(4), np.zeros(4)) == 1.0
    assert brake_step(S, np.array([0.0, 2.0]), np.array([5.0, -10.0])) == pytest.approx(
        min(0.98 * 120 * 0.02 / 2.0, 0.98 * 25 * 0.02 / 10.0))


def test_grace_does_not_count_a_stall_in_the_input_ages():
    """A tick 0.25 s late judges both ages without the stall; the next one judges them fully."""
    g = running_gate()
    g.command((0.2, 0.0, 0.0), 1.0)
    g.feedback(1.0)
    assert g.step(1.0, False).twist == (0.2, 0.0, 0.0)
    # the node stalled 0.25 s: without grace both inputs are out of date ...
    assert not g.feedback_ok(1.27)
    assert not g.feedback_ok(1.27, grace=0.15)               # (0.27 - 0.15 > 0.1)
    assert g.feedback_ok(1.27, grace=0.25)                   # 0.02 s old as judged
    d = g.step(1.27, False, grace=0.25)
    assert d.action == RUN and d.feedback_ok and d.twist == (0.2, 0.0, 0.0)
    assert not d.events and not d.reset                      # no loss, no timeout said
    # ... and the next tick, without a stall, judges the real ages: nothing came meanwhile
    d = g.step(1.29, False)
    assert not d.feedback_ok and d.twist is None
    assert any('lost' in text for _, text in d.events)
    # grace only shortens an age down to 0, never into the future's tolerance beyond it
    assert g.feedback_ok(1.0 + 0.3, grace=10.0)
    assert not g.step(1.31, False, grace=math.nan).feedback_ok    # a bad grace: none


def test_grace_keeps_the_estop_and_exit_paths():
    g = running_gate()
    g.command((0.2, 0.0, 0.0), 1.0)
    g.feedback(1.0)
    g.set_estop(True, 1.0)
    d = g.step(1.25, True, grace=0.25)
    assert d.action == HOLD and d.feedback_ok
    g.set_estop(False, 1.26)
    g.feedback(1.3)
    g.command((0.2, 0.0, 0.0), 1.3)
    d = g.step(1.55, True, grace=0.25)
    assert d.action == RUN and d.reset and d.twist == (0.2, 0.0, 0.0)
    g.request_exit(1.6)
    d = g.step(1.6, False, np.full(4, 1.0), np.full(4, 2.0), grace=0.3)
    assert d.action == BRAKE
    # the exit timeout is the node's own clock: grace does not stretch it
    assert g.step(1.6 + S.exit_timeout, False, grace=1.0).action == FINAL


def test_stamped_commands_out_of_order_or_duplicate_are_refused():
    g = running_gate()
    assert g.in_order(10.0, 1.0)
    g.command((0.2, 0.0, 0.0), 1.0, stamp=10.0)
    assert not g.in_order(10.0, 1.01)                        # a duplicate
    assert not g.in_order(9.5, 1.01)                         # from the past
    assert g.in_order(10.02, 1.02)
    assert g.in_order(0.0, 1.02)                             # unstamped: taken
    assert not g.command((math.nan, 0.0, 0.0), 1.02, stamp=11.0)
    assert not g.in_order(10.0, 1.03)                        # a refused one sets no stamp
    assert g.cmd_stamp == 10.0
    # once the command has timed out, a source restarted with an older clock is taken again
    assert g.in_order(5.0, 1.0 + S.cmd_vel_timeout + 0.01)
