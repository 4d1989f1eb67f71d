# Crit-LSTM fine-tuned on Table II's 1..15 obstacles (the shipped checkpoints/crit_lstm.pt saw 1..10:
# 0.984 there but 0.904 on 1..15, docs/results.md §5). Starts RL from the shipped weights instead of
# imitation (init.checkpoint), with low exploration; otherwise the deviations of crit_lstm_fast.yaml.
name: crit_lstm_ft15
net: crit_lstm
env: {obstacles: [1, 15], batch: 32}
init: {checkpoint: checkpoints/crit_lstm.pt}
imitation: {episodes: 0}
rl: {episodes: 3000, batches_per_episode: 10, store_timeouts: true, eps_start: 0.2, eps_end: 0.1, eps_decay: 1000}
validation: {every: 1000, cases: 200, obstacles: [1, 15]}
checkpoint: {every: 500}
final_eval: {cases: 500}
