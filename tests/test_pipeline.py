"""The pipeline: steps from the registry, gates and budgets, legs that resume, interruptions that lose
nothing, pack / unpack, status and cards (the `tiny` preset, on the CPU)."""

from __future__ import annotations

import dataclasses
import json
import signal
from pathlib import Path

import pytest

from warpkick import stages
from warpkick.learn import teacher
from warpkick.learn.__main__ import parse_config
from warpkick.learn.runner import Runner
from warpkick.pipeline import pack, run
from warpkick.pipeline.__main__ import main as pipeline_main
from warpkick.pipeline.state import GateResult, Leg, PipelineError, State
from warpkick.pipeline.steps import PRESETS, graph, pipeline_steps, training_steps


def test_the_steps_follow_the_stage_registry(monkeypatch):
    steps = {s.name: s for s in training_steps()}
    assert list(steps) == ["kick-teacher", "kick-student", "chase-student", "adapt-np3o", "adapt-ppo-1.0",
                           "adapt-ppo-1.5", "chase-adapt-np3o", "chase-adapt-ppo-1.0", "chase-adapt-ppo-1.5"]
    assert steps["kick-teacher"].shipped_source == "chase" and steps["kick-student"].source == "kick-teacher"
    assert steps["chase-student"].side_branch and steps["chase-student"].shipped_reads == ("chase",)
    assert steps["chase-student"].shipped == "chase-student" and not steps["kick-student"].shipped
    # the side branch's student is adapted in its teacher's task by every method, on one budget, no gate
    side = [steps[f"chase-adapt-{m}"] for m in ("np3o", "ppo-1.0", "ppo-1.5")]
    assert all(s.source == "chase-student" and s.task == "chase" and s.side_branch and s.gate is None for s in side)
    assert side[0].inputs == ("chase-student", "chase-cost-limit") and side[1].inputs == ("chase-student",)
    assert side[2].overrides == ("--algorithm", "ppo_fixed", "--ppo-fixed.cost-coefficient", "1.5")
    evals = {e.name: e for e in pipeline_steps() if not e.trains}
    assert evals["chase-cost-limit"].inputs == ("chase-student",)
    assert evals["chase-ablation"].task == "chase" and set(evals["chase-ablation"].inputs) == {
        "chase-adapt-np3o", "chase-adapt-ppo-1.0", "chase-adapt-ppo-1.5", "chase-student"}
    assert evals["chase-ablation"].shipped_reads == ("chase",)  # the chase teacher, which no step trains
    assert evals["ablation"].task == "kick" and "kick-teacher" in evals["ablation"].inputs
    assert evals["chase-adapt-np3o-deploy"].kind == "deploy-chase"
    # each student through the deploy runtime with the odometry trained on its task's motions
    assert evals["deploy"].shipped_reads == ("odometry-kick",)
    assert evals["chase-adapt-np3o-deploy"].shipped_reads == evals["chase-student-deploy"].shipped_reads == ("odometry",)
    budgets = run.PRESETS["cpu"].budgets
    assert budgets["chase-adapt-np3o"] == budgets["chase-adapt-ppo-1.0"] == budgets["chase-adapt-ppo-1.5"]
    assert {steps[n].source for n in ("adapt-np3o", "adapt-ppo-1.0", "adapt-ppo-1.5")} == {"kick-student"}
    assert (steps["adapt-ppo-1.5"].algorithm, steps["adapt-ppo-1.5"].cost_coefficient) == ("ppo_fixed", 1.5)
    assert steps["kick-teacher"].gate.at_least == 0.811 and steps["adapt-ppo-1.0"].gate is None
    assert steps["adapt-np3o"].cost_limit == "cost-limit" and steps["kick-student"].cost_limit == ""
    assert evals["cost-limit"].inputs == ("kick-student",)  # h at the std of the student that adapt refines
    # a stage added to the registry is a step, trained from the step of the stage it reads
    extra = dataclasses.replace(stages.STAGES["kick"], name="dribble", init_from="kick")
    monkeypatch.setitem(stages.STAGES, "dribble", extra)
    dribble = {s.name: s for s in training_steps()}["dribble-teacher"]
    assert dribble.stage == "dribble" and dribble.source == "kick-teacher"


