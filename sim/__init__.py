"""Simulator: Crazyflie 2.x physics (report eq. 6-13), onboard firmware model, simulated mocap and faults."""
