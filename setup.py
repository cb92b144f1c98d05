"""ament_python package definition; also installs the same package with plain pip."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'maglev_ros'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=[PACKAGE, f'{PACKAGE}.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (
            f'share/{PACKAGE}/msg_config',
            sorted(
                glob('msg_config/*.yaml') + glob('msg_config/*.csv') + glob('msg_config/*.xml')
            ),
        ),
        (f'share/{PACKAGE}/launch', sorted(glob('launch/*.py'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='maglev_ros developers',
    maintainer_email='maglev_ros@example.com',
    description='ROS 2 testbed for EMS maglev suspension stability under aerodynamic lift',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'maglev = maglev_ros.cli:main',
            'plant = maglev_ros.ros.nodes.plant_node:main',
            'aero = maglev_ros.ros.nodes.aero_node:main',
            'sensor = maglev_ros.ros.nodes.sensor_node:main',
            'controller = maglev_ros.ros.nodes.controller_node:main',
            'monitor = maglev_ros.ros.nodes.monitor_node:main',
            'recorder = maglev_ros.ros.nodes.recorder_node:main',
            'rerun_bridge = maglev_ros.ros.nodes.rerun_bridge_node:main',
            'composed_loop = maglev_ros.ros.nodes.composed_loop:main',
        ],
    },
)
