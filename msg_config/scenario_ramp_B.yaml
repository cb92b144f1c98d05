# Scenario: ramp through critical speed B with downward lift (C_L = +0.03).
# v_B = 1868.4 km/h at any control rate (at lambda = 0 sampling and delay change nothing): past it
# the real root crosses zero and the gap runs away monotonically (into the rail or the stop).
# 1750 -> 1950 km/h at 20 km/h/s after 2 s at 1750 km/h: 12 s.
# Run:  maglev run --scenario scenario_ramp_B.yaml [--record runs/ramp_B.mcap]
/**:
  ros__parameters:
    lift_coefficient: 0.03
    speed_profile: ramp
    ramp_start_kmh: 1750.0
    ramp_end_kmh: 1950.0
    ramp_rate_kmh_s: 20.0
    ramp_start_time: 2.0
    duration: 12.0
    gusts: false
    sensor_mode: ideal
    clock_mode: lockstep
    seed: 0
