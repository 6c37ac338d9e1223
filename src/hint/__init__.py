"""HINT: Human-INTent INcepTion for robot action policies."""

__version__ = "0.1.0"
