# DAE-Crit-LSTM fine-tuned with sensing noise in the loop: the shipped checkpoints/dae_crit_lstm.pt with the
# frozen DAE (checkpoints/dae.pt, oracle history, as the paper trains: PRIVILEGED, its input history is the
# true previous state) behind `sensing: [ideal, lidar]` (row b of the batched env uses preset b mod 2).
# 3,000 RL episodes with the deviations of crit_lstm_fast.yaml (10 batches per episode, timeouts stored).
# Validation and the final evaluation use exact observations. docs/results.md measures it per preset.
name: dae_crit_lstm_sensing
net: crit_lstm
env: {obstacles: [1, 10], batch: 32}
sensing: [ideal, lidar]
defense: {name: dae, history: oracle}
init: {checkpoint: checkpoints/dae_crit_lstm.pt}
imitation: {episodes: 0}
rl: {episodes: 3000, batches_per_episode: 10, store_timeouts: true, eps_start: 0.2, eps_end: 0.1, eps_decay: 1000}
validation: {every: 1500, cases: 200, obstacles: [1, 10]}
checkpoint: {every: 500}
final_eval: {cases: 500}
