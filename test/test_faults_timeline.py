"""
The setpoint timeline (pipeline.timeline) against a model of a periodic timer.

The model is what rcl does: a timer due at grid point k * period fires at the first moment
the process runs after it (plus a latency below a period), and grid points that passed
meanwhile are skipped. Oracles: the periods the ticks stand for add up to the grid points
that elapsed; a stall is not counted in input ages; the catch-up is exactly that many
on-time periods; and with the core and the plant, a stall leaves no jump of the steer
targets against their rates, and the setpoints after it are the on-time ones (without
the catch-up the steering lags by the periods lost). Beyond the catch-up bound the node
publishes nothing until fresh joint states are in and restarts from them (``Resync``): with
the core and the plant, the first setpoint after such a hold-up goes on from where the
wheels are, and the wheels stop fighting within a few periods; the caught-up plan of the
inputs the node had lags them by tenths of a radian.
"""

import math

from cob_mpc_base.config import default_config
from cob_mpc_base.model.plant import Plant
from cob_mpc_base.pipeline.controller import BaseController
from cob_mpc_base.pipeline.timeline import (advance, MAX_CATCH_UP, RESTART, Resync, RUN, Tick,
                                            Timeline, WAIT)
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

P = 0.02


def timer_calls(n_grid, latency, stalls, period=P):
    """
    Return the call times of a timer over ``n_grid`` grid points, and their grid indices.

    latency(k) in [0, period): how late the call of grid point k comes when the process
    runs (also after a stall, when it runs again); stalls: (start, end) intervals in which
    the process does not run.
    """
    calls, k = [], 0
    while k < n_grid:
        t = k * period + latency(k)
        for a, b in stalls:
            if a <= t < b:
                t = b + latency(k + 1)
        # the grid points that passed before the call are skipped (rcl's next_call_time)
        k_now = int(math.floor(t / period + 1e-12))
        calls.append((t, k_now))
        k = k_now + 1
    return calls


@given(st.lists(st.floats(0.0, 0.95 * P), min_size=1, max_size=50),
       st.lists(st.tuples(st.floats(0.0, 3.0), st.floats(0.0, 0.25)), max_size=4))
@settings(max_examples=200, deadline=None)
def test_the_periods_add_up_to_the_grid_points_that_elapsed(lat, stalls):
    stalls = [(a, a + d) for a, d in stalls]
    calls = timer_calls(200, lambda k: lat[k % len(lat)], stalls)
    tl = Timeline(P, max_catch_up=10.0)
    k0, done = calls[0][1], 0
    tl.tick(calls[0][0])
    for (t, k), (t1, k1) in zip(calls, calls[1:]):
        tk = tl.tick(t1)
        done += tk.periods
        # never ahead of the grid; behind by at most one period, when the call after a
        # stall comes with less latency than the calls before it (from the call times
        # alone the grid is known to within the latency spread): the next call makes it up
        assert k1 - k0 - 1 <= done <= k1 - k0, (done, k1 - k0)
        assert tk.periods >= 1
        assert (tk.stall > 0) == tk.late
        if tk.late:
            assert tk.stall >= P * (tk.periods - 1) - 1e-9
    assert calls[-1][1] - k0 - 1 <= done


def test_on_time_ticks_with_jitter_stand_for_one_period():
    rng = np.random.default_rng(1)
    tl = Timeline(P)
    ticks = [tl.tick(k * P + rng.uniform(0.0, 0.9 * P)) for k in range(2000)]
    assert all(t.periods == 1 and t.stall == 0.0 and not t.late for t in ticks)


def test_a_long_stall_is_caught_up_to_the_bound_only():
    tl = Timeline(P)
    tl.tick(0.0)
    tk = tl.tick(1.0 + 0.001)                       # 50 grid points later
    bound = int(round(MAX_CATCH_UP / P))
    assert (tk.periods, tk.dropped) == (bound, 50 - bound)
    assert tl.tick(1.02 + 0.001).periods == 1       # the grid is the clock's again
    assert math.isclose(tk.stall, 0.981, abs_tol=1e-9)


