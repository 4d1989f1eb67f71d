# DAE-Crit-LSTM for teams (Algorithm 2, docs/teams.md): recipes/crit_lstm_team.yaml with the frozen
# DAE (checkpoints/dae.pt, oracle history as in the paper's training) in the loop on every robot's
# view, starting from the shipped single-robot DAE-Crit-LSTM weights.
name: dae_crit_lstm_team
net: crit_lstm
env: {robots: 4, obstacles: [0, 5], batch: 32}
defense: {name: dae, history: oracle}
init: {checkpoint: checkpoints/dae_crit_lstm.pt}
imitation: {episodes: 0}
rl: {episodes: 10000, eps_start: 0.2, eps_end: 0.1, eps_decay: 3000}
validation: {every: 1000, cases: 200, obstacles: [0, 5]}
checkpoint: {every: 500}
final_eval: {cases: 500}
