"""Launching DART teleop graphs: the layer on top of the role packages.

launch      processes on a free ROS domain (free_domain, NodeProcess, NodeSpec, Graph)
probe       the nodes tests, benchmarks and scripts talk to a graph through (SimProbe,
            InjectorProbe, Driver, run_graph)
graphs      the collection and evaluation graphs as NodeSpec lists
config      profiles and methods (config/*.yaml), the method registry, the seed scheme
collect, experiment, report, screen   the entry points (`ros2 run dart_bringup ...`)
"""