def test_clock_jumps_and_early_calls_restart_the_grid():
    tl = Timeline(P)
    tl.tick(10.0)
    assert tl.tick(5.0) == Tick()                   # back in time: a new grid
    assert tl.tick(5.02) == Tick()
    assert tl.tick(5.035) == Tick()                 # early: anchored there
    assert tl.tick(5.055).periods == 1
    assert tl.tick(5.095).periods == 2              # one grid point skipped
    assert tl.tick(math.nan) == Tick()
    with pytest.raises(ValueError):
        Timeline(0.0)


def test_input_age_leaves_the_stall_out():
    tk = Tick(periods=7, stall=0.13)
    assert math.isclose(tk.input_age(0.16), 0.03)
    assert tk.input_age(0.05) == 0.0                # taken during the stall: not negative
    assert Tick().input_age(-0.01) == -0.01         # on time: unchanged
    assert tk.input_age(math.inf) == math.inf


@pytest.mark.parametrize('controller', ['pf', 'mpc_route'])
def test_catch_up_is_that_many_on_time_periods(controller):
    cfg = default_config().replace(controller=controller)
    a, b = BaseController(cfg), BaseController(cfg)
    for k in range(60):
        twist = (0.3 * math.cos(0.02 * k), 0.3 * math.sin(0.02 * k), 0.1)
        a.update(twist)
        b.update(twist)
    twist = (0.1, 0.25, -0.3)
    out = advance(a, twist, True, 7)
    for _ in range(7):
        ref = b.update(twist)
    for x, y in zip((out.command.steer, out.command.steer_rate, out.command.drive_rate),
                    (ref.command.steer, ref.command.steer_rate, ref.command.drive_rate)):
        assert np.array_equal(x, y)


def run(stalls, catch_up=True, controller='pf'):
    """
    Run the core on a 50 Hz timer whose process stalls (``advance`` as the node calls it).

    Command: forward, then from 1.0 s a new direction that takes the wheels a while to
    steer to. Returns {grid index: (call time, WheelCommand published)}.
    """
    cfg = default_config().replace(controller=controller)
    ctrl = BaseController(cfg)
    tl = Timeline(cfg.period)
    pub = {}
    for t, k in timer_calls(100, lambda k: 0.001, stalls, cfg.period):
        twist = (0.25, 0.0, 0.0) if t < 1.0 else (0.05, 0.25, 0.3)
        out = advance(ctrl, twist, True, tl.tick(t).periods if catch_up else 1)
        pub[k] = (t, out.command)
    return pub


@pytest.mark.parametrize('controller', ['pf', 'mpc_route'])
def test_after_a_stall_the_setpoint_is_the_on_time_one(controller):
    ref = run([], controller=controller)
    got = run([(1.1, 1.25)], controller=controller)
    plain = run([(1.1, 1.25)], catch_up=False, controller=controller)
    after = min(k for k in got if got[k][0] > 1.25)
    before = max(k for k in got if got[k][0] < 1.1)
    assert after - before == 8
    rate = np.abs(ref[before][1].steer_rate).max()
    assert rate > 0.5                            # the wheels were steering
    # the setpoint published after the stall is the one the node publishes at that grid
    # point when nothing stalls: the timeline kept to the clock
    for k in range(after, 100):
        assert np.array_equal(got[k][1].steer, ref[k][1].steer)
        assert np.array_equal(got[k][1].drive_rate, ref[k][1].drive_rate)
    # without the catch-up the steering lags by the periods lost (the jump against the
    # driver, which carried the last setpoint on)
    lag = np.abs(plain[after][1].steer - ref[after][1].steer).max()
    assert lag > 0.3 * rate * 7 * P, lag
    # and the pair across the stall moves as its rates say (within a period's worth: the
    # stamp is the send time, the setpoint stands for its grid point)
    (t0, c0), (t1, c1) = got[before], got[after]
    jump = np.abs(c1.steer - c0.steer - 0.5 * (c0.steer_rate + c1.steer_rate) * (t1 - t0))
    assert jump.max() < rate * P + 1e-3, jump


