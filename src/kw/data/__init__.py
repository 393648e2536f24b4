"""Data: the LIBERO HDF5 reader (``libero``), episode transforms (``episodes``), the prepared-dataset format
(``prepared``), the prepare pipeline (``prepare``) and the procedural LIBERO-format source (``procedural``)."""
