"""
Parameter validation: a bad value raises ParamError naming the key and the rule.

The settings objects are the table's sections: one field per parameter, the same default.
"""

import dataclasses
import math

from cob_mpc_base.config import (Config, config_from_dict, CONFIG_SCALARS, default_config,
                                 default_config_path, load_config, MpcSettings, ParamError,
                                 PARAMS, PfSettings, read_param_file, RhoFilter)
import pytest


def raises_on(values, key, rule_part):
    with pytest.raises(ParamError) as e:
        config_from_dict(values)
    assert e.value.key == key
    assert rule_part in e.value.rule
    assert repr(key) in str(e.value) and rule_part in str(e.value)
    return e.value


def test_cob3_yaml_loads_with_the_robot_numbers():
    cfg = load_config(default_config_path())
    g = cfg.geometry
    assert g.names == ('fl', 'bl', 'br', 'fr')
    assert g.axes.tolist() == [[0.235, 0.185], [-0.235, 0.185], [-0.235, -0.185],
                               [0.235, -0.185]]
    assert g.radius == 0.075 and g.offset == 0.022 and g.coupling == 0.5
    assert g.d_max == pytest.approx(math.hypot(0.235, 0.185))          # 0.299 m
    assert g.f == pytest.approx(-0.5 + 0.022 / 0.075)
    assert (cfg.limits.steer_rate, cfg.limits.drive_rate) == (24.4, 12.267)
    assert (cfg.limits.steer_acc, cfg.limits.drive_acc) == (120.0, 25.0)
    assert cfg.period == 0.02 and cfg.cmd_vel_timeout == 0.2 and cfg.controller == 'mpc_route'
    assert g.joint_names[:4] == ['fl_caster_rotation_joint', 'bl_caster_rotation_joint',
                                 'br_caster_rotation_joint', 'fr_caster_rotation_joint']
    # every key of the file is a known parameter of the table (or the plant's own)
    names = {p.name for p in PARAMS}
    assert set(read_param_file(default_config_path())) - names == set()
    assert set(read_param_file(default_config_path(), 'mock_plant')) - names == \
        {'rate', 'transport_delay'}


def test_negative_or_zero_radius():
    raises_on({'wheel_radius': -0.075}, 'wheel_radius', '> 0')
    raises_on({'wheel_radius': 0.0}, 'wheel_radius', '> 0')


def test_fewer_than_three_wheels():
    two = {'wheel_names': ['l', 'r'], 'steer_joints': ['ls', 'rs'],
           'drive_joints': ['ld', 'rd'], 'wheel_x': [0.0, 0.0], 'wheel_y': [0.2, -0.2],
           'steer_lower': [-1e9] * 2, 'steer_upper': [1e9] * 2}
    raises_on(two, 'wheel_names', 'at least 3')
    three = dict(two, wheel_names=['a', 'b', 'c'], steer_joints=['as', 'bs', 'cs'],
                 drive_joints=['ad', 'bd', 'cd'], wheel_x=[0.2, -0.1, -0.1],
                 wheel_y=[0.0, 0.17, -0.17], steer_lower=[-1e9] * 3, steer_upper=[1e9] * 3)
    assert config_from_dict(three).geometry.n == 3


@pytest.mark.parametrize('key', ['max_steer_rate', 'max_drive_rate', 'max_steer_acc',
                                 'max_drive_acc'])
@pytest.mark.parametrize('value', [math.inf, -math.inf, math.nan])
def test_non_finite_limit(key, value):
    raises_on({key: value}, key, 'finite')


def test_non_positive_limit():
    raises_on({'max_steer_rate': 0.0}, 'max_steer_rate', '> 0')
    raises_on({'max_drive_acc': -1.0}, 'max_drive_acc', '> 0')


def test_unknown_controller_name():
    e = raises_on({'controller': 'lqr'}, 'controller', 'must be one of')
    for name in ('mpc', 'mpc_route', 'mpc_paper', 'pf'):
        assert name in e.rule
    for name in ('mpc', 'mpc_route', 'mpc_paper', 'pf'):
        assert config_from_dict({'controller': name}).controller == name


def test_unknown_key_is_named():
    raises_on({'mpc.horizn': 16}, 'mpc.horizn', 'not a known parameter')
    # nodes pass their own keys with strict=False
    assert config_from_dict({'topic_prefix': 'x'}, strict=False).controller == 'mpc_route'


def test_other_rules_name_their_key():
    raises_on({'wheel_x': [0.2, -0.2, 0.1]}, 'wheel_x', 'one entry per wheel')
    raises_on({'mpc.horizon': 1}, 'mpc.horizon', '>= 2')
    raises_on({'mpc.horizon': 2.5}, 'mpc.horizon', 'integer')
    raises_on({'period': 'fast'}, 'period', 'number')
    at_origin = {'wheel_x': [0.0, -0.235, -0.235, 0.235],
                 'wheel_y': [0.0, 0.185, -0.185, -0.185]}
    raises_on(at_origin, 'wheel_x', 'base origin')
    raises_on({'steer_lower': [-1.0] * 4, 'steer_upper': [1.0] * 4}, 'steer_upper', '2*pi')
    raises_on({'mpc.solver': 'newton'}, 'mpc.solver', 'must be one of')
    raises_on({'wheel_y': [0.185, 0.185, math.nan, -0.185]}, 'wheel_y', 'finite')


def test_yaml_file_with_a_bad_value_names_the_key(tmp_path):
    path = tmp_path / 'bad.yaml'
    path.write_text('/**:\n  ros__parameters:\n    wheel_radius: -1.0\n'
                    'mpc_controller:\n  ros__parameters:\n    mpc:\n      horizon: 16\n')
    with pytest.raises(ParamError) as e:
        load_config(str(path))
    assert e.value.key == 'wheel_radius'
    path.write_text('mpc_controller:\n  ros__parameters:\n    mpc:\n      r0: .nan\n')
    with pytest.raises(ParamError) as e:
        load_config(str(path))
    assert e.value.key == 'mpc.r0' and 'finite' in e.value.rule


def test_replace_validates_and_keeps_the_rest():
    cfg = default_config()
    c2 = cfg.replace(controller='pf', **{'mpc.horizon': 20})
    assert c2.controller == 'pf' and c2.mpc.horizon == 20
    assert c2.geometry.d_max == cfg.geometry.d_max
    with pytest.raises(ParamError):
        cfg.replace(**{'pf.v_max': -1.0})
    assert cfg.controller == 'mpc_route' and cfg.mpc.horizon == 16  # unchanged


def test_settings_objects_are_the_sections_of_the_table():
    for cls, prefix in ((MpcSettings, 'mpc.'), (PfSettings, 'pf.'), (RhoFilter, 'rho_filter.')):
        section = [p for p in PARAMS if p.name.startswith(prefix)]
        fields = dataclasses.fields(cls)
        assert [prefix + f.name for f in fields] == [p.name for p in section]
        assert [f.default for f in fields] == [p.default for p in section]
        assert [f.type for f in fields] == [type(p.default) for p in section]
    cfg = default_config()
    by_name = {p.name: p for p in PARAMS}
    for name in CONFIG_SCALARS:
        assert getattr(cfg, name) == by_name[name].default
        assert getattr(Config, name) == by_name[name].default


def test_config_is_built_by_keyword():
    cfg = default_config()
    with pytest.raises(TypeError):
        Config(cfg.geometry, cfg.limits)
    c2 = Config(geometry=cfg.geometry, limits=cfg.limits)
    assert c2.mpc == MpcSettings() and c2.controller == 'mpc_route' and c2.period == 0.02
