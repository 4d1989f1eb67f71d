# Second stage of recipes/dae_crit_lstm_team_intent.yaml (docs/teams.md "Shared intent"): from its
# result (checkpoints/dae_crit_lstm_team_intent.pt), the same 4-robot teams with shared intent behind
# the frozen DAE (oracle history), now with attacks in the loop: every episode and robot view draws one
# of the clean case and the six Table II attacks (Table II's parameters, every obstacle from step 1;
# the held-out attacks are never used), so that the planner meets the DAE's errors under attack, not
# only its clean ones. Lower learning rate and exploration; validation and final evaluation run clean.
name: dae_crit_lstm_team_intent_attacks
net: crit_lstm
env: {robots: 4, obstacles: [1, 5], batch: 32}
defense: {name: dae, history: oracle}
attack: {names: [none, biased, percentage, zero, delay, rotation, physical_removal], per: episode, start: 1}
shared_intent: true
init: {checkpoint: checkpoints/dae_crit_lstm_team_intent.pt}
imitation: {episodes: 0}
rl: {episodes: 3000, lr: 0.0003, batches_per_episode: 10, store_timeouts: true, eps_start: 0.05, eps_end: 0.05, eps_decay: 1}
validation: {every: 1000, cases: 200, obstacles: [1, 5]}
checkpoint: {every: 500}
final_eval: {cases: 500}
