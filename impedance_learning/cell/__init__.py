"""The cell as a user runs it: the orchestrator of the node graph, its process supervisor, run directories
and the ``impedance_cell`` command line."""
