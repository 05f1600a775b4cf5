# WHAT-IF, not the paper's configuration: the paper's triple-maglev platform
# (Piza, Salt, Sala, Cuenca, IEEE TCST, DOI 10.1109/TCST.2012.2222883), as
# plants/triple_maglev.yaml, with a Profibus-DP network at 1.5 Mbit/s and one
# DP slave per maglev board instead of the measured delays: `maglevctl bus`
# derives the delay set and probabilities, and every stage designs from them
# (docs/bus.md).  The paper ran 187.5 kbit/s with the cRIO PB module as master
# and the PC's DFProfi-II card as the one slave:
# plants/triple_maglev_profibus_paper.yaml.
# SI units throughout.  The platform's linear model is derived from the
# geometry of the actuators.
name: triple_maglev_profibus
description: Triangular platform under three maglevs, Profibus-DP remote coordinator

platform:
  kind: rigid
  mass: 0.406            # kg, "including load" (paper appendix)
  inertia:
    Jxx: 0.00293         # kg m^2
    Jyy: 0.00293
    Jzz: 0.00541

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
  # No measured delays here: the bus model gives them.  The paper measured
  # d = 1, 2, 3 with 8.21 %, 72.3 %, 19.49 % (plants/triple_maglev.yaml);
  # add those as delays/probabilities and `maglevctl bus` compares the two.
  profibus:
    baud: 1500000          # bit/s
    slaves:                # one DP slave per maglev board, polled in this order
      # inputs: y (float32) and its time stamp (uint32); outputs: r (float32)
      - {name: maglev1, inputs: 8, outputs: 4}
      - {name: maglev2, inputs: 8, outputs: 4}
      - {name: maglev3, inputs: 8, outputs: 4}
    # bus: every bus parameter takes the standard default at 1.5 Mbit/s
    # (T_SYN 33, min/max T_SDR 11/150, T_SL 300, T_ID1 37, T_ID2 150,
    # slave response 32 t_bit); override any of them for another master.
    master:
      # The PC master's read-compute-write time: 1.1 .. 8.1 ms, uniform.  The
      # only quantity not fixed by the configuration: a CALIBRATION, chosen so
      # that the model reproduces the paper's Table I (docs/bus.md, "The rig").
      cycle: 0.0046        # s
      spread: 0.0035       # s, half-width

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
  # The written gain is the deployable one, as on plants/triple_maglev.yaml
  # (docs/remote-design.md): verify's default gate requires its attenuation,
  # amplitude and robustness certificates, which a gain at a fixed
  # theta_design does not carry.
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
