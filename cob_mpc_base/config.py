"""
Parameters: one table of every parameter, typed settings objects built from it.

The same table serves the core (validation of a YAML file or a dict) and the ROS nodes
(which declare every entry as a ROS parameter with its description and range). A YAML
file is the usual ROS parameter file: a ``/**:`` section shared by all nodes and one
section per node, each with ``ros__parameters``; nested maps become dotted names
(``mpc: {horizon: 16}`` is ``mpc.horizon``), exactly as ROS does.
"""

from dataclasses import dataclass, field
import math
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

CONTROLLERS = ('mpc', 'mpc_route', 'mpc_paper', 'pf', 'per_wheel')
STEER_RATE_BUDGET = 3.6    # rad/s: the default steering budget of every controller but mpc_paper


class ParamError(ValueError):
    """A parameter value breaks its rule; the message names the key and the rule."""

    def __init__(self, key: str, rule: str, value: Any = None):
        self.key, self.rule, self.value = key, rule, value
        super().__init__(f'parameter {key!r}: {rule} (got {value!r})')


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name, default, type, description, range and whether it is read-only."""

    name: str
    default: Any
    description: str
    lo: Optional[float] = None
    hi: Optional[float] = None
    read_only: bool = False
    choices: Optional[Tuple[str, ...]] = None
    lo_open: bool = False

    @property
    def kind(self) -> str:
        """One of bool, int, float, str, float_list, str_list."""
        d = self.default
        if isinstance(d, bool):
            return 'bool'
        if isinstance(d, int):
            return 'int'
        if isinstance(d, float):
            return 'float'
        if isinstance(d, str):
            return 'str'
        if isinstance(d, (list, tuple)) and d and isinstance(d[0], str):
            return 'str_list'
        return 'float_list'


_WHEELS = ['fl', 'bl', 'br', 'fr']
_G = 'geometry (read-only)'

PARAMS: Tuple[ParamSpec, ...] = (
    # ---------------------------------------------------------------- geometry
    ParamSpec('wheel_names', list(_WHEELS), 'Wheel module names, in order.', read_only=True),
    ParamSpec('steer_joints', [w + '_caster_rotation_joint' for w in _WHEELS],
              'Steer joint name of each wheel module.', read_only=True),
    ParamSpec('drive_joints', [w + '_caster_r_wheel_joint' for w in _WHEELS],
              'Drive joint name of each wheel module.', read_only=True),
    ParamSpec('wheel_x', [0.235, -0.235, -0.235, 0.235],
              'x of each steering axis in base_link [m].', -10.0, 10.0, read_only=True),
    ParamSpec('wheel_y', [0.185, 0.185, -0.185, -0.185],
              'y of each steering axis in base_link [m].', -10.0, 10.0, read_only=True),
    ParamSpec('wheel_radius', 0.075, 'Wheel radius R [m].', 0.0, 2.0, read_only=True,
              lo_open=True),
    ParamSpec('caster_offset', 0.022,
              'Offset e from steering axis to wheel centre, sideways to the heading [m].',
              -0.5, 0.5, read_only=True),
    ParamSpec('coupling', 0.5,
              'Gearbox steer/drive coupling: wheel turns by -coupling per steer radian.',
              -5.0, 5.0, read_only=True),
    ParamSpec('d_max', 0.0,
              'Norming length of the twist sphere [m]; 0 = largest steering-axis distance.',
              0.0, 10.0, read_only=True),
    ParamSpec('steer_lower', [-1e9] * 4,
              'Lower steer joint limit per wheel [rad] (-1e9 = unlimited).', read_only=True),
    ParamSpec('steer_upper', [1e9] * 4,
              'Upper steer joint limit per wheel [rad] (1e9 = unlimited).', read_only=True),
    # ---------------------------------------------------------------- actuator limits
    ParamSpec('max_steer_rate', 24.4, 'Steer joint rate limit [rad/s].', 0.0, 1000.0,
              lo_open=True),
    ParamSpec('max_drive_rate', 12.267, 'Drive joint rate limit [rad/s].', 0.0, 1000.0,
              lo_open=True),
    ParamSpec('max_steer_acc', 120.0, 'Steer joint acceleration limit [rad/s^2].', 0.0, 1e5,
              lo_open=True),
    ParamSpec('max_drive_acc', 25.0, 'Drive joint acceleration limit [rad/s^2].', 0.0, 1e5,
              lo_open=True),
    ParamSpec('period', 0.02, 'Control period [s].', 0.001, 1.0, read_only=True),
    # ---------------------------------------------------------------- controller
    ParamSpec('controller', 'mpc_route', 'Controller: ' + ', '.join(CONTROLLERS)
              + ' (per_wheel: the per-wheel baseline, no ICM).',
              choices=CONTROLLERS),
    ParamSpec('steer_rate_budget', STEER_RATE_BUDGET,
              'Steering rate pf, mpc and mpc_route plan with [rad/s]: where a wheel would '
              'steer faster, the whole motion is slowed in time (with lookahead), all wheels '
              'on one ICM; 0 = the hardware limit only (mpc_paper and per_wheel never use it).',
              0.0, 1000.0),
    ParamSpec('cmd_vel_timeout', 0.2, 'Command age after which the base stops [s].',
              0.0, 10.0, lo_open=True),
    ParamSpec('rho_filter.stiffness', 16.0, 'rho second-order filter stiffness.', 0.0, 1e4,
              lo_open=True),
    ParamSpec('rho_filter.damping', 4.0, 'rho second-order filter damping.', 0.0, 1e4),
    ParamSpec('rho_filter.mass', 0.2, 'rho second-order filter mass.', 0.0, 1e3, lo_open=True),
    ParamSpec('target_hysteresis', 0.2,
              'Extra steering [rad] a new equivalent target must save before it is switched to.',
              0.0, 10.0),
    ParamSpec('rho_epsilon', 1e-3, 'Speeds below this [m/s] count as zero twist.', 0.0, 1.0),
    ParamSpec('stop_deceleration', 1.5,
              'Deceleration [m/s^2] of the stop after a command timeout, a NaN command or '
              'lost feedback (a zero command stops through the rho filter instead).',
              0.0, 100.0, lo_open=True),
    ParamSpec('max_linear_velocity', 0.0,
              'Base speed limit |(vx, vy)| [m/s], the twist scaled keeping its direction; '
              '0 = only the joint limits.', 0.0, 100.0),
    ParamSpec('max_angular_velocity', 0.0,
              'Base turn rate limit |w| [rad/s], the twist scaled keeping its direction; '
              '0 = only the joint limits.', 0.0, 100.0),
    ParamSpec('max_linear_acceleration', 0.0,
              'Limit of the change of the commanded (vx, vy) [m/s^2], all components scaled '
              'together; 0 = only the joint limits.', 0.0, 1000.0),
    ParamSpec('max_angular_acceleration', 0.0,
              'Limit of the change of the commanded w [rad/s^2], all components scaled '
              'together; 0 = only the joint limits.', 0.0, 1000.0),
    # ---------------------------------------------------------------- MPC
    ParamSpec('mpc.horizon', 16, 'Prediction horizon N [steps].', 2, 200),
    ParamSpec('mpc.q_phi', 50.0, 'q11: position weight of phi in the velocity reference.',
              0.0, 1e6, lo_open=True),
    ParamSpec('mpc.q_theta', 320.0, 'q22: position weight of theta in the velocity reference.',
              0.0, 1e6, lo_open=True),
    ParamSpec('mpc.q_dphi', 5.0, 'q33: weight of the phi rate error.', 0.0, 1e6, lo_open=True),
    ParamSpec('mpc.q_dtheta', 5.0, 'q44: weight of the theta rate error.', 0.0, 1e6,
              lo_open=True),
    ParamSpec('mpc.r_input', 0.01, 'R: weight of the ICM accelerations (inputs).', 0.0, 1e6,
              lo_open=True),
    ParamSpec('mpc.rdot_max', 2.0, 'Saturation of the ICM velocity reference [rad/s].',
              0.0, 100.0, lo_open=True),
    ParamSpec('mpc.k_rep', 40.0, 'Repulsive potential gain k_rep.', 0.0, 1e6),
    ParamSpec('mpc.r0', 1.3, 'Repulsive potential radius r_0 (normalised).', 0.0, 100.0,
              lo_open=True),
    ParamSpec('mpc.a', 0.5, 'Potential ellipse half-axis in phi [rad].', 0.0, 10.0, lo_open=True),
    ParamSpec('mpc.b', 0.25, 'Potential ellipse half-axis in theta [rad].', 0.0, 10.0,
              lo_open=True),
    ParamSpec('mpc.fade', 0.1,
              'Target fade margin: each singular point gets the radius min(r0, r_t / (1 + fade)), '
              'r_t its normalised distance from the target, so the target is outside all.',
              0.0, 100.0),
    ParamSpec('mpc.steer_rate_budget', STEER_RATE_BUDGET,
              'Old name of steer_rate_budget, still read when steer_rate_budget keeps its '
              'default [rad/s].', 0.0, 1000.0),
    ParamSpec('mpc.solver', 'gauss_newton', 'MPC solver: gauss_newton or pmp (paper).',
              choices=('gauss_newton', 'pmp')),
    ParamSpec('mpc.max_iterations', 3, 'Gauss-Newton iterations per cycle (at most).',
              1, 1000),
    ParamSpec('mpc.paper_iterations', 3,
              'Paper solver (pmp) gradient steps per cycle (always this many).', 1, 100000),
    ParamSpec('mpc.pmp_step', 0.065, 'Paper solver gradient step K.', 0.0, 100.0, lo_open=True),
    ParamSpec('mpc.tolerance', 1e-3, 'Relative cost decrease that ends the iterations.',
              0.0, 1.0),
    # ---------------------------------------------------------------- potential field
    ParamSpec('pf.kp', 16.0, 'PF attraction stiffness k_p.', 0.0, 1e6, lo_open=True),
    ParamSpec('pf.kv', 4.0, 'PF damping k_v.', 0.0, 1e6),
    ParamSpec('pf.mass', 0.25, 'PF virtual mass m.', 0.0, 1e6, lo_open=True),
    ParamSpec('pf.v_max', math.pi / 2, 'PF ICM speed limit [rad/s].', 0.0, 100.0, lo_open=True),
    ParamSpec('pf.eta', 8.0, 'PF repulsive gain eta.', 0.0, 1e6),
    ParamSpec('pf.d0', 1.0, 'PF repulsive radius d0 (normalised).', 0.0, 100.0, lo_open=True),
    ParamSpec('pf.a', 0.75, 'PF ellipse half-axis in phi [rad].', 0.0, 10.0, lo_open=True),
    ParamSpec('pf.b', 0.45, 'PF ellipse half-axis in theta [rad].', 0.0, 10.0, lo_open=True),
)

PARAM_BY_NAME: Dict[str, ParamSpec] = {p.name: p for p in PARAMS}


def _check_number(spec: ParamSpec, key: str, x: float) -> None:
    if not math.isfinite(x):
        raise ParamError(key, 'must be finite', x)
    if spec.lo is not None:
        if spec.lo_open and not x > spec.lo:
            raise ParamError(key, f'must be > {spec.lo}', x)
        if not spec.lo_open and x < spec.lo:
            raise ParamError(key, f'must be >= {spec.lo}', x)
    if spec.hi is not None and x > spec.hi:
        raise ParamError(key, f'must be <= {spec.hi}', x)


def coerce(spec: ParamSpec, value: Any, key: Optional[str] = None) -> Any:
    """Return ``value`` converted to the spec's type, or raise ParamError naming the rule."""
    key = key or spec.name
    kind = spec.kind
    try:
        if kind == 'bool':
            if not isinstance(value, bool):
                raise ParamError(key, 'must be true or false', value)
            return value
        if kind == 'int':
            if isinstance(value, bool) or not float(value).is_integer():
                raise ParamError(key, 'must be an integer', value)
            v = int(value)
            _check_number(spec, key, v)
            return v
        if kind == 'float':
            if isinstance(value, (bool, str)):
                raise ParamError(key, 'must be a number', value)
            v = float(value)
            _check_number(spec, key, v)
            return v
        if kind == 'str':
            if not isinstance(value, str):
                raise ParamError(key, 'must be a string', value)
            if spec.choices and value not in spec.choices:
                raise ParamError(key, 'must be one of ' + ', '.join(spec.choices), value)
            return value
        if kind == 'str_list':
            if isinstance(value, str) or not all(isinstance(v, str) for v in value):
                raise ParamError(key, 'must be a list of strings', value)
            return [str(v) for v in value]
        if isinstance(value, (str, bytes)):
            raise ParamError(key, 'must be a list of numbers', value)
        v = [float(x) for x in value]
        for x in v:
            if not math.isfinite(x):
                raise ParamError(key, 'must contain finite numbers only', value)
            if spec.lo is not None or spec.hi is not None:
                _check_number(spec, key, x)
        return v
    except (TypeError, ValueError) as e:
        if isinstance(e, ParamError):
            raise
        raise ParamError(key, f'has the wrong type, expected {kind}', value) from None


