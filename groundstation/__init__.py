"""Ground station for swarms of Crazyflie quadcopters: optimal event handling by multiple UAVs."""

__version__ = "0.1.0"
