"""
The project's Fast DDS profile: what it sets, and that every run gets it.

``msg_config/fastdds_profiles.xml`` makes reliable writers heartbeat every 50 ms instead of
Fast DDS's 3 s (the 3 s default stalled the realtime loop for 25-65 ms every 3 s:
docs/testbed.md, "Real time"). The runner points ``FASTRTPS_DEFAULT_PROFILES_FILE`` at it
unless the user chose a profile; the launch file does the same; colcon installs it.
"""

from pathlib import Path
import xml.etree.ElementTree as ElementTree

from maglev_ros import params
from maglev_ros import runner
import pytest

REPO = Path(__file__).resolve().parent.parent
PROFILE = REPO / 'msg_config' / 'fastdds_profiles.xml'
NS = {'f': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}


def test_profile_sets_only_a_50_ms_heartbeat_for_every_writer():
    root = ElementTree.parse(PROFILE).getroot()
    writers = root.findall('f:data_writer', NS)
    assert len(writers) == 1 and writers[0].get('is_default_profile') == 'true'
    period = writers[0].find('f:times/f:heartbeatPeriod', NS)
    seconds = int(period.find('f:sec', NS).text) + int(period.find('f:nanosec', NS).text) * 1e-9
    assert seconds == pytest.approx(0.05)
    # transports stay as FASTDDS_BUILTIN_TRANSPORTS says: no participant or transport section
    assert (
        root.findall('f:participant', NS) == []
        and root.findall('f:transport_descriptors', NS) == []
    )


@pytest.mark.parametrize(
    'user_env',
    [
        {},
        {'FASTRTPS_DEFAULT_PROFILES_FILE': '/mine.xml'},
        {'FASTDDS_DEFAULT_PROFILES_FILE': '/mine.xml'},
    ],
)
def test_runner_sets_the_profile_unless_the_user_has_one(user_env):
    base = {'PATH': '/usr/bin', **user_env}
    env = runner.ros_env(base=base)
    if user_env:
        assert env.get('FASTRTPS_DEFAULT_PROFILES_FILE', '') in ('', '/mine.xml')
        for key, value in user_env.items():
            assert env[key] == value
    else:
        assert Path(env['FASTRTPS_DEFAULT_PROFILES_FILE']) == params.config_dir() / PROFILE.name
    assert env['FASTDDS_BUILTIN_TRANSPORTS'] == 'SHM' and env['OPENBLAS_NUM_THREADS'] == '1'


def test_profile_is_installed_and_used_by_the_launch_file():
    assert "glob('msg_config/*.xml')" in (REPO / 'setup.py').read_text()
    launch = (REPO / 'launch' / 'testbed.launch.py').read_text()
    assert 'FASTRTPS_DEFAULT_PROFILES_FILE' in launch and PROFILE.name in launch
