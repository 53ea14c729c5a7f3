# Rotor fault (issue 22): one rotor of the rotor-level vehicle loses a fraction of its thrust while hovering at
# 10 m; which controller keeps the hover within 0.5 m, and how fast does it come back? The realistic world
# (docs/world.md) is the spec's; the grid's second world value lays the ideal world's values over it.
#   sitl campaign run campaigns/rotor_fault.yaml --out results/rotor_fault
#   sitl campaign report results/rotor_fault --heatmap scenario.world.rotors.fault.loss,scenario.world.rotors.fault.rotor
name: rotor_fault
description: rotor loss of effectiveness (0-60 %) x rotor x onset x world, PD vs PD+ESO vs PD+ESO robust
case: rotor_loe
controllers: [pd, pd_eso, pd_eso_robust]
samples: 1
seed: 22
world: realistic
fixed:
  fc.allocation.rotor_count: 4                    # CA_ROTOR_COUNT: fc allocates to the four rotors
  fc.attitude: {kp: [196.0, 196.0, 5.0], kd: [28.0, 28.0, 5.0], feedforward: true}   # the realistic loops' gains
  scenario.world.rotors.enabled: true
dimensions:
  scenario.world.rotors.fault.loss: {grid: [0.0, 0.1, 0.2, 0.25, 0.3, 0.4, 0.5, 0.6]}
  scenario.world.rotors.fault.rotor: {grid: [0, 1, 2, 3]}
  scenario.world.rotors.fault.at_s: {grid: [4.0, 5.0, 6.0]}
  scenario.world:
    grid:
      - {}                                        # realistic
      - {sensors: {position: {noise_sigma: [0.0, 0.0, 0.0]}, velocity: {noise_sigma: [0.0, 0.0, 0.0]},
                   attitude: {noise_sigma: [0.0, 0.0, 0.0]}, rates: {noise_sigma: [0.0, 0.0, 0.0]},
                   delay_steps: 0},
         actuators: {tau_s: [0.0, 0.0, 0.0, 0.0]}, wind: {mean_mps: [0.0, 0.0, 0.0], turbulence: none},
         aero: {rotor_drag_xy_kgps: 0.0}, mismatch: {mass_scale: 1.0, inertia_scale: 1.0},
         compute_delay_exchanges: 0, gps: {enabled: false}}   # ideal
