# Stage 2 of the sensing-trained Crit-LSTM shipped as checkpoints/crit_lstm_sensing.pt: 6,000 more
# episodes of recipes/crit_lstm_lidar_robust.yaml (run that first: it writes the init checkpoint
# runs/crit_lstm_lidar_robust/planner.pt), same env (half the rows exact, half `lidar`, all behind the
# robust tracker), exploration held at 0.1. docs/results.md "Planners trained behind the robust tracker".
name: crit_lstm_lidar_robust_long
net: crit_lstm
env: {obstacles: [1, 10], batch: 32}
sensing: [ideal, lidar]
defense: {name: robust}
init: {checkpoint: runs/crit_lstm_lidar_robust/planner.pt}
imitation: {episodes: 0}
rl: {episodes: 6000, batches_per_episode: 10, store_timeouts: true, eps_start: 0.1, eps_end: 0.1, eps_decay: 1}
validation: {every: 2000, cases: 200, obstacles: [1, 10]}
checkpoint: {every: 500}
final_eval: {cases: 500}
