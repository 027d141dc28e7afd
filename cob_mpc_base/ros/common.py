"""
Helpers shared by the nodes: parameters, joint states, odometry messages, the entry point.

Parameters are declared from ``ParamSpec`` tables (the core's ``params.PARAMS`` and each
node's own table) with their description, range and read-only flag, so ``ros2 param
describe`` shows what the table says. Joint states are read by joint name (a message may
carry other joints too) and validated; anything malformed raises ``JointStateError`` with
the reason, so a node can drop that one message and say why.
"""

import math
import os
import sys
import time
import traceback
from typing import Callable, Dict, Iterable, List, Optional, Sequence, Tuple

from nav_msgs.msg import Odometry
import numpy as np
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rcl_interfaces.msg import ParameterType
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.logging import get_logger
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState

from .lean_spin import LeanSpinner
from .signals import hand_signals_to_rclpy, signal_count, signal_received
from ..config import coerce, ParamError, ParamSpec
from ..interface.conventions import quaternion_from_yaw

_TYPES = {'bool': ParameterType.PARAMETER_BOOL, 'int': ParameterType.PARAMETER_INTEGER,
          'float': ParameterType.PARAMETER_DOUBLE, 'str': ParameterType.PARAMETER_STRING,
          'str_list': ParameterType.PARAMETER_STRING_ARRAY,
          'float_list': ParameterType.PARAMETER_DOUBLE_ARRAY}
UNOBSERVED_VARIANCE = 1e6        # covariance of z, roll and pitch: a planar base does not know


class StartupError(RuntimeError):
    """The node cannot start (bad parameter file or value); the message says why."""


# ====================================================================== parameters
def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """Build the ROS descriptor of a table entry: description, type, range, read-only."""
    d = ParameterDescriptor(name=spec.name, type=_TYPES[spec.kind], description=spec.description,
                            read_only=spec.read_only)
    notes = []
    if spec.lo is not None and spec.hi is not None:
        if spec.kind == 'int':
            d.integer_range = [IntegerRange(from_value=int(spec.lo), to_value=int(spec.hi),
                                            step=1)]
        elif spec.kind == 'float':
            d.floating_point_range = [FloatingPointRange(from_value=float(spec.lo),
                                                         to_value=float(spec.hi), step=0.0)]
        left = '(' if spec.lo_open else '['
        notes.append(f'{"each value " if spec.kind == "float_list" else ""}'
                     f'in {left}{spec.lo:g}, {spec.hi:g}]')
    if spec.choices:
        notes.append('one of ' + ', '.join(spec.choices))
    if spec.kind == 'float_list' and spec.lo is None:
        notes.append('finite numbers')
    d.additional_constraints = '; '.join(notes)
    return d


def declare(node, specs: Iterable[ParamSpec]) -> Dict[str, object]:
    """
    Declare every entry (overrides from the command line or a file apply) and read them.

    A value that breaks its descriptor (type or range) raises ``StartupError`` naming it.
    """
    for spec in specs:
        try:
            node.declare_parameter(spec.name, spec.default, descriptor(spec))
        except ParameterException as e:     # wrong type, out of range
            raise StartupError(f'parameter {spec.name!r}: {e}') from None
    return values(node, specs)


def values(node, specs: Iterable[ParamSpec]) -> Dict[str, object]:
    """Read the current values of the entries as plain Python objects: lists, not arrays."""
    out = {}
    for spec in specs:
        v = node.get_parameter(spec.name).value
        out[spec.name] = list(v) if spec.kind.endswith('_list') else v
    return out


def check_changes(params, specs: Dict[str, ParamSpec]) -> Dict[str, object]:
    """
    Coerce the changed values that belong to ``specs``; ParamError names a bad one.

    Parameters that belong to something else (use_sim_time, QoS overrides) are skipped:
    rejecting them would break the parts of rclpy that own them.
    """
    out = {}
    for p in params:
        spec = specs.get(p.name)
        if spec is not None:
            out[p.name] = coerce(spec, list(p.value) if spec.kind.endswith('_list')
                                 else p.value)
    return out


def non_empty(key: str, value: str) -> str:
    """Return a frame id or similar string; ParamError if it is empty."""
    if not value.strip():
        raise ParamError(key, 'must not be empty', value)
    return value


# ====================================================================== joint states
class JointStateError(ValueError):
    """A JointState message that cannot be used; the message says what is wrong with it."""


