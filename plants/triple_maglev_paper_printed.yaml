# WARNING: physically inconsistent model, kept to reproduce the paper's
# Experiment 1 (local-only platform falls under load).  The coupled
# platform model is the paper's printed equation (14) evaluated with the
# rig's numbers (reference/README.md).  Its sensor map puts maglev 3 at
# +sin(pi/6) alpha, its torques are not the transpose of its sensor map and
# its force substitution drops the heave term (a pole at 0 instead of an
# unstable heave pole).  Use triple_maglev.yaml for design work.
name: triple_maglev_paper_printed
description: >-
  PHYSICALLY INCONSISTENT - the paper's printed coupled model, equation (14),
  kept only to reproduce the paper's Experiment 1

platform:
  kind: rigid
  mass: 0.406            # kg, "including load" (paper appendix)
  inertia:
    Jxx: 0.00293         # kg m^2
    Jyy: 0.00293
    Jzz: 0.00541
  linear_model:
    A: reference/paper_printed_14_A.csv
    B: reference/paper_printed_14_B.csv
    C: reference/paper_printed_14_C.csv
    source: paper's printed equation (14), physically inconsistent (docs/method.md §2.2)

# Arm 0.117 m; maglev 1 at (0, L), maglevs 2 and 3 at 120 and 240 degrees
# from it: (L cos 210deg, L sin 210deg) and (L cos 330deg, L sin 330deg).
actuators:
  - name: maglev1
    position: [0.0, 0.117]
    R: 4.6               # ohm
    L: 0.052             # H
    K1: -0.56            # N/A
    K2: 98.0             # N/m
    K3: 680.0            # V/m
    Q: 0.5               # V s/m
    voltage_limit: 10.0  # V
  - name: maglev2
    position: [-0.10132497224277932, -0.0585]
    R: 5.0
    L: 0.073
    K1: -0.70
    K2: 98.0
    K3: 700.0
    Q: 0.5
    voltage_limit: 10.0
  - name: maglev3
    position: [0.10132497224277932, -0.0585]
    R: 4.2
    L: 0.032
    K1: -0.82
    K2: 98.0
    K3: 705.0
    Q: 0.5
    voltage_limit: 10.0

sampling:
  T0: 0.005              # s, local period
  N: 4                   # remote period T = N T0 = 20 ms

network:
  # Measured round-trip delays (1.5 million samples), units of T0.
  delays: [1, 2, 3]
  probabilities: [0.0821, 0.723, 0.1949]

kalman:
  V: 0.0062              # process noise, V * I
  W: 0.01                # measurement noise, W * I [V^2]

local_design:
  # The paper's constant mixed-sensitivity weights (order-3 controllers).
  W1: 1.0
  W2: 0.2
  W3: 0.6
  gamma_backoff: 0.01
  # The paper's local controllers match a single-maglev model with the
  # platform mass of its description, 0.423 kg, shared by three maglevs.
  model_mass: 0.141

remote_design:
  theta_search_min: 0.0
  theta_search_max: 200.0
  tolerance: 0.1
  backoff: 0.9
  integral: false

disturbances:
  load:                  # the 8.5 g coin at the centre
    mass: 0.0085
    position: [0.0, 0.0]
    time: 1.0

uncertainty:
  R: 0.05
  L: 0.05
  K1: 0.05
  K2: 0.05
  Q: 0.1
  mass: 0.02
