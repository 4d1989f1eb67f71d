# Fit the dae defense on clean ORCA data (training seed 0, validation seed 1); ships checkpoints/dae.pt.
stage: dae
name: dae
model: dae
out: checkpoints/dae.pt
seeds: 10
