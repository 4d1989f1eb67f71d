# Fit the ssr defense on clean ORCA data (training seed 0, validation seed 1); ships checkpoints/ssr.pt.
stage: dae
name: ssr
model: ssr
out: checkpoints/ssr.pt

