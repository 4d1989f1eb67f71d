# recipes/crit_lstm_team.yaml in minutes (docs/teams.md): the deviations of crit_lstm_fast.yaml
# (rl.batches_per_episode 10, rl.store_timeouts true) and 2000 RL episodes (8000 robot trajectories).
name: crit_lstm_team_fast
net: crit_lstm
env: {robots: 4, obstacles: [0, 5], batch: 32}
init: {checkpoint: checkpoints/crit_lstm.pt}
imitation: {episodes: 0}
rl: {episodes: 2000, batches_per_episode: 10, store_timeouts: true, eps_start: 0.2, eps_end: 0.1, eps_decay: 1000}
validation: {every: 500, cases: 200, obstacles: [0, 5]}
checkpoint: {every: 500}
final_eval: {cases: 500}
