# The paper's printed results that maglevctl reproduces, with provenance.
#
# Paper: Pizá, Salt, Sala, Cuenca, "Hierarchical Triple-Maglev Dual-Rate
# Control Over a Profibus-DP Network", IEEE TCST, DOI 10.1109/TCST.2012.2222883.
# Every value is the paper's own printed number or statement, transcribed;
# equation numbers and experiment names are the paper's.  Where the printed
# text is ambiguous the item says so (`ambiguity:`).  Nothing here is a
# result of ours: `maglevctl report --reproduction` computes our side from a
# build and compares.
#
# Fields of an item:
#   id          stable key; `maglevctl.report.reproduction` has one row-builder per id
#   result      what the paper reports, in words
#   provenance  where in the paper (equation, experiment, table, figure)
#   printed     the printed value(s)
#   unit        unit of the printed value(s), where there is one
#   scenario    the simulator's scenario that reproduces an experiment
#   ambiguity   what the printed text leaves open (the row says which reading it takes)
source: "Pizá, Salt, Sala, Cuenca, IEEE TCST, DOI 10.1109/TCST.2012.2222883"
items:
  - id: local_constant
    result: "local H-infinity controller with the constant weights W1 = 1, W2 = 0.2, W3 = 0.6 (mixsyn(G, 1, 0.2, 0.6)), u = G_R(z) e at T0 = 5 ms"
    provenance: "equation (31)"
    printed:
      order: 3
      weights: {W1: 1.0, W2: 0.2, W3: 0.6}
      gain: 10.845
      zeros: [-1.0, 0.878, 0.641]
      poles: [-0.93, [0.54, 0.27], [0.54, -0.27]]   # [re, im] for a complex pole
    ambiguity: "the sign convention of G_R is not stated (the printed gain is positive although K1 < 0), nor which maglev it belongs to (\"as all the local controllers are very similar, the numerical value of just one of them is\" given)"
  - id: local_integral
    result: "local H-infinity controller with the integral weight W_I(z) = (1.001 z - 0.9982)/(z - 0.9997) (mixsyn(G, WI, 0.2, 0.6))"
    provenance: "equation (32)"
    printed:
      order: 4
      W1_num: [1.001, -0.9982]
      W1_den: [1.0, -0.9997]
      gain: 10.74
      zeros: [-1.0, 0.99, 0.88, 0.71]
      poles: [1.0, -0.94, [0.56, 0.28], [0.56, -0.28]]
      transient_s: 2.0      # preliminary experiment: "after a 2-s transient" the error is gone
    ambiguity: "the printed pole is at exactly z = 1 (a true integrator) although the weight's pole is at 0.9997; sign convention and maglev as for (31)"
  - id: coupled_model
    result: "coupled linear model of the platform (9 states: I1..I3, z, z', alpha, alpha', beta, beta')"
    provenance: "equation (14), evaluated with the rig's parameters (plants/reference/paper_printed_14_*.csv)"
    printed:
      csv_A: paper_printed_14_A.csv
      csv_B: paper_printed_14_B.csv
      csv_C: paper_printed_14_C.csv
      n_states: 9
  - id: remote_gain
    result: "remote state-feedback gain on the 21-state lifted model Psi = (plant, local controller states, held references), local controllers (31)"
    provenance: "equation (33)"
    printed:
      shape: [3, 21]
      # As the text reaches us: a first block of 12 columns and a second of 9 per row.
      F:
        - [-5.36, 383.2, -0.63, 44.76, -0.001, -0.008, 0.57, 0.001, 0, 0.22, 0.12, -0.013,
           0.001, 0.044, 0, 0.001, 0.012, 0, 0.104, 0.0004, 0]
        - [-4.75, 349.4, 0.29, -20.32, -0.5, 35.34, -0.003, 0.33, -0.0003, -0.003, -0.120, 0,
           0.194, -2.45, -0.008, -0.001, -0.02, 0, -0.001, 0.06, -0.001]
        - [1.963, 395.7, -0.11, -23.14, -0.19, 40.08, 0.0004, -0.0002, 0.06, 0.0008, 0.037, -0.0001,
           0.0001, 0.007, 0, 0.042, -6.86, -0.004, 0.001, 0, -0.15]
    ambiguity: "the printed layout splits each row over two column blocks (the second block's assignment to rows is as the text shows it); the order of the plant states inside Psi and the controllers' state realisation (MATLAB's) are not printed; no decay rate is printed"
  - id: delay_statistics
    result: "measured round-trip delay occurrences over the Profibus-DP network at 187.5 kbit/s"
    provenance: "Table I"
    printed:
      samples: 1500013
      counts: {1: 123154, 2: 1084502, 3: 292357}
      shares: {1: 0.0821, 2: 0.723, 3: 0.1949}
    unit: "occurrences (share of remote periods)"
    bus_spec: ../triple_maglev_profibus_paper.yaml     # 187.5 kbit/s, cRIO PB master, the PC's DFProfi-II card
    whatif_spec: ../triple_maglev_profibus.yaml       # what-if: 1.5 Mbit/s, one slave per maglev, calibrated master
  - id: remote_only
    result: "H-infinity controllers designed for T = 20 ms \"were, in actual experiments, not able to stabilize even a single maglev in a local configuration with no network delay, even though they were of course stable in the simulations\""
    provenance: "Section VI"
    scenario: remote-only
    printed: {stays_up_rig: false, stable_in_simulation: true, T: 0.020}
    unit: s
  - id: sampling_sensitivity
    result: "additive-uncertainty sensitivity |K/(1+KG)| of a single maglev at T0 = 5 and 20 ms: \"as the sampling time increases, uncertainty in model and sensitivity increases\"; 5 ms is \"the greatest sampling period that could be satisfactorily used\""
    provenance: "Fig. 8"
    printed: {periods: [0.005, 0.020], larger_at_longer_period: true, greatest_usable_T0: 0.005}
    unit: s
  - id: preliminary
    result: "single maglev: (31) holds an equilibrium with a position error; switched online to (32) at t = 10.5 s, the error is gone after a 2-s transient"
    provenance: "preliminary single-maglev experiment (Fig. 9)"
    scenario: preliminary
    printed: {stays_up: true, offset_removed: true, switch_s: 10.5, transient_s: 2.0}
  - id: experiment_1
    result: "platform, local controllers (31) only, no network; 2-euro coin at the centre at t = 2.5 s: the platform drops at t = 5.5 s"
    provenance: "Experiment 1 (Fig. 10)"
    scenario: experiment-1
    printed: {stays_up: false, load_s: 2.5, fall_s: 5.5, fall_after_load_s: 3.0}
    unit: s
  - id: experiment_2
    result: "the same with the integral local controllers (32): oscillations of increasing amplitude, the platform falls"
    provenance: "Experiment 2 (Fig. 10)"
    scenario: experiment-2
    printed: {stays_up: false}
  - id: experiment_3
    result: "hierarchical: local (31) + remote gain (33), no remote integrator; load at t = 1.75 s: a new stable equilibrium with position error"
    provenance: "Experiment 3 (Fig. 11)"
    scenario: experiment-3
    printed: {stays_up: true, offset_removed: false, load_s: 1.75}
  - id: experiment_4
    result: "hierarchical with the remote integrator (34), gain 3 x 24: stays up, no position error after the load"
    provenance: "Experiment 4 (Fig. 11)"
    scenario: experiment-4
    printed: {stays_up: true, offset_removed: true, gain_shape: [3, 24]}
