# Protocol readings, Table II (docs/results.md "Protocol readings"); the companion of
# recipes/sweeps/protocol_grid.yaml (a sweep is one product of axes, Table II's obstacle
# range and attacks differ). Run:
#   daecrit sweep recipes/sweeps/protocol_grid_table2.yaml --out out/protocol_grid_table2
# The lookahead modes other than received are PRIVILEGED (docs/planner.md "Lookahead modes").
name: protocol_grid_table2
planners: [crit_lstm]
defenses: [none, {name: dae, history: oracle}]
attacks:
  - {name: biased, scale: 1.0, targets: all, start: 1, label: "biased(1)"}
  - {name: biased, scale: 1.0, targets: all, start: 1, options: {per_episode: true}, label: "biased(1) per episode"}
  - {name: percentage, scale: 1.25, targets: all, start: 1}
  - {name: zero, targets: all, start: 1}
  - {name: delay, scale: 1, targets: all, start: 1}
  - {name: rotation, targets: all, start: 1}
  - {name: physical_removal, targets: all, start: 1}
obstacles: [1-15]
seeds: [0]
sets: 1
cases: 200
lookahead: [true_reward, simulator]
