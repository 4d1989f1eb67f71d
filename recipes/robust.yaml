# Fit the robust tracker (docs/robust-estimator.md): process noise and velocity-jump bound from clean ORCA
# trajectories (training seed 0), per sensing preset the measurement noise and the innovation gate from unattacked
# sensed validation trajectories (seed 1); ships checkpoints/robust.pt (one table, a row per preset).
stage: dae
name: robust
model: robust
out: checkpoints/robust.pt
