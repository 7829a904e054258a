"""The simulated tasks: the catalog and transfer settings (``catalog``), the seed scheme
(``seeds``), the environment factory and its compiled-model cache (``factory``), and off-screen
rendering (``rendering``)."""
