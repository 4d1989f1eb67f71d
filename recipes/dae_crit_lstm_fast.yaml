# DAE-Crit-LSTM in minutes: recipes/crit_lstm_fast.yaml with the frozen DAE (checkpoints/dae.pt,
# oracle history as in the paper's training) in the loop. Same deviations from Algorithm 1.
name: dae_crit_lstm_fast
net: crit_lstm
env: {obstacles: [1, 10], batch: 32}
defense: {name: dae, history: oracle}
imitation: {episodes: 1000, epochs: 15}
rl: {episodes: 8000, batches_per_episode: 10, store_timeouts: true}
validation: {every: 1000, cases: 200}
checkpoint: {every: 500}
final_eval: {cases: 500}
