"""The DART teleop interface contract (docs/interface.md) as code.

The ground every other package stands on: topic and service names (`names`), QoS profiles
(`qos`), the action vector and its limits (`actions`), Sigma and its validation (`sigma`),
message <-> array conversions (`messages`), the status messages (`status`), the session
manifest (`manifest`), parameter tables (`params`), the node main loop (`node_main`), the
supervisor registry (`supervisors`), the episode keys (`keys`) and the base of human sources
(`human`).
No MuJoCo, no torch.
"""
