# Paper-scale DAE-lstm_rl: as recipes/lstm_rl.yaml with the frozen DAE (checkpoints/dae.pt, oracle
# history as in the paper's training, Alg. 1 l. 18) in the loop.
name: dae_lstm_rl
net: lstm_rl
env: {obstacles: [1, 10], batch: 32}
defense: {name: dae, history: oracle}
rl: {episodes: 30000}
