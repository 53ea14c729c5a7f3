# Every world model on (tests: determinism, bit identity at any speed, SITL against in-process).
seed: 11
sensors:
  position: {noise_sigma: [0.005, 0.005, 0.008], bias: [0.01, -0.01, 0.0], bias_walk_sigma: [0.001, 0.001, 0.001]}
  velocity: {noise_sigma: [0.02, 0.02, 0.02]}
  attitude: {noise_sigma: [0.002, 0.002, 0.002], bias_walk_sigma: [0.0001, 0.0001, 0.0001]}
  rates: {noise_sigma: [0.0195, 0.0195, 0.0195]}
  delay_steps: 5
  dropout_prob: 0.05
actuators:
  tau_s: [0.025, 0.02, 0.02, 0.03]
  rate_limit_per_s: [20.0, 500.0, 500.0, 500.0]
wind: {mean_mps: [5.0, 1.0, 0.0], turbulence: light, altitude_m: 10.0}
aero: {rotor_drag_xy_kgps: 0.178, rotor_drag_z_kgps: 0.02}
mismatch: {mass_scale: 1.1, inertia_scale: 1.1, drag_scale: 1.5}
compute_delay_exchanges: 1
