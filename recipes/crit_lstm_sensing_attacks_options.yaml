# recipes/crit_lstm_sensing_attacks.yaml with the robust tracker's four options on in the training loop
# (docs/robust-estimator.md, design items 10-12 and 14: white_fuse, reconfirm 3, rollback 12,
# mix_first_fix), so the planner learns on the estimates it will be evaluated behind. Everything else is
# that recipe's: from checkpoints/crit_lstm_sensing.pt, half the rows exact and half `lidar`, one of the
# clean case and the six Table II attacks per episode and robot view from step 1 (the held-out attacks
# are never used), 5,000 RL episodes. Validation and the final evaluation run clean, exact observations
# behind the same tracker with the same options.
name: crit_lstm_sensing_attacks_options
net: crit_lstm
env: {obstacles: [1, 10], batch: 32}
sensing: [ideal, lidar]
attack: {names: [none, biased, percentage, zero, delay, rotation, physical_removal], per: episode, start: 1}
defense: {name: robust, options: {white_fuse: true, reconfirm: 3, rollback: 12, mix_first_fix: true}}
init: {checkpoint: checkpoints/crit_lstm_sensing.pt}
imitation: {episodes: 0}
rl: {episodes: 5000, batches_per_episode: 10, store_timeouts: true, eps_start: 0.1, eps_end: 0.1, eps_decay: 1}
validation: {every: 2500, cases: 200, obstacles: [1, 10]}
checkpoint: {every: 500}
final_eval: {cases: 500}
