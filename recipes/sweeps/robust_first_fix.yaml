# The robust tracker's mix_first_fix option (docs/robust-estimator.md, design item 14) on the noise
# attacks, where the first fix may be one more attacked sample: lidar, the planner trained behind the
# tracker, 1 x 200 cases, 1..10 obstacles, test seeds 23 and 37 (37 first ran after the option's first
# version was fixed), on top of white_fuse, reconfirm 3 and rollback 12. The documented cells are the
# option's second version (it weighs the fix against the positions received after it).
#   daecrit sweep recipes/sweeps/robust_first_fix.yaml --out out/sweep_robust_first_fix --executor processes --workers 2
name: robust_first_fix
planners:
  - {name: crit_lstm, checkpoint: checkpoints/crit_lstm_sensing_attacks.pt, label: "Crit-LSTM (sensing+attacks)"}
defenses:
  - {name: robust, options: {white_fuse: true, reconfirm: 3, rollback: 12}, label: "robust, white_fuse, reconfirm 3, rollback 12"}
  - {name: robust, options: {white_fuse: true, reconfirm: 3, rollback: 12, mix_first_fix: true},
     label: "robust, white_fuse, reconfirm 3, rollback 12, mix_first_fix"}
attacks:
  - {name: none, label: clean}
  - {name: biased, scale: 1.0, label: biased}
  - {name: biased, scale: 1.0, start: 0, label: "biased@0"}
  - {name: biased, scale: 2.0, label: "biased(2)"}
  - {name: biased, scale: 1.0, start: 0, end: 5, label: "biased@0-5"}
  - {name: biased, scale: 2.0, start: 0, label: "biased(2)@0"}
obstacles: [1-10]
seeds: [23, 37]
sets: 1
cases: 200
sensing: lidar
