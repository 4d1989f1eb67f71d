# Paper-scale DAE-Crit-LSTM, second leg (docs/training.md "Paper-scale runs in legs"): RL episodes
# 15,001..30,000 of recipes/dae_crit_lstm.yaml, from the first leg's weights
# (checkpoints/dae_crit_lstm_paper15k.pt = `daecrit train recipes/dae_crit_lstm.yaml rl.episodes=15000`),
# with the same frozen DAE (oracle history, Alg. 1 l. 18) in the loop. Exploration is past its decay
# (0.1 throughout); the rest is Algorithm 1's. Deviations from one 30k run: the replay memory, the SGD
# momentum and the target copy restart at the leg boundary, and the episode stream has its own seed
# (seed 1) so that no training case repeats.
name: dae_crit_lstm_paper_leg2
net: crit_lstm
seed: 1
env: {obstacles: [1, 10], batch: 32}
defense: {name: dae, history: oracle}
init: {checkpoint: checkpoints/dae_crit_lstm_paper15k.pt}
imitation: {episodes: 0}
rl: {episodes: 15000, eps_start: 0.1, eps_end: 0.1}
