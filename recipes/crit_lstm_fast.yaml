# Crit-LSTM in about a quarter of an hour on 2 CPU cores.
# Deviations from Algorithm 1, each measured in a batched prototype (docs/design.md §8):
#   rl.batches_per_episode 10 (paper 100): updates dominate the cost at the paper's ratio;
#   rl.store_timeouts true (paper: dropped): keeps the value of dithering honest, shortens the dip;
#   rl.episodes 8000 (paper 30000), imitation 1000 episodes x 15 epochs (CrowdNav 3000 x 50).
name: crit_lstm_fast
net: crit_lstm
env: {obstacles: [1, 10], batch: 32}
imitation: {episodes: 1000, epochs: 15}
rl: {episodes: 8000, batches_per_episode: 10, store_timeouts: true}
validation: {every: 1000, cases: 200}
checkpoint: {every: 500}
final_eval: {cases: 500}