def test_graph_prints_every_step_with_its_inputs_outputs_gate_budget_and_shipped_result(capsys):
    assert pipeline_main(["graph", "--preset", "cpu"]) == 0
    text = capsys.readouterr().out
    assert text == graph(PRESETS["cpu"])
    blocks = {block.split(":")[0]: block for block in text.split("\n") if block and not block.startswith(" ")}
    lines = text.splitlines()
    for step in pipeline_steps():
        start = lines.index(next(line for line in lines if line.startswith(f"{step.name}: ")))
        inputs = lines[start + 1]
        assert inputs.startswith("  inputs: ")
        for name in step.inputs:
            assert name in inputs.removeprefix("  inputs: ").split(", ")
        for name in step.shipped_reads:
            assert f"<shipped>/{name}/" in inputs
        assert f"  outputs: {', '.join(step.outputs)}" == lines[start + 2]
    assert set(blocks) - {"The pipeline's steps (preset cpu)"} == set(run.step_names())
    teacher = text[text.index("kick-teacher: "):text.index("kick-student: ")]
    assert "gate: success_rate >= 0.811" in teacher and "budget: 300,000,000 env steps" in teacher
    ppo = text[text.index("adapt-ppo-1.5: "):text.index("chase-adapt-np3o: ")]
    assert "by ppo_fixed" in ppo and "options: --algorithm ppo_fixed --ppo-fixed.cost-coefficient 1.5" in ppo
    student = text[text.index("chase-student: "):text.index("adapt-np3o: ")]
    assert "shipped result: <shipped>/chase-student/checkpoint.pt" in student


def test_the_run_order_follows_the_graphs_dependencies(tmp_path):
    """Doing every step as `run` picks it (the first whose inputs are done), each comes after its inputs."""
    state = State.create(tmp_path / "p", "tiny", {}, run.step_names())
    done: list[str] = []
    while (step := run.next_step(state, ())) is not None:
        assert all(name in done for name in step.inputs), (step.name, step.inputs, done)
        done.append(step.name)
        state.steps[step.name].status = "done"
    assert sorted(done) == sorted(run.step_names())
    # asked for one step, it does that step's inputs (and theirs) first, and nothing else
    state = State.create(tmp_path / "q", "tiny", {}, run.step_names())
    done = []
    while (step := run.next_step(state, ("chase-ablation",))) is not None:
        done.append(step.name)
        state.steps[step.name].status = "done"
    assert done[-1] == "chase-ablation" and set(done) == run.needs_closure(["chase-ablation"])
    assert "kick-teacher" not in done


def fake_state(tmp_path: Path) -> State:
    return State.create(tmp_path / "p", "tiny", {"gates": {}, "budgets": {"kick-teacher": 64}}, run.step_names())


def test_a_gate_ends_a_step_when_it_holds_or_the_budget_is_spent(tmp_path, monkeypatch):
    state = fake_state(tmp_path)
    step = {s.name: s for s in training_steps()}["kick-teacher"]
    values = iter([0.5, 0.9])
    monkeypatch.setattr(run, "evaluate", lambda argv: {"overall": {"success_rate": next(values)}})
    s = state.steps[step.name]
    s.legs.append(Leg(run="kick-teacher/leg-001", argv=[], iteration=1, env_steps=32, stop="iterations"))
    run.check_gate(state, step, lambda: 0.0)
    assert s.status == "waiting" and s.best.endswith("leg-001/checkpoint.pt")  # below the gate, budget left
    s.legs.append(Leg(run="kick-teacher/leg-002", argv=[], iteration=2, env_steps=64, stop="iterations"))
    run.check_gate(state, step, lambda: 0.0)
    assert (s.status, s.outcome) == ("done", "gate met") and s.best.endswith("leg-002/checkpoint.pt")
    again = State.load(state.root)  # every change is in the file
    assert again.steps[step.name].gates == [GateResult(1, "success_rate", 0.5, 0.811, "kick-teacher/gate-001"),
                                           GateResult(2, "success_rate", 0.9, 0.811, "kick-teacher/gate-002")]


