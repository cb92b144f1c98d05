# Default parameters of the testbed, ROS parameter-file format (usable with --params-file).
# Physical values are the study's Table 1 (docs/model.md section 5). SI units; see
# maglev_ros/params.py for units and allowed ranges of every key.
/**:
  ros__parameters:
    # magnet, rail, vehicle
    mass: 21000.0             # kg
    gravity: 9.8              # m/s^2 (the study's tables reproduce with 9.8)
    turns: 320
    pole_area: 2.0            # m^2
    resistance: 10.0          # ohm
    nominal_gap: 0.01         # m
    air_density: 1.225        # kg/m^3
    reference_area: 10.0      # m^2
    wind_speed: 10.7          # m/s, steady head wind U
    lift_coefficient: -0.03   # negative = upward lift
    # controller
    kp: 20000.0
    kd: 500.0
    ka: 50.0
    # sampled loop
    control_rate: 1000.0      # Hz
    control_delay_steps: 0
