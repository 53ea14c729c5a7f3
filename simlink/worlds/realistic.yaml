# The realistic world of issue 8 (docs/world.md: each value and its source):
seed: 1
sensors:
  position: {noise_sigma: [0.005, 0.005, 0.005]}       # m: a good RTK + IMU fix (the issue's floor)
  velocity: {noise_sigma: [0.02, 0.02, 0.02]}          # m/s
  attitude: {noise_sigma: [0.002, 0.002, 0.002]}       # rad
  rates: {noise_sigma: [0.0195, 0.0195, 0.0195]}       # rad/s: PX4 SITL IIM-42653 gyro at 500 Hz
  delay_steps: 5                                       # physics steps (1 ms each): 5 ms
actuators:
  tau_s: [0.025, 0.025, 0.025, 0.025]                  # s: PX4 x500 Gazebo motor timeConstantDown
wind:
  mean_mps: [5.0, 0.0, 0.0]                            # m/s ENU: 5 m/s from the west
  turbulence: light                                    # MIL-F-8785C low altitude, W20 = 15 kt
  altitude_m: 10.0
aero:
  rotor_drag_xy_kgps: 0.178                            # kg/s: x500 rotors' drag at this vehicle's hover speed
  rotor_drag_z_kgps: 0.0
mismatch:
  mass_scale: 1.1
  inertia_scale: 1.1
  drag_scale: 1.0
compute_delay_exchanges: 1
gps: {enabled: true, fix_type: 6}                      # the RTK receiver: HIL_GPS at 10 Hz, the sensors' noise