def test_a_spent_budget_ends_a_step_with_its_best_leg(tmp_path, monkeypatch):
    state = fake_state(tmp_path)
    step = {s.name: s for s in training_steps()}["kick-teacher"]
    values = iter([0.3, 0.2])
    monkeypatch.setattr(run, "evaluate", lambda argv: {"overall": {"success_rate": next(values)}})
    s = state.steps[step.name]
    for k, steps_done in ((1, 32), (2, 64)):
        s.legs.append(Leg(run=f"kick-teacher/leg-{k:03d}", argv=[], iteration=k, env_steps=steps_done))
        run.check_gate(state, step, lambda: 0.0)
    assert (s.status, s.outcome) == ("done", "budget spent (gate not met)")
    assert s.best.endswith("leg-001/checkpoint.pt")  # the better gate


def test_bad_input_is_refused_in_one_line(tmp_path, capsys):
    assert pipeline_main(["status", "--state", str(tmp_path / "none")]) == 2
    assert "holds no pipeline" in capsys.readouterr().err
    assert pipeline_main(["run", "--state", str(tmp_path / "a"), "--preset", "tiny", "--gate", "kick-techer", "0.9"]) == 2
    assert "unknown steps ['kick-techer']" in capsys.readouterr().err
    fake_state(tmp_path)
    assert pipeline_main(["run", "--state", str(tmp_path / "p"), "--preset", "gpu"]) == 2
    assert "is a 'tiny' pipeline" in capsys.readouterr().err
    assert pipeline_main(["run", "--state", str(tmp_path / "p"), "--only", "kick"]) == 2
    assert pipeline_main(["unpack", "--parts", str(tmp_path / "nothing.000"), "--state", str(tmp_path / "u")]) == 2
    assert "missing parts" in capsys.readouterr().err


def test_a_step_trains_a_variant_of_its_stage_and_changes_it_only_by_restarting(tmp_path, capsys):
    state = fake_state(tmp_path)
    root = str(state.root)
    step = {s.name: s for s in training_steps()}["kick-teacher"]
    assert "--warm-start.std-scale.legs" not in run.leg_argv(state, step, run.PRESETS["tiny"], 1)
    state.steps["kick-teacher"].legs.append(Leg(run="kick-teacher/leg-001", argv=[], iteration=1, env_steps=32,
                                                stop="iterations", checked=True))
    state.steps["kick-teacher"].status = "running"
    state.steps["kick-student"].status = "running"  # a step that read the kick teacher is done again too
    state.save()
    assert pipeline_main(["run", "--state", root, "--variant", "kick-teacher", "explre", "--budget-minutes", "0"]) == 2
    assert "unknown kick variant 'explre'" in capsys.readouterr().err
    assert pipeline_main(["run", "--state", root, "--variant", "kick-teacher", "inherited", "--budget-minutes", "0"]) == 2
    assert "add --restart kick-teacher" in capsys.readouterr().err
    assert State.load(state.root).steps["kick-teacher"].legs  # nothing changed
    assert pipeline_main(["run", "--state", root, "--variant", "kick-teacher", "inherited", "--restart", "kick-teacher",
                          "--budget-minutes", "0"]) == 0
    again = State.load(state.root)
    teacher = again.steps["kick-teacher"]
    assert (teacher.status, teacher.legs, again.options["variants"]) == ("waiting", [], {"kick-teacher": "inherited"})
    assert teacher.earlier[0]["legs"][0]["run"] == "kick-teacher/leg-001"
    assert "inherited" in teacher.earlier[0]["restarted_because"]
    assert again.steps["kick-student"].status == "waiting" and len(again.steps["kick-student"].earlier) == 1
    assert again.steps["chase-student"].earlier == []  # the side branch does not read the kick teacher
    argv = run.leg_argv(again, step, run.PRESETS["tiny"], 2)
    inherited = stages.stage("kick").variant("inherited")
    assert argv[argv.index(inherited[0]):argv.index(inherited[0]) + len(inherited)] == list(inherited)


