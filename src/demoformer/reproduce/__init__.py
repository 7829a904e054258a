"""The reproduction: profiles (``profiles``), the grid of units (``grid``), the whole run
(``run``), and the results table, figures and report (``results``, ``figures``, ``report``)."""
