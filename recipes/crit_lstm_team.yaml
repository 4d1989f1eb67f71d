# Crit-LSTM for teams (Algorithm 2, docs/teams.md): 4 learned robots per episode share the value net,
# every robot's transitions go into the replay memory (4 trajectories per episode), the other robots
# are agents of each robot's joint state (rows of its view, ordered by criticality like obstacles).
# Robots only and robots + up to 5 ORCA obstacles (env.obstacles [0, 5]). Starts RL from the shipped
# single-robot weights (init.checkpoint) instead of imitation, with low exploration; otherwise
# Algorithm 1's values (100 updates per episode).
name: crit_lstm_team
net: crit_lstm
env: {robots: 4, obstacles: [0, 5], batch: 32}
init: {checkpoint: checkpoints/crit_lstm.pt}
imitation: {episodes: 0}
rl: {episodes: 10000, eps_start: 0.2, eps_end: 0.1, eps_decay: 3000}
validation: {every: 1000, cases: 200, obstacles: [0, 5]}
checkpoint: {every: 500}
final_eval: {cases: 500}
