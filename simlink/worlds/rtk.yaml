# RTK-GNSS + IMU fusion measurements, otherwise ideal. docs/world.md gives each source:
# position: u-blox ZED-F9P RTK fix 0.01 m CEP horizontal -> sigma = CEP / 1.1774 = 0.0085 m; vertical 2x (assumed);
# velocity: ZED-F9P velocity accuracy 0.05 m/s; rates: PX4 SITL's IMU model (IIM-42653) gyro noise density
# 8.727e-4 rad/s/sqrt(Hz), sigma = density sqrt(500 Hz) = 0.0195 rad/s; attitude 2 mrad (an EKF's tilt
# noise, chosen); delay 5 ms (chosen: the fused estimate's latency, not the raw GNSS 120 ms PX4 SITL models).
seed: 0
sensors:
  position: {noise_sigma: [0.0085, 0.0085, 0.017]}
  velocity: {noise_sigma: [0.05, 0.05, 0.05]}
  attitude: {noise_sigma: [0.002, 0.002, 0.002]}
  rates: {noise_sigma: [0.0195, 0.0195, 0.0195]}
  delay_steps: 5
# The receiver (simlink.world.gps): RTK fixed, its noise the position / velocity sensors' (eph = 100 sigma cm: 1).
gps: {enabled: true, fix_type: 6}
