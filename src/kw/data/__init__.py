"""Data: sources in LIBERO's HDF5 schema (the LIBERO reader/writer ``libero``; the embedded simulators
``simulate`` + ``sim_*`` (robosuite) and ``procedural``), ``prepare`` (demos -> 81-frame episodes, with the
frame transforms of ``episodes``), the prepared split format (``prepared_split``) and camera conventions
(``cameras``). Configs: ``kw.data.config``."""
