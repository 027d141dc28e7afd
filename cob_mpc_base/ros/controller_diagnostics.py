"""The ``mpc_controller`` node's ``/diagnostics`` report: health, timing, tracking, counters."""

import math

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np


def diagnostics_message(node) -> DiagnosticArray:
    """Return the report of ``node`` (a ``ControllerNode``) since its last one."""
    now_t = node.get_clock().now()
    now = now_t.nanoseconds * 1e-9
    st, out = node.stats, node.last_out
    fb_age, cmd_age = node.gate.feedback_age(now), node.gate.cmd_age(now)
    problems = []                 # (level, text)
    if node.gate.fb_time is None:
        problems.append((DiagnosticStatus.ERROR, 'no valid joint_states received'))
    elif fb_age > node.own['joint_state_timeout']:
        problems.append((DiagnosticStatus.ERROR, f'joint_states stale ({fb_age:.2f} s)'))
    if node.gate.estop:
        problems.append((DiagnosticStatus.WARN, 'emergency stop'))
    if st['malformed_js']:
        problems.append((DiagnosticStatus.WARN,
                         f'{st["malformed_js"]} malformed joint_states dropped'))
    if st['nonfinite_cmd']:
        problems.append((DiagnosticStatus.WARN,
                         f'{st["nonfinite_cmd"]} non-finite cmd_vel ignored'))
    if cmd_age > node.cfg.cmd_vel_timeout:
        problems.append((DiagnosticStatus.WARN, 'no cmd_vel' if node.gate.cmd_time is None
                         else f'cmd_vel stale ({cmd_age:.2f} s): holding at rest'))
    if st['limited']:
        problems.append((DiagnosticStatus.WARN, 'cmd_vel beyond the limits: scaled down'))
    if st['steer_error_max'] > node.own['steer_error_warning']:
        problems.append((DiagnosticStatus.WARN, f'steer tracking error '
                                                f'{st["steer_error_max"]:.3f} rad'))
    aligning = bool(out is not None and out.aligning)
    level = max((lv for lv, _ in problems), default=DiagnosticStatus.OK)
    message = '; '.join(t for _, t in problems) or ('aligning wheels' if aligning
                                                    else 'running')
    solve = np.asarray(st['solve_ms'])

    def num(x, fmt='.4g'):
        if math.isnan(x):
            return 'n/a'
        return 'inf' if not math.isfinite(x) else format(x, fmt)
    kv = {
        'controller': node.ctrl.cfg.controller,
        'output_mode': node.mode,
        'cycles': str(len(solve)),
        'solve_time_median_ms': num(float(np.median(solve))) if len(solve) else 'n/a',
        'solve_time_max_ms': num(float(solve.max())) if len(solve) else 'n/a',
        'singularity_clearance_min': num(st['min_clearance']),
        'singularity_clearance': num(out.clearance) if out else 'n/a',
        'desaturation_scale_min': num(st['min_scale']),
        'desaturation_scale': num(out.scale) if out else 'n/a',
        'limited': str(bool(out is not None and out.limited)),
        'limited_cycles': str(st['limited']),
        'cmd_age_s': num(cmd_age),
        'feedback_age_s': num(fb_age),
        'aligning': str(aligning),
        'emergency_stop': str(node.gate.estop),
        'steer_tracking_error_rad': num(st['steer_error']),
        'steer_tracking_error_max_rad': num(st['steer_error_max']),
        'malformed_joint_states': str(st['malformed_js']),
        'nonfinite_cmd_vel': str(st['nonfinite_cmd']),
        'odom_residual_mps': num(node.odometry.residual),
    }
    status = DiagnosticStatus(level=level,
                              name=f'{node.get_fully_qualified_name()}: base controller',
                              message=message, hardware_id='cob_mpc_base',
                              values=[KeyValue(key=k, value=v) for k, v in kv.items()])
    arr = DiagnosticArray()
    arr.header.stamp = now_t.to_msg()
    arr.status = [status]
    return arr
