"""maglev_ros: a ROS 2 testbed for EMS maglev suspension stability under aerodynamic lift."""

__version__ = '0.1.0'