def test_a_shipped_student_is_its_step_and_the_side_branch_adapts_it_under_its_own_limit(tmp_path):
    state = fake_state(tmp_path)
    steps = {s.name: s for s in training_steps()}
    state.shipped = tmp_path / "no-checkpoints-here"  # `--shipped`: a folder without the student
    assert not run.take_shipped(state, steps["chase-student"])
    state.shipped = Path(__file__).resolve().parents[1] / "checkpoints"
    assert run.take_shipped(state, steps["chase-student"]) and not run.take_shipped(state, steps["kick-student"])
    student = State.load(state.root).steps["chase-student"]
    assert (student.status, student.best) == ("done", "shipped:chase-student") and not student.legs
    assert run.best(state, "chase-student") == str(state.shipped / "chase-student" / "checkpoint.pt")
    limit = state.path("chase-cost-limit/limit.json")
    limit.parent.mkdir(parents=True)
    limit.write_text(json.dumps({"limit": 0.125, "source": "measured for the test"}))
    state.steps["chase-cost-limit"].outputs = [state.relative(limit)]
    argv = run.leg_argv(state, steps["chase-adapt-np3o"], run.PRESETS["tiny"], 1)
    assert argv[argv.index("--init") + 1] == run.best(state, "chase-student")
    assert argv[argv.index("--np3o.cost-limit") + 1] == "0.125" and argv[argv.index("--stage") + 1] == "adapt"
    assert "chase-student" not in {c.parent.name for c in pack.ship(state.root, tmp_path / "cards")}


def test_a_state_started_before_variants_existed_restarts_a_step(tmp_path):
    state = State.create(tmp_path / "old", "tiny", {"gates": {}, "budgets": {}}, run.step_names())
    state.steps["chase-adapt-ppo-1.0"].legs.append(Leg(run="chase-adapt-ppo-1.0/leg-001", argv=[], iteration=1))
    state.steps["chase-adapt-ppo-1.0"].status = "running"
    state.save()
    assert pipeline_main(["run", "--state", str(state.root), "--restart", "chase-adapt-ppo-1.0", "--budget-minutes",
                          "0"]) == 0
    again = State.load(state.root).steps["chase-adapt-ppo-1.0"]
    assert again.status == "waiting" and "as variant 'default'" in again.earlier[0]["restarted_because"]


def test_an_evaluation_done_again_keeps_what_it_wrote_and_restarts_the_steps_after_it(tmp_path, capsys):
    state = fake_state(tmp_path)
    limit = state.path("chase-cost-limit/limit.json")
    limit.parent.mkdir(parents=True)
    limit.write_text('{"limit": 0.13}')
    state.steps["chase-cost-limit"].outputs, state.steps["chase-cost-limit"].status = [state.relative(limit)], "done"
    state.steps["chase-adapt-np3o"].legs.append(Leg(run="chase-adapt-np3o/leg-001", argv=[], iteration=1))
    state.steps["chase-adapt-np3o"].status = "done"
    state.save()
    assert pipeline_main(["run", "--state", str(state.root), "--restart", "chase-cost-limt", "--budget-minutes", "0"]) == 2
    assert "--restart names unknown steps ['chase-cost-limt']" in capsys.readouterr().err
    assert pipeline_main(["run", "--state", str(state.root), "--restart", "chase-cost-limit", "--budget-minutes",
                          "0"]) == 0
    again = State.load(state.root)
    measured, adapted = again.steps["chase-cost-limit"], again.steps["chase-adapt-np3o"]
    assert (measured.status, measured.outputs) == ("waiting", []) and not limit.exists()
    kept = measured.earlier[0]["outputs"]
    assert kept == ["chase-cost-limit-earlier-1/limit.json"] and again.path(kept[0]).read_text() == '{"limit": 0.13}'
    assert "restarted by --restart: chase-cost-limit" == measured.earlier[0]["restarted_because"]
    assert adapted.status == "waiting" and adapted.earlier[0]["legs"][0]["run"] == "chase-adapt-np3o/leg-001"
    assert again.steps["kick-teacher"].earlier == []
    # what the earlier attempts wrote travels with the state
    (state.root / "chase-adapt-np3o" / "leg-001").mkdir(parents=True)
    for name in ("checkpoint.pt", "metrics.jsonl"):
        (state.root / "chase-adapt-np3o" / "leg-001" / name).write_text(name)
    moved = pack.unpack(pack.pack(state.root, tmp_path / "packed" / "s.tgz", 1.0), tmp_path / "moved")
    assert moved.path(kept[0]).read_text() == '{"limit": 0.13}'
    assert moved.path("chase-adapt-np3o/leg-001/checkpoint.pt").read_text() == "checkpoint.pt"
    assert moved.path("chase-adapt-np3o/leg-001/metrics.jsonl").read_text() == "metrics.jsonl"