# ====================================================================== settings objects
@dataclass(frozen=True)
class Geometry:
    """Undercarriage geometry: wheel order, joint names, steering axes, R, e, coupling."""

    names: Tuple[str, ...]
    steer_joints: Tuple[str, ...]
    drive_joints: Tuple[str, ...]
    axes: np.ndarray            # (n, 2) steering axis positions in base_link [m]
    radius: float
    offset: float
    coupling: float
    d_max: float
    steer_lower: np.ndarray     # (n,)
    steer_upper: np.ndarray     # (n,)

    @property
    def n(self) -> int:
        """Return the number of wheel modules."""
        return len(self.names)

    @property
    def f(self) -> float:
        """Coupling factor f of ``drive = v_c/R + f * steer_rate`` (doc/design.md, section 1)."""
        return -self.coupling + self.offset / self.radius

    @property
    def joint_names(self) -> List[str]:
        """All joint names: steer joints first, then drive joints."""
        return list(self.steer_joints) + list(self.drive_joints)

    @property
    def has_steer_limits(self) -> bool:
        """Tell whether any steer joint has a finite limit."""
        return bool(np.any(self.steer_lower > -1e8) or np.any(self.steer_upper < 1e8))


@dataclass(frozen=True)
class Limits:
    """Actuator rate and acceleration limits."""

    steer_rate: float
    drive_rate: float
    steer_acc: float
    drive_acc: float

    def rate_vector(self, n: int) -> np.ndarray:
        """Per-joint rate limits, steer joints first."""
        return np.r_[np.full(n, self.steer_rate), np.full(n, self.drive_rate)]

    def acc_vector(self, n: int) -> np.ndarray:
        """Per-joint acceleration limits, steer joints first."""
        return np.r_[np.full(n, self.steer_acc), np.full(n, self.drive_acc)]


