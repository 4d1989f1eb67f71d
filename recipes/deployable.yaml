# Fit the deployable defense (docs/deployable-defense.md): least-squares dead-reckoning model with the current velocity,
# gate tau and leash calibrated on clean ORCA data (training seed 0, validation seed 1); ships checkpoints/deployable.pt.
stage: dae
name: deployable
model: deployable
out: checkpoints/deployable.pt
