"""The grid's scheduler: units that others wait for start first, cells run once their own unit
is done, and every unit's time in its worker is recorded (the cores' busy fraction)."""

from __future__ import annotations

import time

from demoformer.backends import Unit, busy_fraction, priority, run_units


def test_waited_for_units_start_first_and_spans_are_recorded():
    fillers = [Unit(f"filler{i}", time.sleep, (0.05,)) for i in range(4)]
    cells = [Unit(f"cell{i}", time.sleep, (0.05,), after="pretrain") for i in range(3)]
    units = [*fillers, *cells, Unit("pretrain", time.sleep, (0.3,))]
    order = priority(units)
    assert min(order, key=order.get) == "pretrain"
    spans: dict[str, tuple[float, float]] = {}
    results = run_units(units, "local", 2, spans=spans)
    assert set(results) == set(spans) == {u.key for u in units}
    # it is submitted first; the unit handed to the other worker at the same moment may still
    # start a few microseconds earlier in its own process, but no later filler can
    assert sum(spans[u.key][0] < spans["pretrain"][0] for u in fillers) <= 1
    assert all(spans[c.key][0] >= spans["pretrain"][1] for c in cells)
    wall = max(e for _, e in spans.values()) - min(s for s, _ in spans.values())
    assert 0.3 < busy_fraction(spans, 2, wall) <= 1.0
