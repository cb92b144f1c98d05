"""
The parameter schema, ROS-format YAML loading and ``--set`` parsing (maglev_ros.params).

Every bad-input class must raise ConfigError with one line naming the key, the value and what
is allowed. Wall time: well under 1 s.
"""

from __future__ import annotations

import math

from maglev_ros import params
from maglev_ros.params import (
    ConfigError,
    load_config,
    load_yaml,
    parse_assignment,
    SCHEMA,
    validate_value,
)
import pytest
import yaml

# docs/model.md section 5 (the study's Table 1)
SPEC_DEFAULTS = {
    'mass': 2.1e4,
    'gravity': 9.8,
    'turns': 320,
    'pole_area': 2.0,
    'resistance': 10.0,
    'nominal_gap': 0.01,
    'vacuum_permeability': 4e-7 * math.pi,
    'air_density': 1.225,
    'reference_area': 10.0,
    'wind_speed': 10.7,
    'kp': 2.0e4,
    'kd': 500.0,
    'ka': 50.0,
}
SET_NAMES = (
    'kp kd ka lift_coefficient mass turns pole_area resistance nominal_gap gravity air_density '
    'reference_area wind_speed control_rate control_delay_steps'
).split()


def write(tmp_path, text, name='p.yaml'):
    path = tmp_path / name
    path.write_text(text)
    return path


def ros_yaml(**values):
    return yaml.safe_dump({'/**': {'ros__parameters': values}})


# --- schema --------------------------------------------------------------------------------------


@pytest.mark.parametrize('key, value', sorted(SPEC_DEFAULTS.items()))
def test_defaults_are_spec_section5(key, value):
    assert SCHEMA[key].default == pytest.approx(value, rel=1e-12)


def test_loop_defaults():
    assert SCHEMA['control_rate'].default == 1000.0 and SCHEMA['control_delay_steps'].default == 0
    assert SCHEMA['lift_coefficient'].default < 0  # upward lift by default
    assert isinstance(SCHEMA['turns'].default, int) and isinstance(
        SCHEMA['control_delay_steps'].default, int
    )


@pytest.mark.parametrize('name', list(SCHEMA))
def test_every_default_validates_and_documents_itself(name):
    p = SCHEMA[name]
    assert validate_value(name, p.default) == p.default
    assert p.description and p.allowed()


@pytest.mark.parametrize('name', SET_NAMES)
def test_set_names_exist_and_are_physics_keys(name):
    assert name in SCHEMA and name in params.PHYSICS_KEYS


def test_shipped_params_yaml_equals_the_schema_defaults():
    shipped = load_yaml(params.config_dir() / 'params.yaml')
    assert shipped
    for key, value in shipped.items():
        assert value == pytest.approx(SCHEMA[key].default, rel=1e-12), key
    assert load_config() == {**params.defaults(), **shipped}


# --- good input ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    'key, text, expected',
    [
        ('kp', '25000', 25000.0),
        ('kp', ' 2.5e4 ', 25000.0),
        ('lift_coefficient', '-0.06', -0.06),
        ('turns', '400', 400),
        ('turns', '400.0', 400),
        ('control_delay_steps', '2', 2),
        ('unipolar_current', 'false', False),
        ('unipolar_current', 'On', True),
        ('clock_mode', 'realtime', 'realtime'),
    ],
)
def test_parse_assignment_coerces(key, text, expected):
    k, v = parse_assignment(f'{key}={text}')
    assert k == key and v == expected and type(v) is type(expected)


def test_numbers_accept_numpy_scalars():
    np = pytest.importorskip('numpy')
    assert validate_value('kp', np.float64(3.0)) == 3.0
    assert validate_value('turns', np.int64(10)) == 10


def test_load_config_layers_in_order(tmp_path):
    config = write(tmp_path, ros_yaml(kp=21000.0, kd=600.0), 'config.yaml')
    scenario = write(tmp_path, ros_yaml(kd=700.0, ka=60.0), 'scenario.yaml')
    values = load_config(config, scenario, ['ka=70'])
    assert (values['kp'], values['kd'], values['ka']) == (21000.0, 700.0, 70.0)
    assert values['mass'] == SCHEMA['mass'].default
    assert set(values) == set(SCHEMA)
    assert load_config(overrides={'kp': '1e4'}, keys=['kp', 'kd']) == {'kp': 1e4, 'kd': 500.0}


def test_node_sections_merge_and_use_sim_time_is_ignored(tmp_path):
    text = (
        '/**:\n  ros__parameters:\n    kp: 1.0\n    use_sim_time: true\n'
        '/controller:\n  ros__parameters:\n    kd: 2.0\n'
    )
    assert load_yaml(write(tmp_path, text)) == {'kp': 1.0, 'kd': 2.0}


def test_dump_ros_yaml_round_trip(tmp_path):
    values = load_config(overrides=['kp=12345', 'unipolar_current=false'])
    path = write(tmp_path, params.dump_ros_yaml(values))
    assert load_yaml(path) == values


def test_resolve_shipped_config_by_name():
    assert params.resolve_config_path('params') == params.config_dir() / 'params.yaml'


def test_config_dir_env_override(tmp_path, monkeypatch):
    write(tmp_path, ros_yaml(kp=1.0), 'params.yaml')
    monkeypatch.setenv('MAGLEV_CONFIG_DIR', str(tmp_path))
    assert params.config_dir() == tmp_path
    assert load_config()['kp'] == 1.0


