# DAE-Crit-LSTM in minutes: recipes/crit_lstm_fast.yaml with the frozen DAE (checkpoints/dae.pt,
# oracle history as in the paper's training) in the loop. Same deviations from Algorithm 1, and 11000 RL episodes: with the DAE in the loop validation success
# was 0.935 at 8000 episodes (0.952 on the final 500 cases) and 0.96 at 9000.
name: dae_crit_lstm_fast
net: crit_lstm
env: {obstacles: [1, 10], batch: 32}
defense: {name: dae, history: oracle}
imitation: {episodes: 1000, epochs: 15}
rl: {episodes: 11000, batches_per_episode: 10, store_timeouts: true}
validation: {every: 1000, cases: 200}
checkpoint: {every: 500}
final_eval: {cases: 500}
