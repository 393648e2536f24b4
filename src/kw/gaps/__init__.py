"""The gap estimator: a ResNet on two key frames -> the number of frames between them, and the normalisation of
predicted gaps to the episode length (``model``). Config: ``kw.gaps.config``."""
