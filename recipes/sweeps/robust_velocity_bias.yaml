# The robust tracker with the velocity bias carried in its state (docs/robust-estimator.md, design item 13;
# checkpoints/robust_vbias.pt from recipes/robust_vbias.yaml) against the shipped table, which folds radar's
# per-episode velocity bias into white velocity noise, under `radar`, each without and with the other three
# options: the planner trained with lidar noise and attacks behind the tracker, 1 x 200 cases, 1..10
# obstacles, test seeds 23, 31 and 37, every obstacle attacked from step 1 (and biased from step 0). Seed 37
# ran only after every choice of design item 13 was made.
#   daecrit sweep recipes/sweeps/robust_velocity_bias.yaml --out out/sweep_robust_velocity_bias --executor processes --workers 2
name: robust_velocity_bias
planners:
  - {name: crit_lstm, checkpoint: checkpoints/crit_lstm_sensing_attacks.pt, label: "Crit-LSTM (sensing+attacks)"}
defenses:
  - {name: robust, label: robust}
  - {name: robust, options: {white_fuse: true, reconfirm: 3, rollback: 12},
     label: "robust, white_fuse, reconfirm 3, rollback 12"}
  - {name: robust, checkpoint: checkpoints/robust_vbias.pt, label: "robust, bias state"}
  - {name: robust, checkpoint: checkpoints/robust_vbias.pt, options: {white_fuse: true, reconfirm: 3, rollback: 12},
     label: "robust, bias state, white_fuse, reconfirm 3, rollback 12"}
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
obstacles: [1-10]
seeds: [23, 31, 37]
sets: 1
cases: 200
sensing: radar
