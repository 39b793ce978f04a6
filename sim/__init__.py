"""Simulator: Crazyflie 2.x physics (report eq. 6-13), onboard firmware model, simulated mocap and faults.

params (QuadParams: Crazyflie 2.1 constants with sources), config (SimConfig, FaultSpec: the
`[sim]` table), dynamics (rigid body, RK4), firmware (PID loops, watchdog, thrust lock,
battery, estimator; numba), kernel (the compiled loop), faults (fault schedule), world
(SimWorld: state, inbox, read-out, events), mocap (SimMocap PoseSource). The Driver adapter
is drivers/sim.py (SimDriver, make_sim_fleet); sim/crtp serves the world over CRTP/UDP.
"""
