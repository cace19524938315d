"""The stages as data: one registry that every module asks, refusals instead of fallbacks, and a reward
term over new state as a change in two places."""

from __future__ import annotations

import dataclasses
import difflib
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from warpkick import stages
from warpkick.config import stage_config
from warpkick.kernels import observations, rewards
from warpkick.sim.task import step_weights

ROOT = Path(__file__).resolve().parents[1]


def test_the_four_stages_chain_and_name_what_they_use():
    assert list(stages.STAGES) == ["chase", "kick", "distill", "adapt"]
    chain = [s.init_from for s in stages.STAGES.values()]
    assert chain == [None, "chase", None, "distill"]  # a student starts fresh and learns from a teacher
    assert stages.stage("distill").teachers == ("chase", "kick")
    assert stages.stage("kick").warm_starts == ("chase", "kick") and stages.stage("chase").warm_starts == ("chase",)
    assert [s.algorithm for s in stages.STAGES.values()] == ["ppo", "ppo", "dagger", "np3o"]
    assert stages.IMPLEMENTED == tuple(stages.STAGES) and stages.evaluable() == tuple(stages.STAGES)
    for s in stages.STAGES.values():
        assert s.reward_column in rewards.STAGE_COLUMNS or (s.reward_column is None and s.teachers)
        assert set(s.observations.values()) <= set(observations.GROUPS)
    assert stages.stage("distill").observations == {"actor": "history", "teacher": "teacher"}
    assert [s.noisy_perception for s in stages.STAGES.values()] == [False, False, True, True]


def test_a_stage_scores_with_its_own_column_and_a_student_with_its_teachers():
    for name in ("chase", "kick"):
        cfg = stage_config(name, "cpu", smoke=True)
        assert (step_weights(cfg, {}) == rewards.step_weights(name, cfg.sim.control_dt)).all()
    student = stage_config("distill", "cpu", smoke=True)
    for teacher in stages.stage("distill").teachers:
        student.dagger.teacher_stage = teacher
        assert (step_weights(student, {}) == rewards.step_weights(teacher, student.sim.control_dt)).all()
    student.dagger.teacher_stage = ""
    with pytest.raises(ValueError, match="its teacher is a 'chase' or 'kick' checkpoint, not 'unset'"):
        step_weights(student, {})
    chase, kick = (dict(zip(rewards.TERM_NAMES, rewards.step_weights(c, 1.0))) for c in ("chase", "kick"))
    assert chase["feet_yaw"] == -1.0 and kick["feet_yaw"] == 0.0  # the columns differ; neither stands in for the other


def test_an_unknown_stage_or_weight_column_is_refused(monkeypatch):
    with pytest.raises(ValueError, match="unknown stage 'dribble'; stages: chase, kick, distill, adapt"):
        stages.stage("dribble")
    monkeypatch.setitem(stages.STAGES, "adapt", dataclasses.replace(stages.stage("adapt"), implemented=False))
    with pytest.raises(ValueError, match="stage 'adapt' is not implemented yet; available: "):
        stages.trainable("adapt")
    with pytest.raises(ValueError, match="not implemented yet"):
        stage_config("adapt", "cpu", smoke=True)
    with pytest.raises(ValueError, match="scores with its teacher's reward column but names no teachers"):
        dataclasses.replace(stages.stage("distill"), teachers=())
    with pytest.raises(ValueError, match="no column for stage 'adapt'"):
        rewards.REWARD_TABLE[0].weight("adapt")  # no fallback onto another column
    with pytest.raises(ValueError, match="the reward table has no column 'dribble'"):
        dataclasses.replace(stages.stage("kick"), name="dribble", reward_column="dribble")
    with pytest.raises(ValueError, match=r"unknown observation groups \['lidar'\]"):
        dataclasses.replace(stages.stage("kick"), observations={"actor": "lidar"})


# --- a reward term over new state --------------------------------------------------------------------

