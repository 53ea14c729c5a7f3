# Motion-capture measurements, otherwise ideal. Noise: RotorPy's simulated MotionCapture defaults (noise
# densities 0.0005 m, 0.005 m/s, 0.0005 rad, 0.0005 rad/s per sqrt(Hz); per sample sigma = density sqrt(f / 2))
# at f = 100 Hz, the frame rate of its examples: sigma = 7.07 x density. RotorPy models no latency. docs/world.md.
seed: 0
sensors:
  position: {noise_sigma: [0.00354, 0.00354, 0.00354]}
  velocity: {noise_sigma: [0.0354, 0.0354, 0.0354]}
  attitude: {noise_sigma: [0.00354, 0.00354, 0.00354]}
  rates: {noise_sigma: [0.00354, 0.00354, 0.00354]}
