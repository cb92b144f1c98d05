# Scenario: constant speed (300 km/h by default), steady head wind, ideal sensors, lockstep 1 kHz.
# The suspension pair is well damped here (sampled-data pair -0.180 +- 6.320j at C_L = -0.03).
# Run:  maglev run --scenario scenario_constant.yaml [--set speed_kmh=650] [--duration 20]
/**:
  ros__parameters:
    speed_profile: constant
    speed_kmh: 300.0
    gusts: false
    sensor_mode: ideal
    clock_mode: lockstep
    duration: 10.0
    initial_gap_offset: 0.0005
    seed: 0