_KIND_TYPES = {'bool': bool, 'int': int, 'float': float, 'str': str}
# the top-level parameters that are fields of Config itself (the rest build Geometry, Limits)
CONFIG_SCALARS = ('controller', 'period', 'cmd_vel_timeout', 'target_hysteresis',
                  'rho_epsilon', 'stop_deceleration', 'steer_rate_budget')


def from_table(prefix: str = '', names: Optional[Sequence[str]] = None):
    """
    Return a class decorator that adds settings fields from the parameter table.

    Each parameter ``prefix + name`` (or each of ``names``, without prefix) becomes the
    field ``name`` with the table's default and type, in the table's order: the defaults
    are written once, in ``PARAMS``. Apply it under ``@dataclass``.
    """
    if names is None:
        specs = [p for p in PARAMS if p.name.startswith(prefix) and '.' not in
                 p.name[len(prefix):]] if prefix else []
    else:
        specs = [PARAM_BY_NAME[prefix + n] for n in names]

    def add_fields(cls):
        notes = dict(cls.__dict__.get('__annotations__', {}))
        for spec in specs:
            name = spec.name[len(prefix):]
            notes[name] = _KIND_TYPES[spec.kind]
            setattr(cls, name, spec.default)
        cls.__annotations__ = notes
        return cls
    return add_fields


