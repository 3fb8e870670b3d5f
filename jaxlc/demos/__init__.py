"""Demonstrations: the scripted expert, the demo file format, generation and recording."""

from jaxlc.demos.expert import ExpertParams, expert_action
from jaxlc.demos.format import DemoFormatError, DemoSet, Episode, load, merge, save

__all__ = ["DemoFormatError", "DemoSet", "Episode", "ExpertParams", "expert_action", "load", "merge", "save"]
