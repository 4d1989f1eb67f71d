# DAE-Crit-LSTM fine-tuned on Table II's 1..15 obstacles: recipes/crit_lstm_ft15.yaml with the frozen
# DAE (checkpoints/dae.pt, oracle history as in the paper's training) in the loop, starting from the
# shipped checkpoints/dae_crit_lstm.pt (trained on 1..10 obstacles).
name: dae_crit_lstm_ft15
net: crit_lstm
env: {obstacles: [1, 15], batch: 32}
defense: {name: dae, history: oracle}
init: {checkpoint: checkpoints/dae_crit_lstm.pt}
imitation: {episodes: 0}
rl: {episodes: 3000, batches_per_episode: 10, store_timeouts: true, eps_start: 0.2, eps_end: 0.1, eps_decay: 1000}
validation: {every: 1000, cases: 200, obstacles: [1, 15]}
checkpoint: {every: 500}
final_eval: {cases: 500}
