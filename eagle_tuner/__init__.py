"""eagle_tuner: browser-based LQR gain tuning, simulation and telemetry for the EAGLE quadcopter."""

__version__ = "0.1.0"
