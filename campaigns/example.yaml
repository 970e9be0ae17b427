# A small campaign (160 cases, about 15-20 s on two cores): the stable-mode designs for 1 and
# 10 ms under both readings of Table 5.1, swept over Ts, from the thesis's initial condition
# (7.6.1) and one harder start, with random and constant-bias navigation errors.
#   campaign run campaigns/example.yaml --report out/campaigns
name: example
description: stable-mode designs, Ts from 1 ms to 1 s, random and bias noise
duration_s: 30
plant_step_ms: 1.0
designs:
  - {mode: stable, best_for_ts_ms: [1, 10], reading: [thesis, corrected]}
ts_ms: {min: 1, max: 1000, n: 10, scale: log}
initial: [thesis, {attitude_deg: 120, rate_dps: 60}]
noise: [random, bias]
seeds: [1]
disturbance: [none]
