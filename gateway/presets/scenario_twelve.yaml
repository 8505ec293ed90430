# One fault per agent of twelve.yaml, 1 s apart from 3 s on (steps, and 0.5 s ramps on agents
# 3, 7 and 11), 17 s in all. The commands are scenario_six.yaml's, repeated: the two actuators of
# one aileron get the same command.
name: twelve-actuators
description: twelve actuators in a ring, one fault per agent from 3 s to 14 s
duration: 17.0
seed: 2027
commands:
  1: [{amplitude: 0.6, frequency_hz: 0.2}, {amplitude: 0.3, frequency_hz: 1.1, phase: 0.5}]
  2: [{amplitude: 0.6, frequency_hz: 0.2}, {amplitude: 0.3, frequency_hz: 1.1, phase: 0.5}]
  3: [{amplitude: 0.5, frequency_hz: 0.3, phase: 1.0}, {amplitude: 0.4, frequency_hz: 0.7}]
  4: [{amplitude: 0.5, frequency_hz: 0.3, phase: 1.0}, {amplitude: 0.4, frequency_hz: 0.7}]
  5: [{amplitude: 0.7, frequency_hz: 0.15, phase: 2.0}, {amplitude: 0.2, frequency_hz: 1.5}]
  6: [{amplitude: 0.7, frequency_hz: 0.15, phase: 2.0}, {amplitude: 0.2, frequency_hz: 1.5}]
  7: [{amplitude: 0.6, frequency_hz: 0.2}, {amplitude: 0.3, frequency_hz: 1.1, phase: 0.5}]
  8: [{amplitude: 0.6, frequency_hz: 0.2}, {amplitude: 0.3, frequency_hz: 1.1, phase: 0.5}]
  9: [{amplitude: 0.5, frequency_hz: 0.3, phase: 1.0}, {amplitude: 0.4, frequency_hz: 0.7}]
  10: [{amplitude: 0.5, frequency_hz: 0.3, phase: 1.0}, {amplitude: 0.4, frequency_hz: 0.7}]
  11: [{amplitude: 0.7, frequency_hz: 0.15, phase: 2.0}, {amplitude: 0.2, frequency_hz: 1.5}]
  12: [{amplitude: 0.7, frequency_hz: 0.15, phase: 2.0}, {amplitude: 0.2, frequency_hz: 1.5}]
faults:
  - {agent: 1, kind: step, onset: 3.0, size: 0.3}
  - {agent: 2, kind: step, onset: 4.0, size: -0.3}
  - {agent: 3, kind: ramp, onset: 5.0, size: 0.3, ramp_time: 0.5}
  - {agent: 4, kind: step, onset: 6.0, size: -0.3}
  - {agent: 5, kind: step, onset: 7.0, size: 0.3}
  - {agent: 6, kind: step, onset: 8.0, size: -0.3}
  - {agent: 7, kind: ramp, onset: 9.0, size: 0.3, ramp_time: 0.5}
  - {agent: 8, kind: step, onset: 10.0, size: -0.3}
  - {agent: 9, kind: step, onset: 11.0, size: 0.3}
  - {agent: 10, kind: step, onset: 12.0, size: -0.3}
  - {agent: 11, kind: ramp, onset: 13.0, size: 0.3, ramp_time: 0.5}
  - {agent: 12, kind: step, onset: 14.0, size: -0.3}
admissible:
  command_amplitude: 1.0
  command_band_hz: [0.05, 2.0]
  disturbance_bandwidth_hz: 20.0
