"""Failure phases: which phase of a manipulation an episode reached, from Meta-World's info."""

from __future__ import annotations

import numpy as np

from demoformer.evaluation.phases import PHASES, PhaseTracker, phase_counts


def _step(tracker: PhaseTracker, z: float, **info: float) -> None:
    obs = np.zeros(39)
    obs[6] = z
    tracker.update(obs, {"success": 0.0, "obj_to_target": 0.3} | info)


def test_each_phase_is_the_first_one_not_reached() -> None:
    tracker = PhaseTracker(start_z=0.02)
    _step(tracker, 0.02)
    assert tracker.phase(lifts=True) == "reach"
    _step(tracker, 0.02, near_object=1.0)
    assert tracker.phase(lifts=True) == "grasp"
    _step(tracker, 0.03, grasp_success=1.0)
    assert tracker.phase(lifts=True) == "lift" and tracker.phase(lifts=False) == "place"
    _step(tracker, 0.15, obj_to_target=0.1)
    _step(tracker, 0.02)
    assert tracker.phase(lifts=True) == "place"
    assert tracker.record(lifts=True) == {
        "phase": "place", "max_lift": 0.13, "closest_to_target": 0.1,
    }  # fmt: skip
    _step(tracker, 0.02, success=1.0)
    assert tracker.phase(lifts=True) == "success"


def test_counts_list_every_phase_in_order() -> None:
    assert list(phase_counts(["place", "success", "place"])) == list(PHASES)
    assert phase_counts(["place", "success", "place"])["place"] == 2
