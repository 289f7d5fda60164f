"""The laboratory above the boat's software and the simulated world: the demo, the fault
campaign (fuzzing, config mutations, signing check, soak), the several-intruder study, the
scenario and site commands, reports and plots, child processes, and the ``usv-intercept``
command line that gathers every subcommand. The only package that imports both
``mav_bridge`` and ``sitl_mock`` (DESIGN sec. 1)."""
