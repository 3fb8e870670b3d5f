"""Demonstrations: the scripted expert, the demo file format, generation and recording."""

from jaxlc.demos.expert import ExpertParams, expert_action
from jaxlc.demos.format import DemoFormatError, DemoSet, Episode, load, merge, save

__all__ = ["ExpertParams", "expert_action", "DemoSet", "Episode", "DemoFormatError", "load", "save", "merge"]