def read_joint_state(msg: JointState, joints: Sequence[str],
                     position_optional: bool = False) -> Tuple[np.ndarray, np.ndarray]:
    """
    Read (position, velocity) of ``joints`` (in that order) from a JointState, by name.

    The message may hold further joints (they are ignored) but every wanted joint once, and
    ``position`` and ``velocity`` one entry per name (``position`` may be empty when
    ``position_optional``: NaN is returned then). Values are not checked for finiteness:
    what is acceptable there differs between a measurement and a command.
    """
    names = list(msg.name)
    n = len(names)
    if n == 0:
        raise JointStateError('no joint names')
    if len(msg.velocity) != n:
        raise JointStateError(f'{len(msg.velocity)} velocities for {n} joint names')
    if len(msg.position) != n and not (position_optional and len(msg.position) == 0):
        raise JointStateError(f'{len(msg.position)} positions for {n} joint names')
    index = {name: i for i, name in enumerate(names)}
    if len(index) != n:
        raise JointStateError('duplicate joint names')
    missing = [j for j in joints if j not in index]
    if missing:
        raise JointStateError('missing joints ' + ', '.join(missing))
    sel = [index[j] for j in joints]
    vel = np.asarray(msg.velocity, dtype=float)[sel]
    if len(msg.position):
        pos = np.asarray(msg.position, dtype=float)[sel]
    else:
        pos = np.full(len(joints), np.nan)
    return pos, vel


STEER_RANGE_MARGIN = 2.0 * math.pi   # [rad] beyond the steer range a measurement is absurd


def check_steer_range(steer: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                      margin: float = STEER_RANGE_MARGIN) -> None:
    """
    Raise JointStateError if a measured steer angle lies outside its joint range.

    A little beyond the range (``margin``) is a measurement (an encoder may overshoot a
    soft limit); further is a broken or foreign message, whatever else it holds.
    """
    bad = ~((steer >= lower - margin) & (steer <= upper + margin))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise JointStateError(f'steer angle {float(steer[i]):.6g} rad of wheel {i} outside '
                              f'its joint range [{float(lower[i]):.6g}, {float(upper[i]):.6g}]')


def joint_state_msg(stamp, names: Sequence[str], position: Sequence[float],
                    velocity: Sequence[float], frame_id: str = '') -> JointState:
    """Build a JointState with positions and velocities (effort empty)."""
    m = JointState()
    m.header.stamp = stamp
    m.header.frame_id = frame_id
    m.name = list(names)
    m.position = [float(x) for x in position]
    m.velocity = [float(x) for x in velocity]
    return m


# ====================================================================== odometry
def planar_covariance(var_x: float, var_y: float, var_yaw: float) -> List[float]:
    """Build a row-major 6x6 covariance for (x, y, z, roll, pitch, yaw) of a planar estimate."""
    cov = [0.0] * 36
    for i, v in enumerate((var_x, var_y, UNOBSERVED_VARIANCE, UNOBSERVED_VARIANCE,
                           UNOBSERVED_VARIANCE, var_yaw)):
        cov[7 * i] = float(v)
    return cov


def diagonal_covariance(diagonal: Sequence[float]) -> List[float]:
    """Build a row-major 6x6 covariance from its diagonal (6 variances)."""
    cov = [0.0] * 36
    for i, v in enumerate(diagonal):
        cov[7 * i] = float(v)
    return cov


def odometry_msg(stamp, frame_id: str, child_frame_id: str, pose: Sequence[float],
                 twist: Sequence[float], pose_cov: Optional[List[float]] = None,
                 twist_cov: Optional[List[float]] = None) -> Odometry:
    """Build a nav_msgs/Odometry of a planar pose (x, y, yaw) and body twist (vx, vy, w)."""
    return fill_odometry_msg(Odometry(), stamp, frame_id, child_frame_id, pose, twist,
                             pose_cov, twist_cov)


def fill_odometry_msg(m: Odometry, stamp, frame_id: str, child_frame_id: str,
                      pose: Sequence[float], twist: Sequence[float],
                      pose_cov: Optional[List[float]] = None,
                      twist_cov: Optional[List[float]] = None) -> Odometry:
    """
    Set every field ``odometry_msg`` sets in an existing message; return it.

    A node that publishes every period reuses one message (building one costs more than
    publishing it); a covariance left None keeps what the message holds.
    """
    m.header.stamp = stamp
    m.header.frame_id = frame_id
    m.child_frame_id = child_frame_id
    p, o = m.pose.pose.position, m.pose.pose.orientation
    p.x, p.y = float(pose[0]), float(pose[1])
    o.x, o.y, o.z, o.w = quaternion_from_yaw(float(pose[2]))
    t = m.twist.twist
    t.linear.x, t.linear.y, t.angular.z = (float(v) for v in twist)
    if pose_cov is not None:
        m.pose.covariance = pose_cov
    if twist_cov is not None:
        m.twist.covariance = twist_cov
    return m


# ====================================================================== entry point
def wants_help(argv: Sequence[str]) -> bool:
    """Tell whether -h/--help comes before any ROS arguments."""
    for a in argv:
        if a == '--ros-args':
            return False
        if a in ('-h', '--help'):
            return True
    return False


