# Where does the ESO stop helping? Position-sensor noise x the observer's bandwidth x controller, under a z gust
# of random strength. The bandwidth is that of the linear ESO (fc.observer.bandwidth_radps, per channel x y z
# roll pitch yaw: beta = 3w, 3w^2, w^3; Table 3's fal gains sit between w = 20 and 35 rad/s), swept in the three
# translational channels (the attitude channels keep Table 3's fal observer): a faster observer rejects the gust
# sooner and passes more of the measurement noise on to the disturbance estimate, and so to the thrust.
#   sitl campaign run campaigns/eso_noise.yaml --out results/eso_noise
#   sitl campaign report results/eso_noise --heatmap scenario.world.sensors.position.noise_sigma,fc.observer.bandwidth_radps
name: eso_noise
description: position noise x linear-ESO bandwidth x controller (PD, PD+ESO), z gust
case: z_gust
controllers: [pd, pd_eso]
samples: 10                      # gust amplitudes, each flown at every noise level, bandwidth and controller
seed: 9
dimensions:
  scenario.world.sensors.position.noise_sigma: {grid: [[0.0, 0.0, 0.0], [0.001, 0.001, 0.001],
                                                       [0.003, 0.003, 0.003], [0.01, 0.01, 0.01]]}   # m, per sample
  fc.observer.bandwidth_radps: {grid: [[10.0, 10.0, 10.0, 0.0, 0.0, 0.0], [20.0, 20.0, 20.0, 0.0, 0.0, 0.0],
                                       [40.0, 40.0, 40.0, 0.0, 0.0, 0.0], [80.0, 80.0, 80.0, 0.0, 0.0, 0.0]]}
  scenario.disturbance[0].amplitude: {uniform: [1.0, 6.0]}
