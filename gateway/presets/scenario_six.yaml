# Scenario for the six-actuator system (gateway/presets/six.yaml): one fault per agent, onsets
# staggered by 5 s so that each new fault starts while the earlier ones are still present
# (faults stay until the end, as in the paper's Section 5 scenario). All of it is ours: the
# paper has no six-actuator scenario. Sizes and shapes are those of scenario_paper.yaml
# (±0.3 command units, bias steps and 1 s ramps), alternating in sign:
#   agent 1 (EMA,  aileron 1): step +0.3 at 10 s
#   agent 2 (EHSA, aileron 1): step -0.3 at 15 s
#   agent 3 (EHSA, aileron 2): ramp 0 -> +0.3 over 1 s from 20 s
#   agent 4 (EHA,  aileron 2): step +0.3 at 25 s
#   agent 5 (EHA,  aileron 3): ramp 0 -> -0.3 over 1 s from 30 s
#   agent 6 (EMA,  aileron 3): step -0.3 at 35 s
# Commands: the two actuators of one aileron get the same surface command (active/active
# operation, our choice), |u| <= 1. Disturbances: band-limited noise within each agent's
# disturbance_bound, drawn per seed. The calibration and validation runs draw independent
# random admissible commands per actuator instead.
name: six-actuators
description: six actuators on three ailerons, one fault per agent from 10 s to 35 s
duration: 45.0
seed: 2026
commands:
  1: [{amplitude: 0.6, frequency_hz: 0.2}, {amplitude: 0.3, frequency_hz: 1.1, phase: 0.5}]
  2: [{amplitude: 0.6, frequency_hz: 0.2}, {amplitude: 0.3, frequency_hz: 1.1, phase: 0.5}]
  3: [{amplitude: 0.5, frequency_hz: 0.3, phase: 1.0}, {amplitude: 0.4, frequency_hz: 0.7}]
  4: [{amplitude: 0.5, frequency_hz: 0.3, phase: 1.0}, {amplitude: 0.4, frequency_hz: 0.7}]
  5: [{amplitude: 0.7, frequency_hz: 0.15, phase: 2.0}, {amplitude: 0.2, frequency_hz: 1.5}]
  6: [{amplitude: 0.7, frequency_hz: 0.15, phase: 2.0}, {amplitude: 0.2, frequency_hz: 1.5}]
faults:
  - {agent: 1, kind: step, onset: 10.0, size: 0.3}
  - {agent: 2, kind: step, onset: 15.0, size: -0.3}
  - {agent: 3, kind: ramp, onset: 20.0, size: 0.3, ramp_time: 1.0}
  - {agent: 4, kind: step, onset: 25.0, size: 0.3}
  - {agent: 5, kind: ramp, onset: 30.0, size: -0.3, ramp_time: 1.0}
  - {agent: 6, kind: step, onset: 35.0, size: -0.3}
admissible:
  command_amplitude: 1.0
  command_band_hz: [0.05, 2.0]
  disturbance_bandwidth_hz: 20.0
