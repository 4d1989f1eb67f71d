# Fit the pid_piper defense on clean ORCA data (training seed 0, validation seed 1); ships checkpoints/pid_piper.pt.
stage: dae
name: pid_piper
model: pid_piper
out: checkpoints/pid_piper.pt
seeds: 3
