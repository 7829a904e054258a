"""Demonstrations: the HDF5 store (``store``), its index and summary (``index``), pairs and
padding for the L_bc loss (``pairs``), and collection by experts (``collect``, ``sources``)."""
