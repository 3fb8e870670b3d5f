"""Adapters to other RL toolkits (optional extras): ``jaxlc.interop.gymnasium``."""
