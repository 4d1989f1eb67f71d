# Protocol readings, Tables I and IV (docs/results.md "Protocol readings"): which protocol
# reading reproduces the paper's undefended rows. Run:
#   daecrit sweep recipes/sweeps/protocol_grid.yaml --out out/protocol_grid
# with recipes/sweeps/protocol_grid_table2.yaml for Table II's cells. The lookahead modes
# other than received are PRIVILEGED: the planner reads ground truth (docs/planner.md
# "Lookahead modes"); the received rows are the full-protocol tables of docs/results.md.
name: protocol_grid
planners: [crit_lstm, cadrl, sarl, lstm_rl]
defenses: [none, {name: dae, history: oracle}]
attacks:
  - none
  - {name: biased, scale: 2.0, targets: all, start: 1, label: "biased(2)"}
  - {name: biased, scale: 2.0, targets: all, start: 1, options: {per_episode: true}, label: "biased(2) per episode"}
obstacles: [1-10]
seeds: [0]
sets: 1
cases: 200
lookahead: [true_reward, simulator]
