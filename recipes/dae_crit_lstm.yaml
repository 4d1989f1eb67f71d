# Paper-scale DAE-crit_lstm: as recipes/crit_lstm.yaml with the frozen DAE (checkpoints/dae.pt, oracle
# history as in the paper's training, Alg. 1 l. 18) in the loop.
name: dae_crit_lstm
net: crit_lstm
env: {obstacles: [1, 10], batch: 32}
defense: {name: dae, history: oracle}
rl: {episodes: 30000}
