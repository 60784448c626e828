"""amtlog: load-parameter and clutch estimation from AMT soft-starter start-up recordings."""

__version__ = "0.1.0"
