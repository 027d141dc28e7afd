"""
The physics plant's floor figures: the batched computation against its readable reference.

Oracles: ``floor.reference_step`` (each step written out from MuJoCo's contact list, the
forces and the bodies' com-based velocities) over a run with slip and internal force,
period by period; and closed-form rows of sensor data (a wheel sliding along its heading,
forces that cancel across wheels, a wheel without contact).
"""

import math

from cob_mpc_base.config import default_config
from cob_mpc_base.model.kinematics import inverse_twist
from cob_mpc_base.model.mujoco import MujocoPlant
from cob_mpc_base.model.mujoco.floor import floor_figures, reference_step
import numpy as np
import pytest

CFG = default_config()
G = CFG.geometry


class CheckedPlant(MujocoPlant):
    """A MujocoPlant that also computes every step's figures with the reference."""

    def __init__(self, *a, **kw):
        self.ref_steps = []
        super().__init__(*a, **kw)

    def _substep(self):
        super()._substep()
        if self._measuring:
            self.ref_steps.append(reference_step(
                self.model, self.data, self._wheel_of_geom_l, self._steer_bl,
                self._wheel_bl, self._base, self.g.radius))


def reference_periods(steps, k, h):
    """Return the per-period figures of the reference's steps, as physics_log keys."""
    out = {key: [] for key in ('slip_long_rms', 'slip_long_max', 'slip_lat_rms',
                               'slip_lat_max', 'internal_rms', 'internal_max', 'energy',
                               'energy_internal', 'normal_min', 'normal_max')}
    for p in range(len(steps) // k):
        period = steps[p * k:(p + 1) * k]
        sl = np.array([s[0] for s in period])
        st = np.array([s[1] for s in period])
        fi = np.array([s[2] for s in period])
        fz = np.array([s[4] for s in period])
        out['slip_long_rms'].append(np.sqrt(np.mean(sl ** 2, axis=0)))
        out['slip_long_max'].append(np.abs(sl).max(axis=0))
        out['slip_lat_rms'].append(np.sqrt(np.mean(st ** 2, axis=0)))
        out['slip_lat_max'].append(np.abs(st).max(axis=0))
        out['internal_rms'].append(math.sqrt(fi.mean()))
        out['internal_max'].append(math.sqrt(fi.max()))
        out['energy'].append(h * sum(s[3] for s in period))
        out['energy_internal'].append(h * sum(s[5] for s in period))
        out['normal_min'].append(fz.min())
        out['normal_max'].append(max(fz.max(), 0.0))
    return {key: np.array(v) for key, v in out.items()}


def test_batched_figures_match_the_reference_step_by_step():
    # a turn with one drive off its share: the wheels slip and push against each other;
    # more periods than one flush, so that the chunks are joined too
    wc = inverse_twist(G, 0.3, 0.1, 0.4)
    p = CheckedPlant(G, CFG.limits, dt=0.01, steer=wc.steer)
    periods = 130
    for k in range(periods):
        dr = np.array(wc.drive_rate)
        dr[0] *= 1.0 + 0.3 * math.sin(0.2 * k)
        assert p.command(wc.steer, wc.steer_rate, dr)
        p.advance()
    log = p.physics_log()
    ref = reference_periods(p.ref_steps, p.substeps, p.h)
    assert len(log['t']) == periods
    assert log['internal_rms'].max() > 5.0            # there is something to measure
    assert log['slip_long_max'].max() > 3e-4
    for key, want in ref.items():
        got = log[key]
        assert got.shape == want.shape, key
        scale = max(float(np.abs(want).max()), 1e-9)
        assert np.abs(got - want).max() <= 1e-9 * scale, key


def rows_of(cols, values, width):
    """Return one row of sensor data with ``values[quantity]`` (n, dim) put in place."""
    row = np.zeros(width)
    for key, v in values.items():
        row[cols[key]] = v
    return row


def square_cols(n=4):
    """Return column indices as the plant lays them out (28 per wheel)."""
    base = np.arange(n)[:, None] * 28
    cols = {}
    for key, a in (('heading', 0), ('axle', 3), ('centre', 6), ('linvel', 9), ('angvel', 12),
                   ('force', 16), ('pos', 19), ('normal', 22), ('tangent', 25)):
        cols[key] = base + a + np.arange(3)
    cols['found'] = base[:, 0] + 15
    return cols, 28 * n


def test_closed_form_rows():
    cols, width = square_cols()
    corners = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
    r = 0.1
    centre = np.c_[corners, np.full(4, r)]
    pos = np.c_[corners, np.zeros(4)]
    heading = np.tile([1.0, 0.0, 0.0], (4, 1))
    axle = np.tile([0.0, 1.0, 0.0], (4, 1))
    normal = np.tile([0.0, 0.0, 1.0], (4, 1))
    tangent = np.tile([1.0, 0.0, 0.0], (4, 1))        # t2 = n x t1 = +y
    # wheel 0 slides at 2 mm/s along its heading; the others roll (the contact point of a
    # wheel rolling at w about its axle is at rest: v = w r along the heading)
    w = 3.0
    linvel = np.tile([w * r, 0.0, 0.0], (4, 1))
    linvel[0, 0] += 0.002
    angvel = np.tile([0.0, w, 0.0], (4, 1))
    # horizontal forces pointing to the centre, 10 N each (they cancel), 100 N loads;
    # force in the contact frame: (normal, along t1 = x, along t2 = y)
    inward = -corners / np.linalg.norm(corners, axis=1)[:, None] * 10.0
    force = np.c_[np.full(4, 100.0), inward[:, 0], inward[:, 1]]
    found = np.ones(4)
    values = {'heading': heading, 'axle': axle, 'centre': centre, 'pos': pos,
              'normal': normal, 'tangent': tangent, 'linvel': linvel, 'angvel': angvel,
              'force': force, 'found': found}
    k, h = 2, 0.001
    rows = np.array([rows_of(cols, values, width)] * k)
    fig = floor_figures(rows, cols, k, h, r)
    assert fig['slip_long_rms'][0] == pytest.approx([0.002, 0.0, 0.0, 0.0], abs=1e-12)
    assert fig['slip_lat_max'][0] == pytest.approx([0.0] * 4, abs=1e-12)
    assert fig['internal_rms'][0] == pytest.approx(10.0)      # all of it cancels
    assert fig['normal_min'][0] == pytest.approx(100.0)
    # friction work on the sliding contact: -F . u = -(inward x of wheel 0) * 2 mm/s
    assert fig['energy'][0] == pytest.approx(-k * h * inward[0, 0] * 0.002)
    assert fig['energy_internal'][0] == pytest.approx(fig['energy'][0])   # no net force
    # the same 10 N along x on every wheel: all of it moves the base, none is internal
    values['force'] = np.tile([100.0, 10.0, 0.0], (4, 1))
    par = floor_figures(np.array([rows_of(cols, values, width)] * k), cols, k, h, r)
    assert par['internal_rms'][0] == pytest.approx(0.0, abs=1e-12)
    assert par['energy_internal'][0] == pytest.approx(0.0, abs=1e-15)
    assert par['energy'][0] == pytest.approx(-k * h * 10.0 * 0.002)
    values['force'] = force
    # wheel 3 off the floor: no force, its lowest rim point stands for the contact point;
    # the three left are not balanced, so less than all of it is internal, and the
    # smallest load is 0
    values['found'] = np.array([1.0, 1.0, 1.0, 0.0])
    values['pos'] = pos + [0.0, 0.0, 0.5]              # ignored without contact
    rows = np.array([rows_of(cols, values, width)] * k)
    off = floor_figures(rows, cols, k, h, r)
    assert off['normal_min'][0] == 0.0
    assert 0.0 < off['internal_rms'][0] < 10.0
    assert off['slip_long_rms'][0][3] == pytest.approx(0.0, abs=1e-12)   # rim point rolls
