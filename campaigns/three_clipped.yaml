# campaigns/three.yaml with the scenarios' clipped disturbance: a sensitivity check.
#   hil-fdi evaluate campaigns/three_clipped.yaml   (writes runs/campaign-three-clipped/)
# The clip holds d on +-d_max for 0.3 % of the cycles. The Kalman innovation nu^2/S is then
# capped at 9 on those cycles (its S is dominated by the disturbance), its bands sit on the
# cap, and any fault that adds to the innovation there crosses them: that method's figures
# here measure the clip, not the method.
# Every fault family runs at each size on each agent in turn, on the same 30 fault seeds:
# the same commands, disturbances and quantisation for every method.
name: three-clipped
description: >-
  campaigns/three.yaml with the disturbance clipped at d_max, as in the scenarios and in the
  thresholds of hil-fdi calibrate. Everything else is the same.
system: paper            # a preset of the package (gateway/presets/paper.yaml) or a path
duration: 20.0           # s per fault run
onset: 5.0               # s; the fault stays to the end of the run (fault_duration: none)
warmup: 1.0              # s ignored at the start of every run, for every method
false_alarm_target: 1.0  # alarms per fault-free hour (any agent), the same for every method
disturbance: clipped     # as the scenarios: |d| <= d_max, 0.3 % of the cycles on the bound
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
