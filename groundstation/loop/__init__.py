"""The fixed-rate fleet control loop: fleet, clocks, scheduling priority, flight state machine."""
