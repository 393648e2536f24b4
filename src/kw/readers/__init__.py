"""Readers of raw demonstrations: LIBERO's HDF5 task files (``libero``, also its writer), LeRobot datasets
(``lerobot``, ``lerobot_info``, ``lerobot_keys``; video features through ``media``), and the guarded child process
that reads untrusted files with a time limit (``guarded``)."""
