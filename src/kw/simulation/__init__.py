"""The embedded data source: demos in LIBERO's HDF5 schema, physically simulated with robosuite (``simulate``: the
scene ``scene``, the tasks ``tasks``, the scripted policy ``policy``) or drawn with numpy/OpenCV (``procedural``),
and contact sheets of what was made (``task_sheets``). Config: ``kw.simulation.config``."""