def test_resync_waits_for_fresh_joint_states_then_restarts_once():
    rs = Resync()
    assert not rs.held_up(Tick(periods=7, stall=0.13))      # caught up: nothing to do
    assert rs.step(False, True) == RUN
    assert rs.held_up(Tick(periods=15, stall=0.45, dropped=8))
    assert rs.stall == 0.45
    assert rs.step(False, True) == WAIT         # no joint_states taken since: send nothing
    assert rs.step(False, True) == WAIT
    assert rs.step(True, True) == RESTART
    assert rs.step(True, True) == RUN           # once
    assert rs.held_up(Tick(periods=15, stall=0.6, dropped=15))
    assert rs.step(False, False) == RUN         # the feedback lost: its handling takes over
    assert rs.step(True, True) == RUN


def held_up_run(hold, resync, controller='mpc_route'):
    """
    Run the core at 50 Hz and the plant at 100 Hz as the node and mock_plant do.

    The controller is held up over ``hold`` (no setpoints; the plant carries the last one
    on) while the command turns its direction of travel and rotates (the wheels steer at
    different rates). On the tick after it, the node of old caught up the periods it may
    with the command it had; with ``resync`` it publishes nothing and restarts from the
    plant's state on the next tick. Returns the setpoints [(t, command, plant state when
    taken)] and the plant's residual [(t, residual)].
    """
    cfg = default_config().replace(controller=controller)
    ctrl = BaseController(cfg)
    plant = Plant(cfg.geometry, cfg.limits, dt=cfg.period / 2)
    tl, rs = Timeline(cfg.period), Resync()
    sent, fight, twist = [], [], None
    for k in range(125):
        t = k * cfg.period
        if not hold[0] <= t < hold[1]:
            if t < hold[0] or t >= hold[1] + cfg.period:
                a = 0.8 * t                         # the command the node has taken
                twist = (0.25 * math.cos(a), 0.25 * math.sin(a), 0.4)
            tick = tl.tick(t + 0.001)
            st = plant.state()
            if not (resync and rs.held_up(tick)):
                if resync and rs.step(True, True) == RESTART:
                    ctrl.reset(st.steer, st.steer_rate, st.drive_rate)
                out = advance(ctrl, twist, True, tick.periods)
                c = out.command
                plant.command(c.steer, c.steer_rate, c.drive_rate)
                sent.append((t, c, st))
        for _ in range(2):
            plant.advance()
            fight.append((plant.t, plant.residual))
    return sent, fight


def test_past_the_catch_up_bound_the_controller_goes_on_from_the_wheels():
    cfg = default_config()
    lim, period = cfg.limits, cfg.period
    hold = (1.0, 1.5)
    got = {}
    for resync in (False, True):
        sent, fight = held_up_run(hold, resync)
        t_first, first, wheels = next(s for s in sent if s[0] >= hold[1])
        before = [s for s in sent if s[0] < hold[0]][-1][1]
        assert np.abs(before.steer_rate).max() > 0.5         # the wheels were steering
        # how far the first target is from the wheels gone on one period at their rates
        off = np.abs(first.steer - wheels.steer - period * wheels.steer_rate).max()
        settled = max(r for t, r in fight if t_first + 0.15 <= t <= t_first + 1.0)
        got[resync] = off, settled, t_first, first, wheels
    off, settled, t_first, first, wheels = got[True]
    assert t_first == pytest.approx(hold[1] + period)     # nothing on the held-up tick
    # from the wheels: within what one period's acceleration changes, and within the
    # limits taken from the measured rates (the last setpoints of the restart)
    assert off <= lim.steer_acc * period ** 2 + 1e-9, off
    assert np.abs(first.steer_rate - wheels.steer_rate).max() <= lim.steer_acc * period * 1.01
    assert np.abs(first.drive_rate - wheels.drive_rate).max() <= lim.drive_acc * period * 1.01
    assert settled < 2e-3, f'the wheels still fight at {settled * 1e3:.1f} mm/s'
    # the node of old: its plan of the command it had lags the wheels, and pulling them
    # back makes them fight for longer
    assert got[False][0] > 3 * off and got[False][0] > 0.1, (got[False][0], off)
    assert got[False][1] > 3 * settled, (got[False][1], settled)
