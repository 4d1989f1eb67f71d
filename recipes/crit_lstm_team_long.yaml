# A second stage of recipes/crit_lstm_team_fast.yaml (docs/teams.md): continues from the shipped
# team planner of that recipe (checkpoints/crit_lstm_team_fast.pt) with lower exploration and learning rate and twice
# its updates per episode (20, still below Algorithm 1's 100); 4 learned robots, 0..5 ORCA obstacles.
name: crit_lstm_team_long
net: crit_lstm
env: {robots: 4, obstacles: [0, 5], batch: 32}
init: {checkpoint: checkpoints/crit_lstm_team_fast.pt}
imitation: {episodes: 0}
rl: {episodes: 5000, lr: 0.0005, batches_per_episode: 20, store_timeouts: true, eps_start: 0.1, eps_end: 0.05, eps_decay: 2500}
validation: {every: 1000, cases: 200, obstacles: [0, 5]}
checkpoint: {every: 500}
final_eval: {cases: 500}
