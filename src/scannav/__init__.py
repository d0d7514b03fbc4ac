"""scannav: SCAN, a self-trained controller for autonomous navigation (deep RL on RGB-D), with an embedded simulator."""

__version__ = "0.1.0"
