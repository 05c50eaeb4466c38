# Protocol profiles of the experiment (dart_bringup.config.Profile; every field is required
# here, an override file may give any subset). Select one with `experiment --profile NAME`;
# `experiment --config FILE` lays a YAML of the same fields over it.
paper:  # the paper's HSR sizes (Sec. 5.2): 10 + 30 demonstrations; 5 seeds x 100 starts
  demos_initial: 10
  demos_more: 30
  demos_val: 5  # early stopping only: every fit trains on all its demonstrations
  evaluations: 100  # Wilson 95% half-width <= 4.4 points over 5 seeds (500 starts)
  evaluation: inprocess  # the graph's outcomes in one process (tests/test_evaluate.py)
  seeds: [0, 1, 2, 3, 4]
  epochs: 30
  horizon: 150  # the expert at 0.12 m/s: 93 steps on average, 38 of 40 within 150
  trunk: default  # the pretrained conv trunk (dart_bringup.pretrain), shared by every method
  # The expert's top speed well inside the 0.2 m/s limits, so the clip keeps ~94% of
  # 3 x Sigma_hat (at the limit: 64-74%; docs/results/hsr_power/).
  supervisor_params: {top_speed: 0.12}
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
