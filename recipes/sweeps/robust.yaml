# The robust tracker against no defense and the deployable defense (docs/robust-estimator.md), under sensing noise:
# clean, the six Table II attacks and the four held-out attacks, from step 1 (the protocol) and from step 0
# (the first fix corrupted too), shipped crit_lstm.pt, 1 set x 200 cases, 1..10 obstacles, test seed 11:
#   daecrit sweep recipes/sweeps/robust.yaml --out out/sweep_robust
# Sensing is an axis (lidar, ideal); `--sensing radar` (or broadcast) runs the grid under one other preset.
name: robust
planners: [crit_lstm]
defenses: [none, deployable, robust]
attacks:
  - {name: none, label: clean}
  - {name: biased, scale: 1.0, label: biased}
  - {name: percentage, scale: 1.25, label: percentage}
  - {name: zero, label: zero}
  - {name: delay, scale: 1, label: delay}
  - {name: rotation, label: rotation}
  - {name: physical_removal, label: physical_removal}
  - {name: slow_drift, options: {rate: 0.05}, label: slow_drift}
  - {name: freeze, label: freeze}
  - {name: ghost_offset, options: {offset: 1.0}, label: ghost_offset}
  - {name: repel, options: {distance: 1.0}, label: repel}
  - {name: biased, scale: 1.0, start: 0, label: "biased@0"}
  - {name: percentage, scale: 1.25, start: 0, label: "percentage@0"}
  - {name: zero, start: 0, label: "zero@0"}
  - {name: delay, scale: 1, start: 0, label: "delay@0"}
  - {name: rotation, start: 0, label: "rotation@0"}
  - {name: physical_removal, start: 0, label: "physical_removal@0"}
  - {name: slow_drift, options: {rate: 0.05}, start: 0, label: "slow_drift@0"}
  - {name: freeze, start: 0, label: "freeze@0"}
  - {name: ghost_offset, options: {offset: 1.0}, start: 0, label: "ghost_offset@0"}
  - {name: repel, options: {distance: 1.0}, start: 0, label: "repel@0"}
  # bursts from step 0 (steps 0..5, then clean): the first fix is corrupted, later measurements are not
  - {name: biased, scale: 1.0, start: 0, end: 5, label: "biased@0-5"}
  - {name: zero, start: 0, end: 5, label: "zero@0-5"}
obstacles: [1-10]
seeds: [11]
sets: 1
cases: 200
sensing: [lidar, ideal]
