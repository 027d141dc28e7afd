"""
mpc_controller and its feedback: start-up alignment, missing, stale and malformed joint_states.

Stale and malformed feedback is produced by the test itself: the plant publishes on
``plant_joint_states`` and the test relays (or drops, or corrupts) each message to the
controller's ``joint_states``.
"""

import math

from cob_mpc_base.config import default_config
from cob_mpc_base.model.kinematics import forward, icm_from_steer
from cob_mpc_base.model.plant import Plant
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from ros_helpers import (check_joint_commands, DRIVE, joint_arrays, JOINTS, odom_arrays, pause,
                         RosTest, stamp_s, STEER, TEST_CONTROLLER, twist, wait_until)
from sensor_msgs.msg import JointState

GEOMETRY, LIMITS = default_config().geometry, default_config().limits


@pytest.fixture
def ros(tmp_path):
    with RosTest(tmp_path) as r:
        yield r


def drive_max(rec, t0, t1):
    """Largest |drive rate| commanded per joint_command received in [t0, t1]."""
    _, _, vel = joint_arrays(rec.msgs(t0, t1))
    return np.abs(vel[:, 4:]).max(axis=1)


@pytest.mark.timeout(40)
def test_startup_aligns_wheels_before_any_drive_motion(ros):
    start = [0.6, -0.4, 0.9, 1.5]         # best-fit ICM 1 rad off, away from singular points
    assert icm_from_steer(GEOMETRY, np.array(start))[2] > 0.3      # not on one ICM
    relay = Relay(ros)                    # feedback held back until every recording runs
    relay.mode = 'drop'
    js = ros.record('plant_joint_states', JointState)
    gt, jc = ros.record('ground_truth/odom', Odometry), ros.record('joint_command', JointState)
    ros.plant(initial_steer=start, remaps=['joint_states:=plant_joint_states'])
    ros.wait_flowing(js, gt)
    pub = ros.publisher('cmd_vel', Twist)
    # the feedback comes through this test's own relay, and the command from its publisher:
    # 0.6 s for either to age out (a loaded machine holds the test process up now and then;
    # a stop for that is not what this test is about)
    ros.controller(controller=TEST_CONTROLLER, cmd_vel_timeout=0.6, joint_state_timeout=0.6)
    ros.wait_for_subscriber(pub)
    ros.wait_for_subscriber(relay.pub)
    wait_until(lambda: ros.others('joint_command', 'pub'), 15.0, 'the joint_command publisher')
    relay.mode = 'pass'
    cmd = (0.2, 0.0, 0.0)
    t_end = ros.stream(pub, twist(*cmd), 5.0)    # commanded from the start
    check_joint_commands(jc.msgs())
    t_js = js.times()
    _, pos, _ = joint_arrays(js.msgs())
    steer = pos[:, :4]
    misaligned = np.array([icm_from_steer(GEOMETRY, s)[2] for s in steer])
    aligned = np.flatnonzero(misaligned < 0.05)
    assert len(aligned) and aligned[0] > 0, 'never aligned'
    t_aligned = t_js[aligned[0]]
    assert np.abs(steer[aligned[0]] - steer[0]).max() > 0.3       # the wheels turned
    # The plant's own motion, in simulated time: the commands received, one per period,
    # through the plant model (a stalled process makes the real plant carry a setpoint on,
    # get two at once or publish late: that is the machine, not the node). Until the
    # modelled wheels are aligned the wheels are commanded to turn on the spot: drive =
    # f * steer rate (coupling compensated), no rolling; the plant follows with its lag and
    # the base stays; then and later its wheels do not fight (its own lag adds a little)

    def rolling(sr, dr):
        return GEOMETRY.radius * (dr - GEOMETRY.f * sr)
    _, cmd_pos, cmd_rates = joint_arrays(jc.msgs())
    sim = Plant(GEOMETRY, LIMITS, dt=0.01, delay=0.01, steer=start)
    roll, tw_sim, fight, n_align = [], [], [], None
    for k, (p, v) in enumerate(zip(cmd_pos, cmd_rates)):
        if n_align is None and icm_from_steer(GEOMETRY, sim.steer)[2] < 0.05:
            n_align = k                   # commands sent before the modelled wheels aligned
        sim.command(p[:4], v[:4], v[4:])
        for _ in range(2):
            st = sim.step()
            fight.append(st.residual)
            if n_align is None:
                roll.append(np.abs(rolling(st.steer_rate, st.drive_rate)).max())
                tw_sim.append(np.abs(st.twist[:2]).max())
    assert n_align is not None and n_align > 10, n_align
    assert np.abs(rolling(cmd_rates[:n_align, :4], cmd_rates[:n_align, 4:])).max() < 1e-9
    assert max(roll) < 0.04                        # m/s: the plant lags the steer commands
    assert max(tw_sim) < 0.02
    assert max(fight) < 0.02, 'wheels fought each other'                    # m/s
    # the real base did not move before the first command that rolls (by their stamps:
    # receive times of two topics at a client the machine holds up do not compare)
    rolls = np.abs(rolling(cmd_rates[:, :4], cmd_rates[:, 4:])).max(axis=1) > 1e-9
    s_roll = stamp_s(jc.msgs()[int(np.argmax(rolls))])
    _, pose = odom_arrays([m for m in gt.msgs() if stamp_s(m) < s_roll])[:2]
    assert np.hypot(*(pose[-1, :2] - pose[0, :2])) < 0.005
    # no wheel is commanded against another, then or later (rigid-body fit of the commands)
    cmd_residual = [forward(GEOMETRY, p[:4], v[:4], v[4:])[1] for p, v in
                    zip(cmd_pos, cmd_rates)]
    assert max(cmd_residual) < 1e-6, 'commands fight each other'
    _, _, tw = odom_arrays(gt.sent(t_end - 0.5, t_end))
    assert np.abs(tw.mean(axis=0) - cmd).max() < 0.02
    assert t_aligned < t_end - 2.0


