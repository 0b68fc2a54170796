"""The ``hdpg`` command line (installed as ``hdpg.cli``): one module per command."""
