"""Data: the source switch and ``prepare`` (raw demos -> 81-frame episodes, with the frame transforms of
``episodes``), the prepared split format (``prepared_split``) and camera conventions (``cameras``). Raw formats
are read by :mod:`kw.readers`; the embedded source is :mod:`kw.simulation`. Configs: ``kw.data.config``."""
