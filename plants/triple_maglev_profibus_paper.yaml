# The paper's triple-maglev platform with its network as the paper configured
# it (Pizá, Salt, Sala, Cuenca, IEEE TCST, DOI 10.1109/TCST.2012.2222883,
# Section V): Profibus-DP at 187.5 kbit/s, asynchronous, two nodes -- the
# CompactRIO's cRIO PB module as bus master (it runs the local loops and
# holds the measurements) and a ComSoft DFProfi-II DP card in the PC, the one
# slave, which runs the remote controller.  `maglevctl bus` derives the delay
# distribution; the reproduction page compares it with Table I.
# plants/triple_maglev_profibus.yaml is the 1.5 Mbit/s what-if with one slave
# per maglev.  Otherwise as plants/triple_maglev.yaml.  SI units throughout.
name: triple_maglev_profibus_paper
description: Triangular platform under three maglevs, Profibus-DP at 187.5 kbit/s as the paper configured it

platform:
  kind: rigid
  mass: 0.406            # kg, "including load" (paper appendix)
  inertia:
    Jxx: 0.00293         # kg m^2
    Jyy: 0.00293
    Jzz: 0.00541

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
  profibus:
    baud: 187500           # bit/s: "a bus rate of 187.5 kbit/s with asynchronous operation"
    slaves:
      # The PC's DFProfi-II card, the only DP slave.  Its data are ours (the
      # paper prints no byte counts): the three gaps y (float32) and the
      # master's delay count d (uint32) to the PC, the three references r
      # (float32) back.
      - {name: pc_dfprofi2, inputs: 12, outputs: 16}
    # bus: every bus parameter takes the standard default at 187.5 kbit/s
    # (T_SYN 33, min/max T_SDR 11/60, T_SL 100, T_ID1 37, T_ID2 60).
    master:
      # The time from the bus cycle that carries y to the PC to the write of r
      # (the PC's computation and the cRIO program's cycle) is not fixed by
      # the configuration.  Here it is 0: the bus alone.  At 187.5 kbit/s one
      # bus cycle is 5.0 ms and FREEZE -> UNSYNC costs 12.5 ms, so the model
      # gives d = 3 every period, and no non-negative master term can reach
      # Table I's d = 1 (8.21 %): a calibration (maglevctl.network.calibrate)
      # finds the best at 0, total variation 80.5 points.  The reproduction
      # page states this; plants/triple_maglev_profibus.yaml is the 1.5 Mbit/s
      # what-if whose calibrated master term does reach Table I.
      cycle: 0.0
      spread: 0.0

kalman:
  V: 0.0062              # process noise, V * I
  W: 0.01                # measurement noise, W * I [V^2]

local_design:
  # The paper's constant mixed-sensitivity weights (order-3 controllers).
  W1: 1.0
  W2: 0.2
  W3: 0.6
  gamma_backoff: 0.01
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
