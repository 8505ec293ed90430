# Default preset: the three aileron actuators of Cao et al. (Actuators 2022, 11, 113), Section 5.
# Units are the paper's (not stated there): u and f in command units, y in the model's position
# units. B_f = B_u and D_d = D_f = 0 for every agent, as in the paper.
#
# position_resolution: LSB of the position signal on the bus (32-bit signed), chosen from the
#   signal's range: about 5x the DC gain of a full-scale command (|u| + |f| <= 1.5).
# disturbance_bound: admissible |d| (the set C of equation (41)). The paper gives the
#   disturbances only as figures; we size each so that its low-frequency effect on the position
#   is 5 % of a unit command's (|G_d(0)| d_max = 0.05 |G_u(0)|). This is our choice.
# reference_bandwidth_hz: corner of the first-order reference M(z) that residual j must track
#   (K M(z) in docs/paper.md, "γ1 ≥ 1 with a static K"); chosen per agent from its
#   fault-to-position response.
frame_period: 0.001
agents:
  - id: 1
    name: EMA (aileron 1)
    kind: EMA
    # states: current, speed, position
    A:
      - [-130.7506, -38.9831, 0.0]
      - [563.3803, -3.5211, -1.3204e+10]
      - [0.0, 0.0009, 0.0]
    B_u: [242.1307506, 0.0, 0.0]
    B_d: [0.0, -880.281690140845, 0.0]
    C: [[0.0, 0.0, 1.0]]
    position_resolution: 2.0e-16
    disturbance_bound: 0.06
    # EMA fault-to-position response is flat to its 20.8 Hz electrical pole: track at 5 Hz.
    reference_bandwidth_hz: 5.0
  - id: 2
    name: EHSA (aileron 2)
    kind: EHSA
    # states: position, velocity, load pressure, spool
    A:
      - [0.0, 1.0, 0.0, 0.0]
      - [-1.8182e+6, -181.8182, 2.673e-5, 0.0]
      - [0.0, -3.2e+10, -598.6395, 5.8776e+13]
      - [0.0, 0.0, 0.0, -1000.0]
    B_u: [0.0, 0.0, 0.0, 3.04]
    B_d: [0.0, -0.018181818, 0.0, 0.0]
    C: [[1.0, 0.0, 0.0, 0.0]]
    position_resolution: 1.0e-11
    disturbance_bound: 2.2e+4
    # EHSA response is flat to ~66 Hz: track at 5 Hz like the EMA.
    reference_bandwidth_hz: 5.0
  - id: 3
    name: EHA (aileron 3)
    kind: EHA
    # states: motor current, motor speed, position, velocity, pressure
    A:
      - [-72.9167, -63.9881, 0.0, 0.0, 0.0]
      - [0.0, -98.5510, 0.0, 0.0, -9.95e-5]
      - [0.0, 0.0, 0.0, 1.0, 0.0]
      - [0.0, 0.0, -1.8182e+6, -181.8182, 2.67e-5]
      - [0.0, 3464597.4010, 0.0, -3.2e+15, -435.3741]
    # B_u3 = B_f3 is garbled in the paper ("[297.62456.630 0 0]^T" for a 5-vector). We read it
    # as [297.6245, 6.630, 0, 0, 0]: a reading of a garbled source, not a printed value. With
    # A3[1,0] = 0 the second entry is the only path from u to the position.
    B_u: [297.6245, 6.630, 0.0, 0.0, 0.0]
    B_d: [0.0, 0.0, 0.0, -0.0182, 0.0]
    C: [[0.0, 0.0, 1.0, 0.0, 0.0]]
    position_resolution: 2.0e-17
    disturbance_bound: 0.04
    # EHA position integrates the command above 0.0015 Hz (pole at -0.0093 rad/s): its own
    # bandwidth would give detection delays of minutes, so the reference is set at 2 Hz and the
    # filter differentiates; 2 Hz keeps the quantisation noise gain small.
    reference_bandwidth_hz: 2.0
# Topology: who each agent sees. Omitted: every agent sees all others (the paper's default).
# topology:
#   1: [2, 3]
#   2: [1, 3]
#   3: [1, 2]
