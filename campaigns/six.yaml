# The same campaign on the six-actuator system (three ailerons, two actuators each, the
# paper's Figure 1): gateway/presets/six.yaml.
#   hil-fdi evaluate campaigns/six.yaml         (writes runs/campaign-six/report.md)
name: six
description: >-
  Six actuators, two per aileron, with the preset's own topology; everything else as in
  campaigns/three.yaml.
system: six
duration: 20.0
onset: 5.0
warmup: 1.0
false_alarm_target: 1.0
disturbance: gaussian
persistence: 3/5
seeds:
  faults: {first: 1, count: 30}
  calibration: {first: 1000, count: 1440, duration: 61.0}  # 24 h
  validation: {first: 5000, count: 1440, duration: 61.0}  # 24 h
methods: [discrete, paper, bit, kalman, cusum]
paper: {alpha: 0.01, phi: 5.0e+6}
faults:
  - kind: step
    sizes: [0.003, 0.01, 0.03, 0.1]
  - kind: ramp
    sizes: [0.003, 0.01, 0.03, 0.1]
    ramp_time: 2.0
  - kind: oscillation
    sizes: [0.003, 0.01, 0.03, 0.1]
    frequency_hz: 5.0
  - kind: loss_of_effectiveness
    sizes: [0.05, 0.1, 0.3, 0.6]
  - kind: sensor_bias
    sizes: [1.0e-5, 1.0e-4, 1.0e-3, 1.0e-2]
  - kind: jam
    sizes: [1]
