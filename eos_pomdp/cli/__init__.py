"""eos_pomdp.cli — the command line ``eos-pomdp`` (:func:`eos_pomdp.cli.main.main`): argument parsing only."""
