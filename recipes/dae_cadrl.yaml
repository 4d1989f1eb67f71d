# Paper-scale DAE-cadrl: as recipes/cadrl.yaml with the frozen DAE (checkpoints/dae.pt, oracle
# history as in the paper's training, Alg. 1 l. 18) in the loop.
name: dae_cadrl
net: cadrl
env: {obstacles: [1, 10], batch: 32}
defense: {name: dae, history: oracle}
rl: {episodes: 30000}
