"""camnet command line: launcher, sim runner, monitor, failure injection, config schema."""

__version__ = "0.1.0"
