# Six-actuator system: the aileron system of Cao et al. (Actuators 2022, 11, 113), Figure 1 and
# Section 2: "The system has three ailerons, and each aileron is driven by two actuators", in a
# hybrid actuation system of power-by-wire actuators (EMA, EHA) and traditional EHSAs.
#
# What is the paper's and what is ours:
# - The paper's: three ailerons x two actuators; the three actuator kinds and their Section 5
#   models (`parameters: paper` builds them from the datasheet parameters that reproduce the
#   printed matrices, gateway.builders.paper_parameters_<kind>; EHA with our reading of the
#   garbled B_f3, see paper.yaml).
# - Ours: which kinds drive which aileron (the paper does not say): a heterogeneous pair per
#   surface, every kind on two surfaces,
#     aileron 1: agent 1 EMA  + agent 2 EHSA
#     aileron 2: agent 3 EHSA + agent 4 EHA
#     aileron 3: agent 5 EHA  + agent 6 EMA
# - Ours: the second actuator of each kind is not a bit-identical twin of the first (the
#   isolation between two identical actuators that both see the same commands would not tell
#   a design property from a coincidence). It is the paper's actuator with one parameter 5 %
#   above nominal, a manufacturing tolerance (`parameter_scale`):
#     agent 3 EHSA: valve flow gain K_Q x 1.05
#     agent 5 EHA:  motor winding resistance R_EH x 1.05
#     agent 6 EMA:  motor winding resistance R_EM x 1.05
# - Ours, as in paper.yaml: position_resolution, disturbance_bound, reference_bandwidth_hz per
#   kind (the same values; 5 % on one parameter changes the DC gains by at most a few %).
# - One agent per actuator (six agents): the paper puts one agent per aileron; with two
#   different actuators on one surface each actuator needs its own model, so each is an agent.
frame_period: 0.001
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
# Topology (ours; the paper's Figure 2 is not in the text): a ring, NOT complete. Each agent
# sees the partner on its own surface and one actuator of the adjacent surface:
#   1 - 2 = 3 - 4 = 5 - 6 = 1     ("-" same aileron, "=" adjacent ailerons)
# so every agent's fault is monitored by three gateways (its own and its two neighbours'),
# each gateway handles 3 of the 6 agents (z_i has 3 components, as in the paper's 3-agent case)
# and losing any one gateway still leaves two that watch each agent. A chain (1..6 without the
# 6-1 link) would leave agents 1 and 6 watched by two gateways only; the 6-1 link closes the
# ring across aileron 3 and aileron 1 (a choice for even coverage, not a claim about the
# physical layout, which the paper's Figure 1 shows only as a picture).
# The order of each list is the order of the components of z_i after y_i.
topology:
  1: [2, 6]
  2: [1, 3]
  3: [4, 2]
  4: [3, 5]
  5: [6, 4]
  6: [5, 1]
