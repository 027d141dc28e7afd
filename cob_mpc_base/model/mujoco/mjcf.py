"""
The MJCF model of the base, generated from the configured geometry.

One free body (the base) carries one module per wheel: a vertical suspension spring
(slide joint), the steer hinge about the steering axis and, offset sideways by the caster
offset, the wheel hinge. Wheels are spheres (one clean contact point with the floor) a
little larger than the wheel radius, so that they roll at the nominal radius under load.
The drivers are not in the model: the plant computes their torques. Sensors per wheel give
what the plant measures on the floor every physics step (``SENSORS``, in this order): the
steer body's heading and axle directions, the wheel centre, its linear and angular
velocity (world frame) and its contact with the floor (found, force in the contact frame,
position, normal and first tangent of the contact frame).
"""

from dataclasses import dataclass
import math

from ...config import Geometry

GRAVITY = 9.81
# per wheel: (sensor name suffix, MJCF sensor element and attributes, dimension)
CONTACT_DATA = 'found force pos normal tangent'
SENSORS = (('heading', 'framexaxis objtype="xbody" objname="{w}_steer"', 3),
           ('axle', 'frameyaxis objtype="xbody" objname="{w}_steer"', 3),
           ('centre', 'framepos objtype="xbody" objname="{w}_wheel"', 3),
           ('linvel', 'framelinvel objtype="xbody" objname="{w}_wheel"', 3),
           ('angvel', 'frameangvel objtype="xbody" objname="{w}_wheel"', 3),
           ('contact', f'contact geom1="floor" geom2="{{w}}_wheel" data="{CONTACT_DATA}" '
                       'num="1"', 13))


@dataclass(frozen=True)
class PhysicsParams:
    """Mass, contact, suspension and driver parameters of the physics plant."""

    base_mass: float = 150.0            # kg, the base without the modules
    base_size: tuple = (0.6, 0.5, 0.3)  # m, box the base inertia is computed from
    base_height: float = 0.25           # m, base centre of mass above the floor
    module_mass: float = 3.0            # kg, sprung part of a module (> 0.5)
    steer_inertia: float = 0.05         # kg m^2, steer body about the steering axis
    wheel_mass: float = 2.0             # kg
    radius_margin: float = 0.0004       # m, sphere radius minus wheel radius
    friction: float = 0.8
    impratio: float = 10.0
    solref: tuple = (0.02, 1.0)
    solimp: tuple = (0.9, 0.95, 0.001)
    suspension_stiffness: float = 80e3  # N/m per module
    suspension_damping: float = 2000.0  # N s/m per module
    timestep: float = 0.001             # s, physics step
    drive_armature: float = 0.05        # kg m^2, drive motor and gear reflected to the wheel
    steer_armature: float = 0.05        # kg m^2, steer motor and gear reflected to the steer
    steer_torque: float = 20.0          # N m, steer motor torque limit
    drive_torque: float = 12.0          # N m, drive motor torque limit (at the wheel)
    steer_gain: float = 30.0            # N m per rad/s, steer velocity loop
    steer_stiffness: float = 600.0      # N m per rad, steer loop's integral (position) term
    steer_windup: float = 0.05          # rad, bound of that integral
    drive_gain: float = 3.0             # N m per rad/s, drive velocity loop (P only)

    def total_mass(self, n: int) -> float:
        """Return the mass of the whole base with n modules [kg]."""
        return self.base_mass + n * (self.module_mass + self.wheel_mass)


def _f(v: float) -> str:
    return repr(float(v))


def _vec(*v: float) -> str:
    return ' '.join(_f(x) for x in v)


