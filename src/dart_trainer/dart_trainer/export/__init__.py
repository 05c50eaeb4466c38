"""Export recorded sessions to other ecosystems' dataset formats (issue 13).

Modules:

- episodes   the frames every format takes, from dart_trainer.dataset (one episode per bag)
- lerobot    LeRobot's v3.0 layout with pyarrow and PyAV (LeRobot does not co-install)
- robomimic  robomimic's HDF5 layout with h5py
- video      MP4 encoding as LeRobot does it; stats  LeRobot's feature statistics
- cli        `ros2 run dart_trainer export --format lerobot|robomimic SESSION... OUT`
"""
