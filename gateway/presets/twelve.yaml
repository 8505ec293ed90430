# Twelve actuators in a ring: six.yaml's six, and six more whose tolerance parameter (R_EM,
# K_Q or R_EH, the one six.yaml varies for the kind) is a further 1 % up, so that no two agents
# are the same (as gateway.store.config.replicated_system builds them for `hil-fdi bench
# --design`). Each gateway monitors itself and its two neighbours in the ring.
#
# The frame period is 2 ms, not six.yaml's 1 ms: on the CAN FD layout generated for it
# (`hil-fdi dbc --config twelve.yaml`; 12 positions and one 24-byte SYNC per period, 24
# gateway frames every 10 periods) 1 ms would load 1/5 Mbit/s to 89 % with worst-case stuffing,
# over the 80 % a bus plan accepts; 2 ms loads it to 45 %.
frame_period: 0.002
agents:
  - {id: 1, name: EMA (aileron 1), kind: EMA, parameters: paper,
     position_resolution: 2.0e-16, disturbance_bound: 0.06, reference_bandwidth_hz: 5.0}
  - {id: 2, name: EHSA (aileron 1), kind: EHSA, parameters: paper,
     position_resolution: 1.0e-11, disturbance_bound: 2.2e+4, reference_bandwidth_hz: 5.0}
  - {id: 3, name: EHSA (aileron 2), kind: EHSA, parameters: paper, parameter_scale: {K_Q: 1.05},
     position_resolution: 1.0e-11, disturbance_bound: 2.2e+4, reference_bandwidth_hz: 5.0}
  - {id: 4, name: EHA (aileron 2), kind: EHA, parameters: paper,
     position_resolution: 2.0e-17, disturbance_bound: 0.04, reference_bandwidth_hz: 2.0}
  - {id: 5, name: EHA (aileron 3), kind: EHA, parameters: paper, parameter_scale: {R_EH: 1.05},
     position_resolution: 2.0e-17, disturbance_bound: 0.04, reference_bandwidth_hz: 2.0}
  - {id: 6, name: EMA (aileron 3), kind: EMA, parameters: paper, parameter_scale: {R_EM: 1.05},
     position_resolution: 2.0e-16, disturbance_bound: 0.06, reference_bandwidth_hz: 5.0}
  - {id: 7, name: "EMA (aileron 1) #2", kind: EMA, parameters: paper, parameter_scale: {R_EM: 1.01},
     position_resolution: 2.0e-16, disturbance_bound: 0.06, reference_bandwidth_hz: 5.0}
  - {id: 8, name: "EHSA (aileron 1) #2", kind: EHSA, parameters: paper, parameter_scale: {K_Q: 1.01},
     position_resolution: 1.0e-11, disturbance_bound: 2.2e+4, reference_bandwidth_hz: 5.0}
  - {id: 9, name: "EHSA (aileron 2) #2", kind: EHSA, parameters: paper, parameter_scale: {K_Q: 1.0605},
     position_resolution: 1.0e-11, disturbance_bound: 2.2e+4, reference_bandwidth_hz: 5.0}
  - {id: 10, name: "EHA (aileron 2) #2", kind: EHA, parameters: paper, parameter_scale: {R_EH: 1.01},
     position_resolution: 2.0e-17, disturbance_bound: 0.04, reference_bandwidth_hz: 2.0}
  - {id: 11, name: "EHA (aileron 3) #2", kind: EHA, parameters: paper, parameter_scale: {R_EH: 1.0605},
     position_resolution: 2.0e-17, disturbance_bound: 0.04, reference_bandwidth_hz: 2.0}
  - {id: 12, name: "EMA (aileron 3) #2", kind: EMA, parameters: paper, parameter_scale: {R_EM: 1.0605},
     position_resolution: 2.0e-16, disturbance_bound: 0.06, reference_bandwidth_hz: 5.0}
topology:
  1: [2, 12]
  2: [3, 1]
  3: [4, 2]
  4: [5, 3]
  5: [6, 4]
  6: [7, 5]
  7: [8, 6]
  8: [9, 7]
  9: [10, 8]
  10: [11, 9]
  11: [12, 10]
  12: [1, 11]