def build_mjcf(geometry: Geometry, params: PhysicsParams = PhysicsParams()) -> str:
    """
    Return the MJCF text of the base for ``geometry``.

    Joint names: ``<steer joint>`` and ``<drive joint>`` as configured, and
    ``<wheel>_suspension``; wheel geoms are named ``<wheel>_wheel``, sensors
    ``<wheel>_<suffix>`` (``SENSORS``). The suspension springs
    are preloaded so that the base rests with every spring at its reference position.
    """
    p, g = params, geometry
    n = g.n
    r_sphere = g.radius + p.radius_margin
    sx, sy, sz = p.base_size
    m = p.base_mass
    ixx, iyy, izz = m * (sy ** 2 + sz ** 2) / 12, m * (sx ** 2 + sz ** 2) / 12, \
        m * (sx ** 2 + sy ** 2) / 12
    # each spring carries its share of everything above it (base and the other sprung
    # parts are held by the springs; module and wheel weigh on the contact directly)
    load = p.base_mass * GRAVITY / n
    springref = -load / p.suspension_stiffness
    js = p.steer_inertia
    iw_axle = 0.4 * p.wheel_mass * r_sphere ** 2
    lower, upper = g.steer_lower, g.steer_upper
    out = [
        f'<mujoco model="cob_mpc_base_{n}_wheels">',
        f'  <option timestep="{_f(p.timestep)}" integrator="Euler" cone="elliptic" '
        f'impratio="{_f(p.impratio)}" gravity="0 0 {_f(-GRAVITY)}"/>',
        '  <default>',
        f'    <geom condim="3" friction="{_vec(p.friction, 0.0, 0.0)}" '
        f'solref="{_vec(*p.solref)}" solimp="{_vec(*p.solimp)}"/>',
        '  </default>',
        '  <worldbody>',
        '    <geom name="floor" type="plane" size="0 0 1"/>',
        f'    <body name="base" pos="0 0 {_f(p.base_height)}">',
        '      <freejoint name="base"/>',
        f'      <inertial pos="0 0 0" mass="{_f(m)}" diaginertia="{_vec(ixx, iyy, izz)}"/>',
    ]
    for i in range(n):
        w = g.names[i]
        ax, ay = float(g.axes[i, 0]), float(g.axes[i, 1])
        limited = lower[i] > -1e8 or upper[i] < 1e8
        rng = (f' limited="true" range="{_vec(max(lower[i], -1e6), min(upper[i], 1e6))}"'
               if limited else '')
        out += [
            f'      <body name="{w}_module" pos="{_vec(ax, ay, g.radius - p.base_height)}">',
            f'        <joint name="{w}_suspension" type="slide" axis="0 0 1" '
            f'stiffness="{_f(p.suspension_stiffness)}" damping="{_f(p.suspension_damping)}" '
            f'springref="{_f(springref)}"/>',
            '        <inertial pos="0 0 0" mass="0.5" diaginertia="0.001 0.001 0.001"/>',
            f'        <body name="{w}_steer">',
            f'          <joint name="{g.steer_joints[i]}" type="hinge" axis="0 0 1" '
            f'armature="{_f(p.steer_armature)}"{rng}/>',
            f'          <inertial pos="0 0 0" mass="{_f(p.module_mass - 0.5)}" '
            f'diaginertia="{_vec(0.6 * js, 0.6 * js, js)}"/>',
            f'          <body name="{w}_wheel" pos="{_vec(0.0, -g.offset, 0.0)}">',
            f'            <joint name="{g.drive_joints[i]}" type="hinge" axis="0 1 0" '
            f'armature="{_f(p.drive_armature)}"/>',
            f'            <inertial pos="0 0 0" mass="{_f(p.wheel_mass)}" '
            f'diaginertia="{_vec(iw_axle, iw_axle, iw_axle)}"/>',
            f'            <geom name="{w}_wheel" type="sphere" size="{_f(r_sphere)}" '
            'contype="1" conaffinity="1" mass="0"/>',
            '          </body>',
            '        </body>',
            '      </body>',
        ]
    out += ['    </body>', '  </worldbody>', '  <sensor>']
    for w in g.names:
        out += [f'    <{element.format(w=w)} name="{w}_{suffix}"/>'
                for suffix, element, _ in SENSORS]
    out += ['  </sensor>', '</mujoco>', '']
    if not all(math.isfinite(float(v)) for v in g.axes.ravel()):
        raise ValueError('steering axes must be finite')
    return '\n'.join(out)
