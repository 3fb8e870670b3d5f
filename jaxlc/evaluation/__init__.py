"""Evaluation of policies, below training: reference policies, on-device episodes, the
decision rules of trained Q-networks, held-out evaluation and its statistics."""
