# The robust tracker in front of the sensing-trained planners (docs/results.md "Planners trained behind
# the robust tracker"): clean, the six Table II attacks and the four held-out attacks from step 1, the
# step-0 versions of the attacks that leave information in the signal, and two bursts; `lidar` sensing,
# 1 set x 200 cases, 1..10 obstacles, on test seed 23 (fresh cases: the tracker's radius factor was
# chosen on seed 11, docs/robust-estimator.md).
#   daecrit sweep recipes/sweeps/robust_sensing.yaml --out out/sweep_robust_sensing --executor processes --workers 2
name: robust_sensing
planners:
  - {name: crit_lstm, label: Crit-LSTM}
  - {name: crit_lstm, checkpoint: checkpoints/crit_lstm_sensing.pt, label: "Crit-LSTM (sensing)"}
  - {name: crit_lstm, checkpoint: checkpoints/crit_lstm_sensing_attacks.pt, label: "Crit-LSTM (sensing+attacks)"}
defenses: [none, robust]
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
  - {name: delay, scale: 1, start: 0, label: "delay@0"}
  - {name: slow_drift, options: {rate: 0.05}, start: 0, label: "slow_drift@0"}
  - {name: freeze, start: 0, label: "freeze@0"}
  - {name: biased, scale: 1.0, start: 0, end: 5, label: "biased@0-5"}
obstacles: [1-10]
seeds: [23]
sets: 1
cases: 200
sensing: lidar
