# Identify the Kalman filter's dynamics, process noise Q and measurement noise R on ORCA data
# sensed with the 'broadcast' preset (docs/sensing-defenses.md; training/fit_kalman.py); 138,500 training
# samples. Load it with make_defense("kalman", checkpoint=...) or --defense-dir.
stage: dae
name: kalman_broadcast
model: kalman
sensing: broadcast
out: out/sensing_defenses/broadcast/kalman.pt