@dataclass(frozen=True)
@from_table('mpc.')
class MpcSettings:
    """The MPC (weights, potentials, solver): the ``mpc.*`` parameters."""


@dataclass(frozen=True)
@from_table('pf.')
class PfSettings:
    """The potential-field baseline: the ``pf.*`` parameters."""


@dataclass(frozen=True)
@from_table('rho_filter.')
class RhoFilter:
    """Second-order filter that brings rho to its target: the ``rho_filter.*`` parameters."""


@dataclass(frozen=True, kw_only=True)
@from_table(names=CONFIG_SCALARS)
class Config:
    """Everything the core needs, validated (built by keyword)."""

    geometry: Geometry
    limits: Limits
    mpc: MpcSettings = field(default_factory=MpcSettings)
    pf: PfSettings = field(default_factory=PfSettings)
    rho_filter: RhoFilter = field(default_factory=RhoFilter)
    values: Mapping[str, Any] = field(default_factory=dict)

    def replace(self, **overrides: Any) -> 'Config':
        """Return a new validated Config with some flat (dotted) values changed."""
        merged = dict(self.values)
        merged.update(overrides)
        return config_from_dict(merged)


def _sub(values: Mapping[str, Any], prefix: str) -> Dict[str, Any]:
    return {k[len(prefix):]: v for k, v in values.items() if k.startswith(prefix)}


