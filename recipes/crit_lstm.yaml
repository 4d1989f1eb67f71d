# Paper-scale crit_lstm (Algorithm 1, Sec. VII-A): IL 3000 episodes x 50 epochs, then 30k RL episodes
# at the paper's update ratio (100 batches of 100 per episode), timeouts dropped, obstacles 1..10.
name: crit_lstm
net: crit_lstm
env: {obstacles: [1, 10], batch: 32}
rl: {episodes: 30000}
