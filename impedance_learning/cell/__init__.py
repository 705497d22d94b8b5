"""The experiment cell: scenarios, runners and the ``impedance_cell`` command line."""
