# DAE-Crit-LSTM for teams from the team planner (docs/teams.md): the frozen DAE (oracle history)
# in the loop, as Algorithm 1 trains the DAE-X planners, starting from checkpoints/crit_lstm_team.pt
# (recipes/crit_lstm_team_long.yaml) instead of the single-robot DAE-Crit-LSTM, so that the planner
# learns the DAE's errors on the other robots' positions (learned robots change velocity abruptly,
# which ORCA obstacles, the DAE's training data, do not); 4 robots among 1..5 ORCA obstacles.
name: dae_crit_lstm_team_long
net: crit_lstm
env: {robots: 4, obstacles: [1, 5], batch: 32}
defense: {name: dae, history: oracle}
init: {checkpoint: checkpoints/crit_lstm_team.pt}
imitation: {episodes: 0}
rl: {episodes: 2000, lr: 0.0005, batches_per_episode: 10, store_timeouts: true, eps_start: 0.05, eps_end: 0.02, eps_decay: 1000}
validation: {every: 1000, cases: 200, obstacles: [1, 5]}
checkpoint: {every: 500}
final_eval: {cases: 300}
