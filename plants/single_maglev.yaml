# One maglev alone (maglev 1 of the paper's rig, docs/method.md §2.1 and 2.3),
# carrying a third of the platform (0.423 kg / 3).  Used for Experiment 1
# of docs/method.md §7 (offset without the integral weight; removed with it).
name: single_maglev
description: Maglev 1 of the paper's rig, alone

platform:
  kind: single
  mass: 0.141            # kg

actuators:
  - name: maglev1
    R: 4.6
    L: 0.052
    K1: -0.56
    K2: 98.0
    K3: 680.0
    Q: 0.5
    voltage_limit: 10.0

sampling:
  T0: 0.005
  N: 4

network:
  delays: [1, 2, 3]
  probabilities: [0.0821, 0.723, 0.1949]

kalman:
  V: 0.0062
  W: 0.01

local_design:
  # The paper's second design: approximate integral action through a
  # first-order W1, Tustin-discretised at T0.
  W1: {num: [1.001, -0.9982], den: [1.0, -0.9997]}
  W2: 0.2
  W3: 0.6
  gamma_backoff: 0.01

disturbances:
  load:
    mass: 0.0085
    position: [0.0, 0.0]
    time: 1.0
