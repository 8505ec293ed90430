# Diagnosis quality campaign on the paper's three-agent system (EMA, EHSA, EHA).
#   hil-fdi evaluate campaigns/three.yaml       (writes runs/campaign-three/report.md)
# Every fault family runs at each size on each agent in turn, on the same 30 fault seeds:
# the same commands, disturbances and quantisation for every method.
name: three
description: >-
  Three heterogeneous aileron actuators (Cao et al. 2022, Section 5), every agent monitoring
  the other two. Fault runs are 20 s long (fault from 5 s to the end). Every method is
  calibrated to the same false-alarm target, 1 alarm per fault-free hour (a third per
  agent), on 24 h of calibration runs (1,440 runs of 60 s after the 1 s warm-up, of which
  only the highest cycles are kept), and its false-alarm rate is then measured on 24 h of
  other seeds, at that target and at targets from 1/8 to 8 per hour. The disturbance is band-limited Gaussian noise with
  sigma = d_max / 3, not clipped at d_max: the clip of the scenarios is an atom that a
  one-step innovation test reads (see campaigns/three_clipped.yaml).
system: paper            # a preset of the package (gateway/presets/paper.yaml) or a path
duration: 20.0           # s per fault run
onset: 5.0               # s; the fault stays to the end of the run (fault_duration: none)
warmup: 1.0              # s ignored at the start of every run, for every method
false_alarm_target: 1.0  # alarms per fault-free hour (any agent), the same for every method
disturbance: gaussian    # not clipped at d_max (clipped: as the scenarios, bounded)
persistence: 3/5         # alarm when 3 of the last 5 cycles exceed, for every method
seeds:
  faults: {first: 1, count: 30}
  calibration: {first: 1000, count: 1440, duration: 61.0}  # 24 h
  validation: {first: 5000, count: 1440, duration: 61.0}  # 24 h
methods: [discrete, paper, bit, kalman, cusum]
paper: {alpha: 0.01, phi: 5.0e+6}   # alpha = 0.1 is rejected by verification; 0.01 solves
faults:
  - kind: step                 # f = b (command units)
    sizes: [0.003, 0.01, 0.03, 0.1]
  - kind: ramp                 # f = b min((t - t0) / 2 s, 1)
    sizes: [0.003, 0.01, 0.03, 0.1]
    ramp_time: 2.0
  - kind: oscillation          # f = b sin(2 pi 5 Hz (t - t0))
    sizes: [0.003, 0.01, 0.03, 0.1]
    frequency_hz: 5.0
  - kind: loss_of_effectiveness  # u_applied = (1 - b) u
    sizes: [0.05, 0.1, 0.3, 0.6]
  - kind: sensor_bias          # y_bus = y + b * full-scale position of the agent
    sizes: [1.0e-5, 1.0e-4, 1.0e-3, 1.0e-2]
  - kind: jam                  # x[k+1] = x[k] from the onset (no size)
    sizes: [1]
