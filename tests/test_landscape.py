"""The reward landscape: the kick design pays most for a goalward kick; the paper's design does not
pay walking to the ball above the stand it teaches (which is why it learned to stand)."""

from __future__ import annotations

from pathlib import Path

import pytest

from warpkick.eval.landscape import BEHAVIOURS, LandscapeConfig, markdown, ordering_holds, run_landscape

ROOT = Path(__file__).resolve().parents[1]
STAND = ROOT / "checkpoints" / "kick-paper" / "checkpoint.pt"  # the stand the paper's design learned


@pytest.fixture(scope="module")
def landscape():
    cfg = LandscapeConfig(designs=("default", "paper"), driver=str(ROOT / "checkpoints" / "chase" / "checkpoint.pt"),
                          stand_driver=str(STAND), worlds=32, seconds=8.0, device="cpu")
    return run_landscape(cfg)


def test_the_kick_design_pays_most_for_a_goalward_kick(landscape):
    checks = landscape["ordering"]["default"]
    assert len(checks) == 6 and all(checks.values()), markdown(landscape)


def test_the_papers_design_pays_a_learned_stand_above_walking_to_the_ball(landscape):
    checks = landscape["ordering"]["paper"]
    assert not checks["walk_through > stand"], markdown(landscape)
    assert not checks["approach > walk_through"]  # its tracking aims at the ball, from any side


def test_every_behaviour_is_scored_per_term(landscape):
    rows = landscape["table"]["default"]
    assert set(rows) == set(BEHAVIOURS)
    kick = rows["kick_goalward"]
    assert kick["terms_per_s"]["ball_velocity"] > 1.0  # the scripted kicks were credited
    assert rows["kick_own_goal"]["terms_per_s"]["ball_velocity"] < 0.0
    assert rows["fall"]["falls"] > rows["stand"]["falls"]
    assert kick["raw_per_s"] == pytest.approx(kick["reward_per_s"])  # the kick design does not clip
    total = sum(kick["terms_per_s"].values())
    assert total == pytest.approx(kick["raw_per_s"], rel=1e-4, abs=1e-4)


def test_ordering_compares_values():
    rows = {b: {"value": v} for b, v in zip(BEHAVIOURS, (1.0, 2.0, 3.0, 4.0, 0.5, 0.0))}
    assert all(ordering_holds(rows).values())
    rows["stand"]["value"] = 2.5
    assert not ordering_holds(rows)["walk_through > stand"]