@pytest.mark.timeout(40)
def test_no_joint_command_before_the_first_joint_states(ros):
    jc = ros.record('joint_command', JointState)
    diag = ros.record('/diagnostics', DiagnosticArray)
    ctrl = ros.controller(controller=TEST_CONTROLLER)
    wait_until(lambda: ros.others('joint_states', 'sub'), 15.0, 'the controller to subscribe')
    ros.wait_for_messages(diag, 2, what='diagnostics')
    assert len(jc) == 0, 'joint_command published without any feedback'
    st = diag[-1][1].status[0]
    assert st.level == DiagnosticStatus.ERROR and 'no valid joint_states' in st.message
    assert 'waiting for the first valid joint_states' in ctrl.output()
    start = [0.4, 0.4, 0.4, 0.4]                  # aligned (pure translation at 0.4 rad)
    ros.plant(initial_steer=start)
    ros.wait_for_messages(jc, 5, what='joint_command')
    _, steer, rates = check_joint_commands(jc.msgs())
    assert np.abs(steer - start).max() < 1e-6, 'steering not held where the wheels are'
    assert np.abs(rates).max() < 1e-9


class Relay:
    """Forward the plant's joint_states to the controller, optionally dropped or corrupted."""

    EXTRA = ['torso_joint', 'head_joint']

    def __init__(self, ros):
        self.mode, self.k = 'pass', 0
        self.pub = ros.publisher('joint_states', JointState)
        ros.node.create_subscription(JointState, 'plant_joint_states', self.on_msg, 1000)

    def malformed(self, m):
        """One of several kinds of broken message, derived from a good one."""
        self.k += 1
        bad = JointState(header=m.header, name=list(m.name), position=list(m.position),
                         velocity=list(m.velocity))
        kind = self.k % 7
        if kind == 0:
            bad.position = bad.position[:3]                       # wrong length
        elif kind == 1:
            bad.name = [f'j{i}' for i in range(8)]                # unknown names
        elif kind == 2:
            bad.position[0] = math.nan
        elif kind == 3:
            bad.velocity[5] = math.inf
        elif kind == 4:
            bad.name, bad.position, bad.velocity = [], [], []     # empty
        elif kind == 5:
            bad.name[1] = bad.name[0]                             # duplicate, one missing
        else:
            bad.velocity = list(m.velocity) + [0.0] * 4              # too long
        return bad

    def on_msg(self, m):
        if self.mode == 'pass':
            self.pub.publish(m)
        elif self.mode == 'extra':                 # more joints, other order
            order = list(reversed(range(8)))
            self.pub.publish(JointState(
                header=m.header, name=self.EXTRA + [m.name[i] for i in order],
                position=[0.1, 0.2] + [m.position[i] for i in order],
                velocity=[math.nan, 0.0] + [m.velocity[i] for i in order]))
        elif self.mode == 'malformed':
            self.pub.publish(self.malformed(m))
        elif self.mode == 'mixed':                 # a bad publisher beside the good one
            self.pub.publish(m)
            self.pub.publish(self.malformed(m))


@pytest.mark.timeout(60)
def test_stale_and_malformed_joint_states_stop_the_base_and_it_recovers(ros):
    assert tuple(STEER) + tuple(DRIVE) == JOINTS
    relay = Relay(ros)
    jc = ros.record('joint_command', JointState)
    ros.plant(remaps=['joint_states:=plant_joint_states'])
    ctrl = ros.controller(controller=TEST_CONTROLLER)
    pub = ros.publisher('cmd_vel', Twist)
    ros.wait_for_subscriber(pub)
    ros.wait_for_subscriber(relay.pub)
    ros.wait_for_messages(jc, 5, what='joint_command')
    cmd = twist(0.2, 0.0, 0.2)
    phases = []
    # a recovery restarts the controller from the measured angles: it may re-align the
    # wheels first (up to ~0.5 s at rest) before rho ramps up (~0.5 s): 2.5 s to get there
    for mode, duration in (('pass', 2.5), ('drop', 1.5), ('extra', 2.5), ('mixed', 1.5),
                           ('malformed', 1.5), ('pass', 2.5)):
        relay.mode = mode
        t0 = phases[-1][2] if phases else None
        t1 = ros.stream(pub, cmd, duration)
        phases.append((mode, t0, t1))
    pause(0.1)
    check_joint_commands(jc.msgs())
    (_, _, a1), (_, b0, b1), (_, c0, c1), (_, d0, d1), (_, e0, e1), (_, f0, f1) = phases
    cruise = drive_max(jc, a1 - 0.3, a1).min()
    assert cruise > 1.0
    # lost feedback: stopped, steering held, and said so
    assert drive_max(jc, b1 - 0.3, b1).max() < 0.05
    _, steer_b, _ = joint_arrays(jc.msgs(b0 - 0.1, b1))
    assert np.abs(steer_b[-1, :4] - steer_b[0, :4]).max() < 0.05
    assert 'joint_states lost' in ctrl.output()
    # back (with extra joints in another order): moving again
    assert drive_max(jc, c1 - 0.3, c1).min() > 0.9 * cruise
    # malformed messages beside good ones are dropped one by one: no hiccup at all
    assert drive_max(jc, d0 + 0.1, d1).min() > 0.9 * cruise
    # only malformed ones: feedback lost, stopped
    assert drive_max(jc, e1 - 0.3, e1).max() < 0.05
    assert 'dropping malformed joint_states' in ctrl.output()
    # good feedback again: moving again
    assert drive_max(jc, f1 - 0.3, f1).min() > 0.9 * cruise
