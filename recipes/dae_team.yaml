# The DAE for teams (docs/teams.md): the dae recipe's fit on episodes of 4 learned robots running the
# shipped team planner among 1..5 ORCA obstacles, every robot's view giving samples, so the other
# robots' motion (abrupt velocity changes between discrete actions) is in the data beside the ORCA
# obstacles'. The paper's DAE (recipes/dae.yaml) saw only ORCA agents. Measured and not shipped
# (docs/teams.md): on such data it is no better than the paper's DAE (0.099 vs 0.089 m).
stage: dae
name: dae_team
model: dae
out: out/dae_team/dae.pt
seeds: 10
obstacles: [1, 5]
robots: 4
robot_planner: checkpoints/crit_lstm_team.pt
