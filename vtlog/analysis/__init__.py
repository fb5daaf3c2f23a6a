"""Analyses of trained grasp models on recorded episodes: noise sensitivity, attention rollout."""

from __future__ import annotations
