"""
ros_params: node parameters declared from the schema, validated on change (in-process rclpy node).

About 2 s wall.
"""

from __future__ import annotations

import math

from maglev_ros import params
from maglev_ros.io import topics as T
from maglev_ros.ros import qos, ros_params
import pytest
from rclpy.parameter import Parameter


@pytest.fixture
def node(ros_env, monkeypatch):
    import rclpy

    for k in ('FASTDDS_BUILTIN_TRANSPORTS', 'ROS_DOMAIN_ID'):
        monkeypatch.setenv(k, ros_env[k])
    rclpy.init()
    n = rclpy.create_node('ros_params_test')
    try:
        yield n
    finally:
        n.destroy_node()
        rclpy.try_shutdown()


def test_descriptors_follow_the_schema(node):
    values = ros_params.declare(node, params.SCHEMA)
    assert values == params.defaults()
    for name, p in params.SCHEMA.items():
        d = node.describe_parameter(name)
        assert p.description in d.description
        if p.unit:
            assert f'[{p.unit}]' in d.description
        assert d.read_only == (name in ros_params.READ_ONLY)
        if p.kind is float and p.low is not None:
            assert d.floating_point_range[0].from_value == pytest.approx(p.low)
            assert d.floating_point_range[0].to_value == (
                math.inf if p.high is None else pytest.approx(p.high)
            )
        if p.kind is int and p.low is not None:
            assert d.integer_range[0].from_value == int(p.low)
    assert node.describe_parameter('control_rate').read_only


def test_bad_change_rejected_with_schema_message(node):
    ros_params.declare(node, ['kp', 'mass', 'voltage_limit', 'lift_coefficient', 'bias_mode'])
    # outside the descriptor's range: rclpy rejects it before the callback runs (its own message)
    result = node.set_parameters([Parameter('kp', Parameter.Type.DOUBLE, -1.0)])[0]
    assert not result.successful and 'kp' in result.reason
    # an open bound (voltage_limit > 0; ROS ranges are closed): the schema's one-line message
    result = node.set_parameters([Parameter('voltage_limit', Parameter.Type.DOUBLE, 0.0)])[0]
    with pytest.raises(params.ConfigError) as exc:
        params.validate_value('voltage_limit', 0.0)
    assert not result.successful and result.reason == str(exc.value)
    assert node.set_parameters([Parameter('kp', Parameter.Type.DOUBLE, 25000.0)])[0].successful
    assert node.set_parameters([Parameter('lift_coefficient', Parameter.Type.INTEGER, 0)])[
        0
    ].successful
    assert ros_params.read(node, ['kp', 'lift_coefficient']) == {
        'kp': 25000.0,
        'lift_coefficient': 0.0,
    }


def test_qos_profiles_named_for_every_topic():
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    assert set(qos.TOPIC_QOS) == set(T.TOPIC_TYPES)
    for t in (T.PLANT_STATE, T.AERO_STATE, T.SENSOR_MEASUREMENT, T.CONTROLLER_COMMAND):
        p = qos.qos_for_topic(t)
        assert p.reliability == ReliabilityPolicy.RELIABLE and p.depth >= 1000  # >= 1 s at 1 kHz
    assert qos.LATCHED.durability == DurabilityPolicy.TRANSIENT_LOCAL and qos.LATCHED.depth == 1
    assert qos.recorder_qos(T.PLANT_STATE) is qos.LOCKSTEP


def test_read_only_parameter_cannot_change(node):
    ros_params.declare(node, ['mass', 'control_rate'])
    result = node.set_parameters([Parameter('control_rate', Parameter.Type.DOUBLE, 500.0)])[0]
    assert not result.successful and 'read-only' in result.reason
