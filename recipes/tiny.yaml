# A seconds-long smoke run of all stages (tests use it); not a usable planner.
name: tiny
net: crit_lstm
env: {obstacles: [1, 3], batch: 4}
imitation: {episodes: 8, epochs: 2}
rl: {episodes: 16, batches_per_episode: 2, batch_size: 16, target_update: 4, eps_decay: 16}
validation: {every: 8, cases: 4}
checkpoint: {every: 8}
final_eval: {cases: 4}
