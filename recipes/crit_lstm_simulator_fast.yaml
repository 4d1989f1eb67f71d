# recipes/crit_lstm_fast.yaml trained with the PRIVILEGED `simulator` lookahead (docs/planner.md
# "Lookahead modes"): while acting, each candidate action's reward comes from the simulator's true
# next state and the value net sees that next state, as CrowdNav trains its value-network policies
# (query_env on). The protocol-readings grid of docs/results.md asks whether a planner trained this
# way reproduces the paper's undefended rows. Not a deployable planner.
name: crit_lstm_simulator_fast
net: crit_lstm
lookahead: simulator
env: {obstacles: [1, 10], batch: 32}
imitation: {episodes: 1000, epochs: 15}
rl: {episodes: 8000, batches_per_episode: 10, store_timeouts: true}
validation: {every: 1000, cases: 200}
checkpoint: {every: 500}
final_eval: {cases: 500}
