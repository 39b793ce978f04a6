"""Individual system (report section IV): estimation, position / path-following control,
curvature velocity profile, Appendix C alternatives and collision avoidance."""