def config_from_dict(values: Optional[Mapping[str, Any]] = None, strict: bool = True) -> Config:
    """
    Build a validated Config from flat (dotted) parameter values; missing ones default.

    Unknown keys raise ParamError when ``strict`` (a typo in a YAML file should not pass
    silently); nodes pass strict=False for keys that belong to them (topics, frames).
    """
    values = dict(values or {})
    v: Dict[str, Any] = {}
    for key, raw in values.items():
        spec = PARAM_BY_NAME.get(key)
        if spec is None:
            if strict:
                raise ParamError(key, 'is not a known parameter', raw)
            continue
        v[key] = coerce(spec, raw)
    for spec in PARAMS:
        v.setdefault(spec.name, spec.default)

    n = len(v['wheel_names'])
    if n < 3:
        raise ParamError('wheel_names', 'needs at least 3 wheel modules', v['wheel_names'])
    for key in ('steer_joints', 'drive_joints', 'wheel_x', 'wheel_y', 'steer_lower',
                'steer_upper'):
        if len(v[key]) != n:
            raise ParamError(key, f'needs one entry per wheel ({n})', v[key])
    joints = v['steer_joints'] + v['drive_joints']
    if len(set(joints)) != len(joints):
        raise ParamError('steer_joints', 'joint names must be unique', joints)
    axes = np.column_stack([v['wheel_x'], v['wheel_y']]).astype(float)
    dist = np.hypot(axes[:, 0], axes[:, 1])
    if np.any(dist < 1e-3):
        raise ParamError('wheel_x', 'a steering axis may not lie at the base origin', v['wheel_x'])
    if len({(round(x, 6), round(y, 6)) for x, y in axes}) != n:
        raise ParamError('wheel_x', 'steering axes must be distinct', axes.tolist())
    lower, upper = np.asarray(v['steer_lower'], float), np.asarray(v['steer_upper'], float)
    if np.any(upper - lower < 2 * math.pi - 1e-9):
        raise ParamError('steer_upper', 'each steer range must span at least 2*pi',
                         v['steer_upper'])
    d_max = v['d_max'] if v['d_max'] > 0 else float(dist.max())
    geometry = Geometry(tuple(v['wheel_names']), tuple(v['steer_joints']),
                        tuple(v['drive_joints']), axes, v['wheel_radius'], v['caster_offset'],
                        v['coupling'], d_max, lower, upper)
    limits = Limits(v['max_steer_rate'], v['max_drive_rate'], v['max_steer_acc'],
                    v['max_drive_acc'])
    budget = budget_in_force(v)
    mpc = MpcSettings(**{k: v['mpc.' + k] for k in _sub(v, 'mpc.')
                         if k != 'steer_rate_budget'}, steer_rate_budget=budget)
    pf = PfSettings(**{k: v['pf.' + k] for k in _sub(v, 'pf.')})
    rho = RhoFilter(**{k: v['rho_filter.' + k] for k in _sub(v, 'rho_filter.')})
    return Config(geometry=geometry, limits=limits, mpc=mpc, pf=pf, rho_filter=rho,
                  values=v, **{k: v[k] for k in CONFIG_SCALARS
                               if k != 'steer_rate_budget'}, steer_rate_budget=budget)


