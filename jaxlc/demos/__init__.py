"""Demonstrations: the scripted expert, the demo file format, generation and recording."""

from jaxlc.demos.expert import ExpertParams, expert_action
from jaxlc.demos.format import DemoFormatError, DemoSet, load, merge, save

__all__ = ["ExpertParams", "expert_action", "DemoSet", "DemoFormatError", "load", "save", "merge"]
