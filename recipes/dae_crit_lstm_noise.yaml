# DAE-Crit-LSTM (frozen DAE, oracle history as in the paper's training) fine-tuned with honest
# sensing noise in the loop (domain randomisation over the sensing presets of docs/sensing.md: row b
# of the batched training env uses preset b mod 4). Starts from the shipped
# checkpoints/dae_crit_lstm.pt (exact observations, 1..10 obstacles); otherwise the deviations of
# crit_lstm_fast.yaml (10 batches per episode, timeouts stored). Validation and the final evaluation
# use exact observations; docs/results.md measures the result under every preset.
name: dae_crit_lstm_noise
net: crit_lstm
env: {obstacles: [1, 10], batch: 32}
defense: {name: dae, history: oracle}
sensing: [ideal, lidar, radar, broadcast]
init: {checkpoint: checkpoints/dae_crit_lstm.pt}
imitation: {episodes: 0}
rl: {episodes: 3000, batches_per_episode: 10, store_timeouts: true, eps_start: 0.2, eps_end: 0.1, eps_decay: 1000}
validation: {every: 1000, cases: 200, obstacles: [1, 10]}
checkpoint: {every: 500}
final_eval: {cases: 500}