def budget_in_force(values: Mapping[str, Any]) -> float:
    """
    Return the steering budget of flat parameter values [rad/s], 0 = off.

    ``steer_rate_budget`` is the parameter; its old name ``mpc.steer_rate_budget`` is read
    when ``steer_rate_budget`` is missing or keeps its default, so a parameter file written
    for the old name still works.
    """
    new = values.get('steer_rate_budget', STEER_RATE_BUDGET)
    if new != STEER_RATE_BUDGET:
        return float(new)
    return float(values.get('mpc.steer_rate_budget', new))


def flatten(tree: Mapping[str, Any], prefix: str = '') -> Dict[str, Any]:
    """Nested maps to dotted keys, as ROS reads a parameter file."""
    out: Dict[str, Any] = {}
    for k, val in tree.items():
        key = f'{prefix}{k}'
        if isinstance(val, Mapping):
            out.update(flatten(val, key + '.'))
        else:
            out[key] = val
    return out


def _section_matches(key: str, node: str) -> bool:
    """Tell whether a parameter file section applies to ``node``: ``/**``, or its name."""
    if key == '/**':
        return True
    parts = key.strip('/').split('/')
    return parts[-1] == node and '' not in parts


def read_param_file(path: str, node: str = 'mpc_controller') -> Dict[str, Any]:
    """
    Flat parameter values of ``node`` from a ROS parameter YAML.

    The ``/**`` section first, then every section named after the node, in any namespace
    (``mpc_controller``, ``/mpc_controller``, ``/**/mpc_controller``, ``/base/mpc_controller``),
    in file order: later values win.
    """
    import yaml
    with open(path, encoding='utf-8') as fh:
        doc = yaml.safe_load(fh) or {}
    out: Dict[str, Any] = {}
    keys = [k for k in doc if k == '/**'] + \
        [k for k in doc if k != '/**' and isinstance(k, str) and _section_matches(k, node)]
    for section in keys:
        body = doc.get(section) or {}
        out.update(flatten(body.get('ros__parameters') or {}))
    return out


def load_config(path: Optional[str] = None, node: str = 'mpc_controller',
                overrides: Optional[Mapping[str, Any]] = None) -> Config:
    """Config from a parameter file (default: the package's config/cob3.yaml)."""
    values = read_param_file(path or default_config_path(), node)
    mine = {k: val for k, val in values.items() if k in PARAM_BY_NAME}
    mine.update(overrides or {})
    return config_from_dict(mine)


def default_config_path() -> str:
    """
    Return the path of the package's config/cob3.yaml.

    Looked up in the source tree this module runs from, then through the ament index
    (``AMENT_PREFIX_PATH``, as after sourcing a colcon install), then in the install prefix
    this module lies in (an install that was not sourced), then under ``sys.prefix`` (pip).
    """
    import os
    import sys
    return find_config(os.path.dirname(os.path.abspath(__file__)),
                       os.environ.get('AMENT_PREFIX_PATH', ''), sys.prefix)


def find_config(module_dir: str, ament_prefix_path: str, sys_prefix: str) -> str:
    """Find config/cob3.yaml as ``default_config_path`` says; FileNotFoundError lists where."""
    import os
    package, rel = 'cob_mpc_base', os.path.join('config', 'cob3.yaml')
    root = os.path.dirname(module_dir)
    candidates = []
    if os.path.isfile(os.path.join(root, 'package.xml')):           # the source tree
        candidates.append(os.path.join(root, rel))
    for prefix in filter(None, ament_prefix_path.split(os.pathsep)):  # the ament index
        if os.path.isfile(os.path.join(prefix, 'share', 'ament_index', 'resource_index',
                                       'packages', package)):
            candidates.append(os.path.join(prefix, 'share', package, rel))
    up = module_dir                                   # <prefix>/lib/python3.X/site-packages/..
    while os.path.dirname(up) != up:
        up = os.path.dirname(up)
        candidates.append(os.path.join(up, 'share', package, rel))
    candidates.append(os.path.join(sys_prefix, 'share', package, rel))
    for c in candidates:
        if os.path.isfile(c):
            return os.path.normpath(c)
    raise FileNotFoundError('config/cob3.yaml not found in ' + ', '.join(candidates))


def default_config() -> Config:
    """Return the Care-O-bot 3 configuration (the defaults of the table)."""
    return config_from_dict({})
