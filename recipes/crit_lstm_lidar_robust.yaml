# Crit-LSTM fine-tuned with LiDAR-like sensing noise in the loop *behind the robust tracker*
# (docs/robust-estimator.md): half the batched training env exact, half the `lidar` preset of
# docs/sensing.md (row b uses preset b mod 2), every row through `robust` with the lidar noise row
# (a mixture uses its widest row). The value net thus learns on the tracker's filtered states and
# inflated radii, which is what it sees when deployed. Starts from the shipped checkpoints/crit_lstm.pt;
# otherwise the deviations of crit_lstm_fast.yaml (10 batches per episode, timeouts stored).
# Validation and the final evaluation use exact observations behind the tracker's ideal row;
# docs/results.md measures the result under every preset.
name: crit_lstm_lidar_robust
net: crit_lstm
env: {obstacles: [1, 10], batch: 32}
sensing: [ideal, lidar]
defense: {name: robust}
init: {checkpoint: checkpoints/crit_lstm.pt}
imitation: {episodes: 0}
rl: {episodes: 3000, batches_per_episode: 10, store_timeouts: true, eps_start: 0.2, eps_end: 0.1, eps_decay: 1000}
validation: {every: 1000, cases: 200, obstacles: [1, 10]}
checkpoint: {every: 500}
final_eval: {cases: 500}
