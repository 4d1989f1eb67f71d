# Paper-scale Crit-LSTM, second leg (docs/training.md "Paper-scale runs in two legs"): RL episodes
# 15,001..30,000 of recipes/crit_lstm.yaml, from the first leg's weights
# (checkpoints/crit_lstm_paper15k.pt = `daecrit train recipes/crit_lstm.yaml rl.episodes=15000`).
# Exploration is past its decay (0.1 throughout); the update ratio (100 batches of 100 per episode),
# the dropped timeouts and the rest are Algorithm 1's. Deviations from one 30k run: the replay memory,
# the SGD momentum and the target copy restart at the leg boundary, and the episode stream has its own
# seed (seed 1) so that no training case repeats.
name: crit_lstm_paper_leg2
net: crit_lstm
seed: 1
env: {obstacles: [1, 10], batch: 32}
init: {checkpoint: checkpoints/crit_lstm_paper15k.pt}
imitation: {episodes: 0}
rl: {episodes: 15000, eps_start: 0.1, eps_end: 0.1}
