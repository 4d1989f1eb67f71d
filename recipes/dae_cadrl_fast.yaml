# DAE-cadrl in minutes (Table IV models): recipes/cadrl_fast.yaml with the frozen DAE
# (checkpoints/dae.pt, oracle history as in the paper's training, Alg. 1 l. 18) in the loop.
# Same deviations from Algorithm 1 as recipes/crit_lstm_fast.yaml: 10 batches per episode,
# timeout episodes stored, 5000 RL episodes, IL 1000 x 15.
name: dae_cadrl_fast
net: cadrl
env: {obstacles: [1, 10], batch: 32}
defense: {name: dae, history: oracle}
imitation: {episodes: 1000, epochs: 15}
rl: {episodes: 5000, batches_per_episode: 10, store_timeouts: true}
validation: {every: 1000, cases: 200}
checkpoint: {every: 500}
final_eval: {cases: 500}
