# The paper scenario (scenario_paper.yaml) cut at 44 s: both fault events, 4 s after the second.
# Section 5 of Cao et al.: a fault-free run, then faults at t = 30 s and t = 40 s.
# The paper shows the fault and disturbance curves only as figures (Figs 4 and 6); the shapes
# below are ours. Faults are additive on the command (B_f = B_u), in command units, and stay
# until the end of the run:
#   agent 1 (EMA):  bias step of 0.3 at t = 30 s
#   agent 2 (EHSA): bias step of -0.3 at t = 40 s
#   agent 3 (EHA):  drift (ramp) from 0 at t = 40 s to 0.3 at t = 41 s
# Commands: a sum of sinusoids per actuator, |u| <= 1. Disturbances: band-limited noise within
# each agent's disturbance_bound (see the model preset), drawn per seed.
name: paper-section-5-demo
description: Cao et al. 2022, Section 5, ended 4 s after the second fault (the demo must finish in a minute)
duration: 44.0
seed: 2022
commands:
  1: [{amplitude: 0.6, frequency_hz: 0.2}, {amplitude: 0.3, frequency_hz: 1.1, phase: 0.5}]
  2: [{amplitude: 0.5, frequency_hz: 0.3, phase: 1.0}, {amplitude: 0.4, frequency_hz: 0.7}]
  3: [{amplitude: 0.7, frequency_hz: 0.15, phase: 2.0}, {amplitude: 0.2, frequency_hz: 1.5}]
faults:
  - {agent: 1, kind: step, onset: 30.0, size: 0.3}
  - {agent: 2, kind: step, onset: 40.0, size: -0.3}
  - {agent: 3, kind: ramp, onset: 40.0, size: 0.3, ramp_time: 1.0}
admissible:
  command_amplitude: 1.0
  command_band_hz: [0.05, 2.0]
  disturbance_bandwidth_hz: 20.0
