"""The cell's nodes, one module each (the simulator's is sim.py, its physics in sim_node/): thin adapters that declare
their parameters (ros/parameters.py), build what their role uses (experiment/roles.py) and wire their
topics (ros/interfaces.py)."""
