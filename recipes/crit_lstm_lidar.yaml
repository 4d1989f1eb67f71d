# Crit-LSTM fine-tuned with LiDAR-like sensing noise in the loop (half the batched training env exact,
# half the `lidar` preset of docs/sensing.md: row b uses preset b mod 2). Starts from the
# shipped checkpoints/crit_lstm.pt (exact observations, 1..10 obstacles); otherwise the deviations of
# crit_lstm_fast.yaml (10 batches per episode, timeouts stored). Validation and the final evaluation
# use exact observations; docs/results.md measures the result under every preset.
name: crit_lstm_lidar
net: crit_lstm
env: {obstacles: [1, 10], batch: 32}
sensing: [ideal, lidar]
init: {checkpoint: checkpoints/crit_lstm.pt}
imitation: {episodes: 0}
rl: {episodes: 3000, batches_per_episode: 10, store_timeouts: true, eps_start: 0.2, eps_end: 0.1, eps_decay: 1000}
validation: {every: 1000, cases: 200, obstacles: [1, 10]}
checkpoint: {every: 500}
final_eval: {cases: 500}
