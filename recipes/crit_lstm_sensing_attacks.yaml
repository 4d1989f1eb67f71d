# The sensing-trained Crit-LSTM (checkpoints/crit_lstm_sensing.pt) trained further with attacks in the
# loop: every episode and robot view draws one of the clean case and the six Table II attacks (Table II's
# parameters, every obstacle from step 1; the held-out attacks are never used), on top of the sensing
# noise (half the rows exact, half `lidar`), all behind the robust tracker. Under an attack the tracker
# dead-reckons with growing uncertainty and inflated radii; this is where the planner learns to act on
# them. Validation and the final evaluation run clean, exact observations behind the tracker.
name: crit_lstm_sensing_attacks
net: crit_lstm
env: {obstacles: [1, 10], batch: 32}
sensing: [ideal, lidar]
attack: {names: [none, biased, percentage, zero, delay, rotation, physical_removal], per: episode, start: 1}
defense: {name: robust}
init: {checkpoint: checkpoints/crit_lstm_sensing.pt}
imitation: {episodes: 0}
rl: {episodes: 5000, batches_per_episode: 10, store_timeouts: true, eps_start: 0.1, eps_end: 0.1, eps_decay: 1}
validation: {every: 2500, cases: 200, obstacles: [1, 10]}
checkpoint: {every: 500}
final_eval: {cases: 500}
