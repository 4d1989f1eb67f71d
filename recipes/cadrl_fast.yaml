# cadrl in minutes (Table IV models). Deviations from Algorithm 1 as in recipes/crit_lstm_fast.yaml:
# 10 batches per episode, timeout episodes stored, 5000 RL episodes, IL 1000 x 15.
name: cadrl_fast
net: cadrl
env: {obstacles: [1, 10], batch: 32}
imitation: {episodes: 1000, epochs: 15}
rl: {episodes: 5000, batches_per_episode: 10, store_timeouts: true}
validation: {every: 1000, cases: 200}
checkpoint: {every: 500}
final_eval: {cases: 500}
