r"""
ros2 launch maglev_ros testbed.launch.py -- the testbed graph, equivalent to ``maglev run``.

Same nodes (NODES below; a test checks they match maglev_ros.runner.CORE_NODES), same parameter
file, every node its own process, ``use_sim_time`` in lockstep. When the plant finishes the run
(or stops it because a peer went stale) the whole launch shuts down.

Launch arguments:
  params_file:=FILE   ROS parameter file (default: the package's msg_config/params.yaml)
  scenario:=FILE      a second parameter file applied after params_file (e.g. the shipped
                      msg_config/scenario_ramp_A.yaml); optional
  use_sim_time:=BOOL  true for clock_mode lockstep (default), false for realtime
  record:=PATH.mcap   also start the recorder writing to PATH (optional)
  monitor:=BOOL       start the monitor (default true, as maglev run)
  process_layout:=per_node|composed
                      composed (default, as maglev run): the four loop nodes in one process
                      (composed_loop); per_node: one process per loop node (swap one for hardware)

Examples (after colcon build and sourcing install/setup.bash):
  ros2 launch maglev_ros testbed.launch.py \
      scenario:=$(ros2 pkg prefix maglev_ros)/share/maglev_ros/msg_config/scenario_ramp_A.yaml
  ros2 launch maglev_ros testbed.launch.py params_file:=my_params.yaml record:=runs/a.mcap
Note: ``maglev run`` validates every parameter before starting nodes and merges the files into
one; here each node validates its own parameters at start-up and exits with status 2 on bad input.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    RegisterEventHandler,
    SetEnvironmentVariable,
)
from launch.conditions import IfCondition, UnlessCondition
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node

PACKAGE = 'maglev_ros'
NODES = ('controller', 'sensor', 'aero', 'plant')  # start order: the plant (the clock) last


def generate_launch_description():
    share = get_package_share_directory(PACKAGE)
    default_params = os.path.join(share, 'msg_config', 'params.yaml')
    params_file = LaunchConfiguration('params_file')
    scenario = LaunchConfiguration('scenario')
    use_sim_time = LaunchConfiguration('use_sim_time')
    record = LaunchConfiguration('record')
    monitor = LaunchConfiguration('monitor')
    layout = LaunchConfiguration('process_layout')
    composed = IfCondition(PythonExpression(["'", layout, "' == 'composed'"]))
    per_node = UnlessCondition(PythonExpression(["'", layout, "' == 'composed'"]))
    files = [params_file, scenario]
    actions = [
        DeclareLaunchArgument(
            'params_file', default_value=default_params, description='ROS parameter file'
        ),
        DeclareLaunchArgument(
            'scenario',
            default_value=default_params,
            description='scenario parameter file applied after params_file',
        ),
        DeclareLaunchArgument(
            'use_sim_time', default_value='true', description='true in lockstep mode'
        ),
        DeclareLaunchArgument(
            'record', default_value='', description='MCAP output path (empty: no recorder)'
        ),
        DeclareLaunchArgument(
            'monitor', default_value='true', description='start the monitor node'
        ),
        DeclareLaunchArgument(
            'process_layout', default_value='composed', description='per_node or composed'
        ),
        # as maglev run: the project's Fast DDS profile
        # (50 ms heartbeats) and one BLAS thread per node
        SetEnvironmentVariable(
            'FASTRTPS_DEFAULT_PROFILES_FILE',
            os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE')
            or os.path.join(share, 'msg_config', 'fastdds_profiles.xml'),
        ),
        SetEnvironmentVariable(
            'OPENBLAS_NUM_THREADS', os.environ.get('OPENBLAS_NUM_THREADS', '1')
        ),
        Node(
            package=PACKAGE,
            executable='monitor',
            name='monitor',
            output='screen',
            parameters=[*files, {'use_sim_time': use_sim_time}],
            condition=IfCondition(monitor),
        ),
        Node(
            package=PACKAGE,
            executable='recorder',
            name='recorder',
            output='screen',
            parameters=[
                *files,
                {'use_sim_time': use_sim_time, 'output_path': record, 'params_file': params_file},
            ],
            condition=IfCondition(PythonExpression(["'", record, "' != ''"])),
        ),
    ]
    # the plant waits for these nodes before step 0; with a recorder every publisher also waits
    # for the recorder's subscription before its first message (as maglev run does)
    wait_for = PythonExpression(
        [
            "'controller,sensor,aero' + (',recorder' if '",
            record,
            "' else '')" " + (',monitor' if '",
            monitor,
            "'.lower() == 'true' else '')",
        ]
    )
    loop_params = [*files, {'use_sim_time': use_sim_time, 'wait_for_nodes': wait_for}]
    nodes = {}
    for name in NODES:
        nodes[name] = Node(
            package=PACKAGE,
            executable=name,
            name=name,
            output='screen',
            parameters=loop_params,
            condition=per_node,
        )
        actions.append(nodes[name])
    # composed: one process, four nodes with their own names (no name= here: it would rename all)
    nodes['composed_loop'] = Node(
        package=PACKAGE,
        executable='composed_loop',
        output='screen',
        parameters=loop_params,
        condition=composed,
    )
    actions.append(nodes['composed_loop'])
    for owner in ('plant', 'composed_loop'):  # the process that owns the plant ends the launch
        actions.append(
            RegisterEventHandler(
                OnProcessExit(
                    target_action=nodes[owner],
                    on_exit=[EmitEvent(event=Shutdown(reason='run finished'))],
                )
            )
        )
    return LaunchDescription(actions)
