# Identify the Kalman filter's dynamics, process noise Q and measurement noise R on ORCA data
# sensed with the 'lidar' preset (docs/sensing-defenses.md; training/fit_kalman.py); 138,500 training
# samples. Load it with make_defense("kalman", checkpoint=...) or --defense-dir.
stage: dae
name: kalman_lidar
model: kalman
sensing: lidar
out: out/sensing_defenses/lidar/kalman.pt
