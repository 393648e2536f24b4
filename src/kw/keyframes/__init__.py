"""Key frames: the N-D chord-normalised RDP and Uniform selection (``rdp``, pure on arrays), the stage logic
that applies them to prepared splits and writes ``data/keyframes`` (``select``), and its figures
(``figures``). Config: ``kw.keyframes.config``."""
