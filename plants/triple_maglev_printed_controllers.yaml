# The paper's triple-maglev platform with the paper's own printed local
# controllers instead of ours: (31) on all three maglevs, and (32) for the
# integral variant (Pizá, Salt, Sala, Cuenca, IEEE TCST,
# DOI 10.1109/TCST.2012.2222883).  The paper prints one controller "as all
# the local controllers are very similar"; its zeros 0.878, 0.641 are
# maglev 1's stable plant poles, so (31) is maglev 1's, here used on every
# maglev as the paper's text allows.  The printed gains are positive although
# K1 < 0: they stabilise with v = G_R (y - r) (error: y-r below), which
# `maglevctl report` checks on each maglev's model.  design-remote designs
# the remote level around these controllers.  Otherwise as
# plants/triple_maglev.yaml.
name: triple_maglev_printed_controllers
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
  # Measured round-trip delays (1.5 million samples), units of T0.
  delays: [1, 2, 3]
  probabilities: [0.0821, 0.723, 0.1949]

kalman:
  V: 0.0062              # process noise, V * I
  W: 0.01                # measurement noise, W * I [V^2]

local_design:
  # The weights the printed controllers were made with (mixsyn(G, 1, 0.2, 0.6));
  # design-local reports each given controller's weighted norm under them.
  W1: 1.0
  W2: 0.2
  W3: 0.6
  gamma_backoff: 0.01
  # The paper's local controllers match a single-maglev model with the
  # platform mass of its description, 0.423 kg, shared by three maglevs.
  model_mass: 0.141
  # (31): G_R(z) = 10.845 (z+1)(z-0.878)(z-0.641) / ((z+0.93)((z-0.54)^2 + 0.27^2))
  controllers:
    - actuator: maglev1
      error: y-r
      source: "equation (31)"
      zpk: {gain: 10.845, zeros: [-1.0, 0.878, 0.641], poles: [-0.93, [0.54, 0.27], [0.54, -0.27]]}
    - actuator: maglev2
      error: y-r
      source: "equation (31)"
      zpk: {gain: 10.845, zeros: [-1.0, 0.878, 0.641], poles: [-0.93, [0.54, 0.27], [0.54, -0.27]]}
    - actuator: maglev3
      error: y-r
      source: "equation (31)"
      zpk: {gain: 10.845, zeros: [-1.0, 0.878, 0.641], poles: [-0.93, [0.54, 0.27], [0.54, -0.27]]}
  # (32): G_R(z) = 10.74 (z+1)(z-0.99)(z-0.88)(z-0.71) / ((z-1)(z+0.94)((z-0.56)^2 + 0.28^2))
  integral_controllers:
    - actuator: maglev1
      error: y-r
      source: "equation (32)"
      zpk: {gain: 10.74, zeros: [-1.0, 0.99, 0.88, 0.71], poles: [1.0, -0.94, [0.56, 0.28], [0.56, -0.28]]}
    - actuator: maglev2
      error: y-r
      source: "equation (32)"
      zpk: {gain: 10.74, zeros: [-1.0, 0.99, 0.88, 0.71], poles: [1.0, -0.94, [0.56, 0.28], [0.56, -0.28]]}
    - actuator: maglev3
      error: y-r
      source: "equation (32)"
      zpk: {gain: 10.74, zeros: [-1.0, 0.99, 0.88, 0.71], poles: [1.0, -0.94, [0.56, 0.28], [0.56, -0.28]]}

remote_design:
  # With the printed (31) no remote gain keeps the coin's offset within the
  # default attenuation bound on the uncertainty scenarios; design-remote
  # reports 1.25 x that bound as attainable, so this spec allows 1.3 x.
  attenuation_ratio: 1.3
  theta_search_min: 0.0
  theta_search_max: 200.0
  tolerance: 0.1
  backoff: 0.9
  # The written gain is the deployable one (docs/remote-design.md): the
  # largest decay rate whose gain keeps the offset under the coin no worse
  # than local-only, the reference and coil voltages within limits on the
  # load's invariant ellipsoid, on a scenario set of the uncertainty below.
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