def summary(root: Path) -> dict:
    """What a pipeline ended with: per step its status, outcome, trained iterations and env steps, gates."""
    state = State.load(root)
    return {name: (s.status, s.outcome, s.legs[-1].iteration if s.legs else None,
                   s.legs[-1].env_steps if s.legs else None, len(s.gates), bool(s.best) or bool(s.outputs))
            for name, s in state.steps.items()}


ONLY = ("--only", "kick-student")  # the kick teacher's legs and gates, then the student's


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    root = tmp_path_factory.mktemp("pipeline") / "state"
    assert pipeline_main(["run", "--state", str(root), "--preset", "tiny", "--device", "cpu", *ONLY]) == 0
    return root


def test_a_pipeline_trains_in_legs_behind_gates(uninterrupted):
    s = summary(uninterrupted)
    assert s["kick-teacher"] == ("done", "budget spent (gate not met)", 2, 64, 2, True)  # two legs of one iteration
    assert s["kick-student"][:2] == ("done", "budget spent (gate not met)") and s["kick-student"][2] == 2
    assert s["adapt-np3o"][0] == "waiting" and s["ablation"][0] == "waiting"  # not asked for
    state = State.load(uninterrupted)
    first, second = state.steps["kick-teacher"].legs
    assert "--init" in first.argv and second.argv[second.argv.index("--resume") + 1].endswith("leg-001/checkpoint.pt")
    student = state.steps["kick-student"].legs[0]
    assert student.argv[student.argv.index("--teacher") + 1] == str(state.path(state.steps["kick-teacher"].best))
    table = pack.status_table(state)
    assert "| kick-teacher | done | 2 | 64 |" in table and "| adapt-np3o | waiting | - |" in table


def test_an_interrupted_pipeline_ends_where_an_uninterrupted_one_does(uninterrupted, tmp_path, monkeypatch):
    root = tmp_path / "state"
    rollout, evaluate = Runner.rollout, run.evaluate
    calls = {"rollout": 0, "evaluate": 0}

    def interrupt_rollout(self):  # Ctrl-C in the middle of the first leg's first rollout, and of a later leg's
        calls["rollout"] += 1
        if calls["rollout"] in (1, 4):
            raise KeyboardInterrupt
        return rollout(self)

    def interrupt_evaluate(argv):  # ... and SIGTERM during the second gate evaluation
        calls["evaluate"] += 1
        if calls["evaluate"] == 2:
            signal.raise_signal(signal.SIGTERM)
        return evaluate(argv)

    monkeypatch.setattr(Runner, "rollout", interrupt_rollout)
    monkeypatch.setattr(run, "evaluate", interrupt_evaluate)
    runs = 0
    while True:
        runs += 1
        code = pipeline_main(["run", "--state", str(root), "--preset", "tiny", "--device", "cpu", *ONLY])
        if code == 0:
            break
        assert code == 130 and runs < 6
    assert runs == 4  # three interruptions
    assert summary(root) == summary(uninterrupted)