def test_unit_conversions():
    assert params.kmh_to_ms(360.0) == pytest.approx(100.0)
    assert params.ms_to_kmh(100.0) == pytest.approx(360.0)


# --- bad input: one line naming key, value and what is allowed -----------------------------------


def one_line(exc: pytest.ExceptionInfo) -> str:
    text = str(exc.value)
    assert '\n' not in text and text
    return text


@pytest.mark.parametrize(
    'key, value, allowed',
    [
        ('mass', '0', '> 0'),
        ('mass', '-5', '> 0'),
        ('nominal_gap', '0', '> 0'),
        ('nominal_gap', '0.5', '<= 0.1'),
        ('turns', '0', '>= 1'),
        ('turns', '10.5', 'an integer'),
        ('resistance', '-1', '> 0'),
        ('pole_area', '0', '> 0'),
        ('gravity', '0', '> 0'),
        ('air_density', '-1', '>= 0'),
        ('reference_area', '-1', '>= 0'),
        ('wind_speed', '1000', '<= 100'),
        ('lift_coefficient', '2', '<= 1'),
        ('kp', '-1', '>= 0'),
        ('kd', '-1', '>= 0'),
        ('ka', '-1', '>= 0'),
        ('control_rate', '0', '>= 1'),
        ('control_rate', '1e7', '<= 1e+06'),
        ('control_delay_steps', '-1', '>= 0'),
        ('control_delay_steps', '1.5', 'an integer'),
        ('contact_gap', '0', '> 0'),
    ],
)
def test_out_of_range(key, value, allowed):
    with pytest.raises(ConfigError) as exc:
        parse_assignment(f'{key}={value}')
    text = one_line(exc)
    assert f"'{key}'" in text and repr(value) in text and allowed in text


@pytest.mark.parametrize('value', ['abc', '', 'nan', 'inf', '-inf', '1,5', '0x10'])
def test_not_a_number(value):
    with pytest.raises(ConfigError) as exc:
        parse_assignment(f'kp={value}')
    text = one_line(exc)
    assert "'kp'" in text and repr(value) in text and 'a number >= 0' in text


@pytest.mark.parametrize(
    'key, value',
    [
        ('kp', True),
        ('kp', None),
        ('kp', [1, 2]),
        ('kp', {'a': 1}),
        ('unipolar_current', 'maybe'),
        ('unipolar_current', 3),
        ('clock_mode', 'fast'),
        ('clock_mode', 1),
        ('turns', float('nan')),
    ],
)
def test_wrong_type(key, value):
    with pytest.raises(ConfigError) as exc:
        validate_value(key, value)
    text = one_line(exc)
    assert f"'{key}'" in text and 'allowed:' in text


def test_unknown_key_names_it_and_suggests():
    with pytest.raises(ConfigError) as exc:
        parse_assignment('kpp=1')
    text = one_line(exc)
    assert "unknown parameter 'kpp'" in text and "did you mean 'kp'" in text


@pytest.mark.parametrize('text', ['kp', '=5', ' =5', 'kp:5', ''])
def test_bad_set_syntax(text):
    with pytest.raises(ConfigError) as exc:
        parse_assignment(text)
    msg = one_line(exc)
    assert 'NAME=VALUE' in msg or 'unknown parameter' in msg


def test_bad_set_syntax_names_the_text():
    with pytest.raises(ConfigError, match=r"invalid --set 'kp': expected NAME=VALUE"):
        parse_assignment('kp')


def test_missing_yaml(tmp_path):
    with pytest.raises(ConfigError) as exc:
        load_config(tmp_path / 'nope.yaml')
    assert 'nope.yaml' in one_line(exc) and 'not found' in str(exc.value)


def test_missing_scenario_by_name():
    with pytest.raises(ConfigError, match="'no_such_scenario' not found"):
        load_config(scenario='no_such_scenario')


@pytest.mark.parametrize(
    'text, match',
    [
        ('/**:\n  ros__parameters:\n    kp: [1, 2\n', 'not valid YAML at line'),
        ('/**: {ros__parameters: {kp: 1}\n', 'not valid YAML'),
        ('kp: 1\n', 'must be a ROS parameter file'),  # flat, no /** section
        ('/**:\n  kp: 1\n', "section '/\\*\\*' is not"),  # no ros__parameters
        ('/**:\n  ros__parameters: 5\n', 'must be a ROS parameter file'),
        ('- 1\n- 2\n', 'must be a ROS parameter file'),
        ('', 'must be a ROS parameter file'),
    ],
)
def test_malformed_yaml(tmp_path, text, match):
    with pytest.raises(ConfigError, match=match) as exc:
        load_yaml(write(tmp_path, text))
    one_line(exc)


def test_bad_value_in_yaml_names_file_key_value(tmp_path):
    path = write(tmp_path, ros_yaml(mass=-3.0))
    with pytest.raises(ConfigError) as exc:
        load_yaml(path)
    text = one_line(exc)
    assert str(path) in text and "'mass'" in text and '-3.0' in text and '> 0' in text


def test_unknown_key_in_yaml(tmp_path):
    with pytest.raises(ConfigError, match=r"unknown parameter 'masss'.*did you mean 'mass'"):
        load_yaml(write(tmp_path, ros_yaml(masss=1.0)))


def test_binary_and_directory_configs(tmp_path):
    binary = tmp_path / 'b.yaml'
    binary.write_bytes(b'\xff\xfe\x00\x81garbage')
    with pytest.raises(ConfigError, match='not a text'):
        load_yaml(binary)
    with pytest.raises(ConfigError, match='cannot be read'):
        load_yaml(tmp_path)
