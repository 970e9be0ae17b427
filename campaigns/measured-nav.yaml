# Measured navigation bounds: the thesis's robust design assumes the navigation errors are
# bounded, kappa (attitude misalignment, (4.4)) and chi (rate error, (4.5)); the thesis vehicle
# assumes kappa 0.7 deg and chi 0.3 deg/s. This campaign flies each flight mode on the fcu's
# own estimator (nav: estimator: fcu.math.estimator.AttitudeEstimator on the realistic IMU of
# sitl.imu, a 2 s stand before the release) and records the estimation error per case; its
# report writes the measured bounds per mode (measured-nav-nav-bounds.yaml), which
# design-gains --nav-bounds designs with (docs/estimator.md, "Measured bounds and the design").
#
#   tools/campaign run campaigns/measured-nav.yaml --out out/measured-nav
#   tools/campaign report out/measured-nav/measured-nav.csv
#
# 3 modes x 3 manoeuvres x 5 seeds = 45 runs: the hover cases on the compiled kernels, the
# stick (6 DOF) and flip (a time-varying reference) cases on the reference runner, which
# campaign run says; about 40 s on 2 cores with warm kernels.
name: measured-nav
description: estimation error of the fcu's estimator per flight mode and manoeuvre
vehicle: thesis
duration_s: 10
plant_step_ms: 0.5
law: robust
designs:
  # each mode's best design for Ts = 4 ms under the assumed bounds (super-acrobatic's
  # largest TsMAX is 4.25 ms, so one Ts within every mode's bound)
  - {mode: [stable, acrobatic, super-acrobatic], best_for_ts_ms: [4]}
ts_ms: [4]
manoeuvre: [hold, stick, flip]   # hover (7.6.1's stabilize), sitl's stick script, flips
initial: [thesis]                # hold only; stick and flip start from rest
nav: [estimator]
seeds: {min: 1, max: 5}
disturbance: [none]
