"""The group system as a client of the loop: group system, mission script, pattern, experiments, flight log."""
