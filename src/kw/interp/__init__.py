"""The FILM interpolator (``film``): feature pyramid, bidirectional flow, warping, fusion; trainable.
Config: ``kw.interp.config``."""
