"""The paper's MuJoCo locomotion experiment (Laskey et al., CoRL 2017, Sec. 5.1), ROS-free.

Supervisors are linear policies trained here by Augmented Random Search (`ars`); the protocol
(`protocol`) runs Behavior Cloning, DAgger, DAgger-B, isotropic Gaussian noise and DART on
Gymnasium's MuJoCo v5 environments with the project's own noise models (`dart_teleop.noise`)
and DART estimates (`dart_trainer.dart_math`).
"""
