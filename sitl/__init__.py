"""The vehicle: thesis quadcopter dynamics behind a MAVLink 2 endpoint, recording every flight to MCAP."""
__version__ = "0.1.0"
