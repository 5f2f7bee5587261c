"""The version of the toolbox (one place: the package, the command line, exported C)."""

__version__ = "0.1.0"
