# Protocol profiles of the experiment (dart_bringup.config.Profile; every field is required
# here, an override file may give any subset). Select one with `experiment --profile NAME`;
# `experiment --config FILE` lays a YAML of the same fields over it.
paper:  # the paper's HSR sizes (Sec. 5.2): 10 + 30 demonstrations, 20 evaluations, 3 seeds
  demos_initial: 10
  demos_more: 30
  demos_val: 5  # early stopping only: every fit trains on all its demonstrations
  evaluations: 20
  evaluation: inprocess  # the graph's outcomes in one process (tests/test_evaluate.py)
  seeds: [0, 1, 2]
  epochs: 30
  horizon: 120
  methods: [bc, dart3, dart6, isotropic, dagger, dagger_b]
quick:  # make run: minutes on 2 cores
  demos_initial: 4
  demos_more: 8
  demos_val: 2
  evaluations: 45  # Wilson 95% half-width <= 15 points at any rate
  evaluation: inprocess
  seeds: [0]
  epochs: 12
  horizon: 120
  methods: [bc, dart3, dart6, isotropic, dagger, dagger_b]
debug:  # the test suite's: seconds per phase
  demos_initial: 3
  demos_more: 2
  demos_val: 1
  evaluations: 2
  evaluation: graph  # the test suite runs the graph's evaluation end to end
  seeds: [0]
  epochs: 1
  horizon: 40
  methods: [bc, dart3, dart6, isotropic, dagger, dagger_b]