def _parse_value(text: str):
    """Read a ``-p name:=value`` value the way rcl does (YAML), as a Parameter holds it."""
    import yaml
    value = yaml.safe_load(text)
    if isinstance(value, str):
        try:
            return float(value)         # YAML 1.1 misses forms like 1e9; rcl reads them
        except ValueError:
            return value
    if isinstance(value, list) and value and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value) \
            and any(isinstance(v, float) for v in value):
        return [float(v) for v in value]
    return value


def command_line_overrides(argv: Sequence[str]) -> List[Parameter]:
    """
    Collect the ``-p name:=value`` arguments of the ROS arguments, as Parameters.

    rcl files them under ``/**``, so a node-specific section of a ``--params-file`` would
    win over them; the nodes pass them as explicit overrides instead, so that the command
    line has the last word, as a user expects. Values that cannot be read are left to rcl.
    """
    out, ros, items = [], False, iter(argv)
    for a in items:
        if a == '--ros-args':
            ros = True
        elif a == '--':
            ros = False
        elif ros and a in ('-p', '--param'):
            name, sep, text = (next(items, '') or '').partition(':=')
            if not sep or not name or ':' in name:
                continue
            try:
                out.append(Parameter(name, value=_parse_value(text)))
            except Exception:           # not a value a Parameter can hold: rcl's reading
                continue
    return out


EXIT_WALL_TIMEOUT = 3.0        # [s] of wall time an exit sequence may take at most
SPIN_TIMEOUT = 0.05            # [s] one wait of the spin loop (signals are looked at between)


def run(make_node: Callable[..., object], name: str, usage: str,
        argv: Optional[List[str]] = None) -> int:
    """
    Run a node executable (the entry point); return the exit code.

    ``--help`` prints the usage without starting ROS. ``make_node`` is called with the
    command-line parameter overrides (see ``command_line_overrides``). A start-up error (a
    bad parameter) is logged without a traceback and gives exit code 2.

    SIGINT and SIGTERM end the node with exit code 0. A node may have an exit sequence: a
    method ``request_exit(immediate)`` that returns True when it wants to go on spinning
    until its ``finished`` attribute is true (the controller brakes and publishes a final
    hold), and ``finish_now()`` that ends it at once (a second signal, or the sequence
    taking longer than ``EXIT_WALL_TIMEOUT``). An unhandled error in a callback of such a
    node starts the same sequence, and the exit code is 1; a node without one ends.
    """
    argv = list(sys.argv if argv is None else argv)
    if wants_help(argv[1:]):
        print(usage)
        return 0
    node, code = None, 0
    try:
        hand_signals_to_rclpy()
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
        if signal_received():       # arrived before the node existed
            return 0
        node = make_node(parameter_overrides=command_line_overrides(argv))
        code = _spin(node, name)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except StartupError as e:
        if rclpy.ok():
            get_logger(name).fatal(f'cannot start: {e}')
            code = 2
    except Exception:
        if rclpy.ok() and not signal_received():    # a real error, not a signal at start-up
            raise
    finally:
        if node is not None:
            try:
                node.destroy_node()
            except Exception:   # the context may already be gone
                pass
        rclpy.try_shutdown()
    return code


def end_process(code: int) -> None:
    """
    End the process with ``code`` once ``run`` is done: output flushed, no interpreter teardown.

    Everything the node owns is shut down by then; what is left (the middleware's threads
    and static objects, the interpreter's finalisers) took up to a second to unwind after
    the final hold was out, which a launch system waits for after its SIGINT.
    """
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:       # a closed pipe: nothing more to say
            pass
    os._exit(code)


def _spin(node, name: str) -> int:
    """
    Spin until a signal (and the node's exit sequence) or an error ends it; exit code.

    A node with a true ``lean_spin`` attribute (its work is its timers, its inputs taken
    in them) is spun by ``LeanSpinner``, any other by rclpy's executor.
    """
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = LeanSpinner(executor, node) if getattr(node, 'lean_spin', False) else executor
    request_exit = getattr(node, 'request_exit', None)
    seen, code, exit_started = 0, 0, None
    try:
        while rclpy.ok():
            count = signal_count()
            if count > seen:
                if exit_started is not None or request_exit is None:
                    if exit_started is not None:
                        node.finish_now()
                    return code
                seen, exit_started = count, time.monotonic()
                if not request_exit(False):
                    return code
            if exit_started is not None:
                if getattr(node, 'finished', True):
                    return code
                if time.monotonic() - exit_started > EXIT_WALL_TIMEOUT:
                    node.finish_now()
                    return code
            try:
                spinner.spin_once(timeout_sec=SPIN_TIMEOUT)
            except Exception:
                if request_exit is None:
                    raise
                get_logger(name).error('unhandled error, stopping the base:\n'
                                       + traceback.format_exc())
                code = 1
                if exit_started is not None:
                    node.finish_now()
                    return code
                exit_started = time.monotonic()
                if not request_exit(False):
                    return code
        return code
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=0.5)
