# A third stage of the team recipes (docs/teams.md): continues from checkpoints/crit_lstm_team.pt
# (recipes/crit_lstm_team_long.yaml) on teams among 1..5 ORCA obstacles only (robots-only teams are
# already solved, the mixed scenes are not), with lower exploration and learning rate again.
name: crit_lstm_team_obstacles
net: crit_lstm
env: {robots: 4, obstacles: [1, 5], batch: 32}
init: {checkpoint: checkpoints/crit_lstm_team.pt}
imitation: {episodes: 0}
rl: {episodes: 2500, lr: 0.0003, batches_per_episode: 20, store_timeouts: true, eps_start: 0.05, eps_end: 0.02, eps_decay: 1500}
validation: {every: 1250, cases: 200, obstacles: [1, 5]}
checkpoint: {every: 500}
final_eval: {cases: 500}