# place 1: the new field, declared in its state group
FIELD = '    spin = per_world(wp.vec3, "demo: the ball\'s angular velocity, world frame [rad/s]")\n'
# place 2: the term, its function and its row in the reward table
TERM = '''@wp.func
def ball_spin(s: RewardInputs, w: int, p: RewardParams) -> float:
    return wp.dot(s.ball.spin[w], s.ball.spin[w])


'''
ROW = '    RewardTerm("ball_spin", ball_spin, 0.0, 0.0, R, "|spin|^2"),\n'

# a test-only stage weights the term; the env, its kernels and the reward tests' inputs take it as it is
SCRIPT = '''
import dataclasses, json, sys
import numpy as np, torch, warp as wp
sys.path.insert(0, "tests")
import test_kernels_rewards as reward_tests
from warpkick import quiet_warp, stages
from warpkick.config import stage_config
from warpkick.kernels import rewards
from warpkick.sim.env import StrikerEnv

quiet_warp()
wp.set_device("cpu")
stages.STAGES["spin_demo"] = dataclasses.replace(stages.STAGES["chase"], name="spin_demo", summary="test only")
cfg = stage_config("spin_demo", "cpu", smoke=True)
cfg.sim.nworld, cfg.sim.device = 3, "cpu"
cfg.task.reward_weights = {"ball_spin": -0.5}
env = StrikerEnv(cfg)
env.reset()
spin = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 0.0], [0.0, 0.0, 3.0]], np.float32)
env.state.task.ball.spin.assign(spin)
env.step(torch.zeros(3, 23))
k = rewards.TERM_NAMES.index("ball_spin")
s = reward_tests.random_state(0)
_, (terms, _, _, _) = reward_tests.run(s, rewards.step_weights("chase", 0.02), 0)
print(json.dumps({"env": env.scorer.scores.terms.numpy()[:, k].tolist(), "weight": float(env.scorer.step_weight_np[k]),
                  "dt": cfg.sim.control_dt, "chase": float(rewards.step_weights("chase", 1.0)[k]),
                  "random": terms.numpy()[:, k].tolist(), "expected": (s["spin"] ** 2).sum(1).tolist()}))
'''


def insert_after(text: str, pattern: str, addition: str) -> str:
    match = re.search(pattern, text, re.DOTALL)
    assert match, f"anchor {pattern!r} not found: update the demo to the module"
    return text[:match.end()] + addition + text[match.end():]


def test_a_reward_term_over_new_state_is_a_change_in_two_places(tmp_path):
    for folder in ("warpkick", "tests"):
        shutil.copytree(ROOT / folder, tmp_path / folder, ignore=shutil.ignore_patterns("__pycache__"))
    types_py, rewards_py = tmp_path / "warpkick/kernels/types.py", tmp_path / "warpkick/kernels/rewards.py"
    types_py.write_text(insert_after(types_py.read_text(), r'class Ball:\n    """.*?"""\n', "\n" + FIELD))
    text = insert_after(rewards_py.read_text(), r"\n\n(?=@dataclasses.dataclass\(frozen=True\)\nclass RewardTerm)",
                        TERM)
    rewards_py.write_text(insert_after(text, r'RewardTerm\("feet_distance".*?\n', ROW))
    changed = {}
    for path in sorted((tmp_path / "warpkick").rglob("*.py")):
        original = (ROOT / path.relative_to(tmp_path)).read_text().splitlines()
        added = [line for line in difflib.unified_diff(original, path.read_text().splitlines(), n=0)
                 if line.startswith(("+", "-")) and not line.startswith(("+++", "---"))]
        if added:
            changed[str(path.relative_to(tmp_path))] = added
    assert set(changed) == {"warpkick/kernels/types.py", "warpkick/kernels/rewards.py"}
    assert all(line.startswith("+") for lines in changed.values() for line in lines)  # additions only

    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", SCRIPT], cwd=tmp_path, env=env, capture_output=True, text=True, check=False,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["env"] == pytest.approx([0.0, 5.0, 9.0])  # the env allocated the field, the kernel read it
    assert result["weight"] == pytest.approx(-0.5 * result["dt"]) and result["chase"] == 0.0
    assert result["random"] == pytest.approx(result["expected"], rel=1e-5)  # the tests' inputs include it