def test_pack_and_unpack_carry_what_continuing_needs(uninterrupted, tmp_path):
    parts = pack.pack(uninterrupted, tmp_path / "moved.tgz", part_mb=1.0)
    assert len(parts) > 1 and all(p.stat().st_size <= 1024 * 1024 for p in parts)
    with pytest.raises(PipelineError, match="already holds a pipeline"):
        pack.unpack(parts, uninterrupted)
    copy = tmp_path / "copy"
    state = pack.unpack(parts, copy)
    assert summary(copy) == summary(uninterrupted)
    teacher = state.steps["kick-teacher"]
    assert state.path(teacher.best).is_file() and state.path(teacher.legs[-1].run, ) .joinpath("metrics.jsonl").is_file()
    assert not list(copy.rglob("model_*.pt"))  # no checkpoint history
    # the copy continues: its next step (the rest of the pipeline) starts from the packed checkpoints
    assert run.next_step(state, ()).name == "chase-student"


def test_a_job_continues_a_packed_state_and_packs_it_again(uninterrupted, tmp_path):
    parts = pack.pack(uninterrupted, tmp_path / "in" / "state.tgz", part_mb=15.0)
    out = tmp_path / "out"
    assert pipeline_main(["job", "--state", str(tmp_path / "job"), "--parts", *map(str, parts), "--out", str(out),
                          "--budget-minutes", "5", "--only", "chase-student"]) == 0
    moved = pack.unpack(sorted(out.glob("state.tgz.*")), tmp_path / "back")
    assert moved.steps["chase-student"].status == "done" and moved.steps["kick-teacher"].legs  # the old work kept
    assert "| chase-student | done |" in (out / "status.md").read_text()


def test_a_packed_state_continues_in_another_folder_with_its_first_folder_gone(uninterrupted, tmp_path):
    """The student's config names its teacher by the path it trained in; unpacked elsewhere, with nothing left
    where it trained, the cost-limit step (the student's std is its teacher's) and the student's next leg
    find the teacher in the unpacked state."""
    parts = pack.pack(uninterrupted, tmp_path / "moved.tgz", part_mb=15.0)
    copy = pack.unpack(parts, tmp_path / "elsewhere").root
    away = uninterrupted.with_name(uninterrupted.name + "-away")
    uninterrupted.rename(away)
    try:
        assert pipeline_main(["run", "--state", str(copy), "--device", "cpu", "--only", "cost-limit"]) == 0
        state = State.load(copy)
        assert state.steps["cost-limit"].status == "done"
        leg = state.path(state.steps["kick-student"].legs[-1].run) / "checkpoint.pt"
        cfg = parse_config(["--stage", "distill", "--resume", str(leg), "--device", "cpu"])
        assert Path(cfg.dagger.teacher).is_relative_to(copy) and Path(cfg.dagger.teacher).is_file()
        teacher.load(cfg, stages.stage("distill"))
    finally:
        away.rename(uninterrupted)


def test_ship_writes_cards_and_never_over_a_card(uninterrupted, tmp_path):
    cards = pack.ship(uninterrupted, tmp_path / "checkpoints")
    assert {c.parent.name for c in cards} == {"kick", "kick-student"}
    text = (tmp_path / "checkpoints" / "kick" / "README.md").read_text()
    assert "python -m warpkick.pipeline" in text and "budget spent" in text
    with pytest.raises(ValueError, match="card"):
        pack.ship(uninterrupted, tmp_path / "checkpoints")


@pytest.mark.slow
def test_the_whole_tiny_pipeline_runs_to_the_end(tmp_path):
    root = tmp_path / "state"
    assert pipeline_main(["run", "--state", str(root), "--preset", "tiny", "--device", "cpu"]) == 0
    state = State.load(root)
    assert all(s.status == "done" for s in state.steps.values())
    ablation = (root / "ablation" / "ablation.md").read_text()
    assert "N-P3O" in ablation and "PPO-1.5" in ablation
    chase = (root / "chase-ablation" / "ablation.md").read_text()
    assert "# Chase ablation" in chase and "DAgger student" in chase
    assert state.steps["chase-student"].best == "shipped:chase-student"
    deploy = json.loads((root / "deploy" / "sim2sim-real" / "metrics.json").read_text())
    assert deploy["summary"]["trials"] == 15 and deploy["odometry"].endswith("odometry-kick/odometry.onnx")
