# DAE-Crit-LSTM for teams with shared intent (docs/teams.md): the single-robot DAE-Crit-LSTM
# (checkpoints/dae_crit_lstm.pt, trained behind the DAE) fine-tuned in 4-robot teams among 1..5 ORCA
# obstacles, the frozen DAE (oracle history) in the loop and Table I's attack absent (as Algorithm 1
# trains), the robots deciding in priority order with broadcast intents (shared_intent); fewer
# updates per episode (10) than Algorithm 1's 100, timeouts stored, low exploration.
# The shipped checkpoints/dae_crit_lstm_team_intent.pt was trained at commit 61dd314, before the DAE
# read the teammates' announced velocities (docs/teams.md "The DAE and learned robots"); this recipe
# now trains with them in the loop (shared intent sets the DAE's announced_rows to K - 1).
name: dae_crit_lstm_team_intent
net: crit_lstm
env: {robots: 4, obstacles: [1, 5], batch: 32}
defense: {name: dae, history: oracle}
shared_intent: true
init: {checkpoint: checkpoints/dae_crit_lstm.pt}
imitation: {episodes: 0}
rl: {episodes: 3000, lr: 0.0005, batches_per_episode: 10, store_timeouts: true, eps_start: 0.1, eps_end: 0.05, eps_decay: 1500}
validation: {every: 1000, cases: 200, obstacles: [1, 5]}
checkpoint: {every: 500}
final_eval: {cases: 500}
