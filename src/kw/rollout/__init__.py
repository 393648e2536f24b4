"""Rollout: instruction + first frame -> key frames -> gaps -> in-between frames -> full videos, per held-out
episode (``rollout``). Config: ``kw.rollout.config``."""
