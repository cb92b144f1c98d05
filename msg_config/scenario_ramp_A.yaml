# Scenario: ramp through critical speed A with upward lift (C_L = -0.03, ka = 50).
# The 1 kHz sampled loop loses stability at v_A,eff = 668.7 km/h (the study's continuous value,
# 721.7 km/h, is for an infinitely fast controller): the gap oscillation (~1 Hz) stops decaying
# there and grows into a limit cycle. 550 -> 720 km/h at 10 km/h/s after 2 s at 550 km/h: 19 s.
# Run:  maglev run --scenario scenario_ramp_A.yaml [--record runs/ramp_A.mcap]
/**:
  ros__parameters:
    lift_coefficient: -0.03
    ka: 50.0
    speed_profile: ramp
    ramp_start_kmh: 550.0
    ramp_end_kmh: 720.0
    ramp_rate_kmh_s: 10.0
    ramp_start_time: 2.0
    duration: 19.0
    gusts: false
    sensor_mode: ideal
    clock_mode: lockstep
    seed: 0
