# Where the robust tracker's remaining loss under lidar comes from (docs/robust-estimator.md "What the signal
# holds"): the same planner, tracker and fresh cases as recipes/sweeps/robust_white_fuse.yaml (test seed 23,
# 1 x 200, 1..10 obstacles, every obstacle attacked from step 1), with two information-adding variants of
# the lidar preset: `dropout_start: 1` (no detection is missing at reset, so every obstacle has a clean
# first fix before the attack) and, on top, `sigma_vel: 0` (exact velocities: dead reckoning does not drift).
# The tracker keeps its lidar noise model in every column. Diagnostic rows, not a deployable setting.
#   daecrit sweep recipes/sweeps/robust_information.yaml --out out/sweep_robust_information --executor processes --workers 2
name: robust_information
planners:
  - {name: crit_lstm, checkpoint: checkpoints/crit_lstm_sensing_attacks.pt, label: "Crit-LSTM (sensing+attacks)"}
defenses:
  - {name: robust, options: {white_fuse: true, reconfirm: 3}, label: "robust, white_fuse, reconfirm 3"}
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
obstacles: [1-10]
seeds: [23]
sets: 1
cases: 200
sensing:
  - lidar
  - {preset: lidar, dropout_start: 1}
  - {preset: lidar, dropout_start: 1, sigma_vel: 0.0}
