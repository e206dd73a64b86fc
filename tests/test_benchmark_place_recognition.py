"""benchmarks/place_recognition.py: which sequence file a ``--sequences`` name means."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import generalization as gen  # noqa: E402
import place_recognition as pr  # noqa: E402


def test_generalisation_flight_names_resolve_to_their_flight(monkeypatch):
    seen = []
    monkeypatch.setattr(gen, "flight_sequence", lambda flight: seen.append(flight) or Path("x"))
    monkeypatch.setattr(pr, "sim_sequence", lambda *a: pytest.fail("not a preset"))
    assert pr.sequence_path("office_loop_s0_140s", seed=3) == Path("x")
    assert pr.sequence_path("garage_random-walk_s4_300s", seed=0) == Path("x")
    assert seen == [
        gen.Flight("tuning", "office", "loop", 0, 140.0),
        gen.Flight("eval", "garage", "random-walk", 4, 300.0),
    ]
    # the name is the benchmark's own: a flight of its table resolves to the same file name
    assert all(f.name in ("office_loop_s0_140s", "garage_random-walk_s4_300s") for f in seen)


def test_preset_names_stay_presets(monkeypatch):
    monkeypatch.setattr(pr, "sim_sequence", lambda name, seed: Path(f"{name}-{seed}"))
    assert pr.sequence_path("seq3_lit", seed=1) == Path("seq3_lit-1")


def test_unknown_world_is_one_line():
    with pytest.raises(SystemExit, match="unknown flight 'moon_loop_s0_140s': worlds"):
        pr.sequence_path("moon_loop_s0_140s", seed=0)


def test_unknown_preset_is_one_line():
    with pytest.raises(SystemExit, match="unknown sequence 'seq9' .*office_loop_s0_140s"):
        pr.sequence_path("seq9", seed=0)
