# The methods the protocol compares (dart_bringup.config.Method), in report order. They differ
# only in what the injector executes instead of the clean label.
- id: bc
  label: BC
  mode: none
- id: dart3
  label: DART (alpha=3)
  mode: gaussian
  alpha: 3.0
- id: dart6
  label: DART (alpha=6)
  mode: gaussian
  alpha: 6.0
- id: isotropic  # DART (alpha=3)'s trace without its shape
  label: Isotropic
  mode: isotropic
  alpha: 3.0
- id: dagger
  label: DAgger
  mode: dagger
  beta: 0.5
  retrain: every
- id: dagger_b
  label: DAgger-B
  mode: dagger
  beta: 0.5
  retrain: rounds
